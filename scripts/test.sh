#!/usr/bin/env bash
# Builds the project (with the CUDA backend when nvcc is present) and runs the whole test suite.
# On a machine without a GPU the CUDA cases skip with a reason; on a GPU machine they run.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/install-deps.sh
build=${FGN_BUILD_DIR:-build}
# shellcheck disable=SC2086
cmake -S . -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=Release ${FGN_CMAKE_ARGS:-}
cmake --build "$build" -j"$(nproc)"
ctest --test-dir "$build" --output-on-failure -j"$(nproc)" ${FGN_CTEST_ARGS:-}
