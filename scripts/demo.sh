#!/usr/bin/env bash
# The main job: builds fgn and runs the default dam collapse (4,000 fluid particles) with the learned
# simulator and the shipped model (models/fgn_default.h5) on the GPU when there is one, else on the
# CPU. Writes the trajectory (out/dam_collapse_4k.h5, with an XDMF sidecar for ParaView) and
# pictures of three frames coloured by speed (out/dam_collapse_4k_*.png). Without a shipped model
# it says so and runs the MPS solver instead.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/install-deps.sh
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release
cmake --build build -j"$(nproc)" --target fgn
mkdir -p out
./build/fgn devices
solver=fgn
if [ ! -f models/fgn_default.h5 ]; then
  echo "demo: models/fgn_default.h5 is missing (scripts/train-default-model.sh makes it); running MPS" >&2
  solver=mps
fi
./build/fgn simulate scenes/dam_collapse_4k.json --solver "$solver" --backend auto --steps 500 --every 10 \
  --out out/dam_collapse_4k.h5 --overwrite --timing
./build/fgn render out/dam_collapse_4k.h5 --frames 0,25,50 --field speed --out out
