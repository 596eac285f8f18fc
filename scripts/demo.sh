#!/usr/bin/env bash
# The main job: builds fgn and runs the default dam collapse (4,000 fluid particles) on the GPU when
# there is one, else on the CPU. Writes the trajectory (out/dam_collapse_4k.h5, with an XDMF sidecar
# for ParaView) and pictures of three frames (out/dam_collapse_4k_*.png).
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/install-deps.sh
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release
cmake --build build -j"$(nproc)" --target fgn
mkdir -p out
./build/fgn devices
./build/fgn simulate scenes/dam_collapse_4k.json --backend auto --steps 500 --every 10 \
  --out out/dam_collapse_4k.h5 --overwrite --timing
./build/fgn render out/dam_collapse_4k.h5 --frames 0,25,50 --out out
