#!/usr/bin/env bash
# The test suite under AddressSanitizer and UndefinedBehaviorSanitizer, then each libFuzzer target of
# the input readers (scene JSON, OBJ/STL/PLY meshes, .npz particle files) for a bounded time on a seed
# corpus of the shipped files. One Clang build of the CPU backend serves both. CI runs this after
# scripts/test.sh.
#   environment: FGN_FUZZ_SECONDS (per target, default 60), FGN_SANITIZE_BUILD_DIR (default build-sanitize)
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/install-deps.sh clang libclang-rt-dev libomp-dev
build=${FGN_SANITIZE_BUILD_DIR:-build-sanitize}
seconds=${FGN_FUZZ_SECONDS:-60}
CC=clang CXX=clang++ cmake -S . -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DFGN_ENABLE_CUDA=OFF -DFGN_ENABLE_MPI=OFF \
  -DFGN_SANITIZE=ON -DFGN_FUZZ=ON -DFGN_BUILD_BENCHMARKS=OFF
cmake --build "$build" -j"$(nproc)"

export ASAN_OPTIONS=abort_on_error=1:detect_leaks=1:detect_stack_use_after_return=1
export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
ctest --test-dir "$build" --output-on-failure -j"$(nproc)" --timeout 1800

# Seed corpora: the shipped scenes, meshes (behind the byte that picks the format) and particle files.
corpus="$build/fuzz-corpus"
rm -rf "$corpus" && mkdir -p "$corpus/scene" "$corpus/mesh" "$corpus/npz"
cp scenes/*.json scenes/test/*.json "$corpus/scene/"
for f in scenes/meshes/*.obj; do { printf '\000'; cat "$f"; } > "$corpus/mesh/$(basename "$f")"; done
printf '\000v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 2 3 4\nf 3 1 4\n' > "$corpus/mesh/tetra.obj"
printf '\001solid t\nfacet normal 0 0 0\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\nendloop\nendfacet\nendsolid t\n' \
  > "$corpus/mesh/tri.stl"
printf '\002ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nelement face 4\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 1 2 3\n3 2 0 3\n' \
  > "$corpus/mesh/tetra.ply"
cp tests/fuzz/seeds/*.npz "$corpus/npz/"
for target in scene mesh npz; do
  echo "== fuzzing the $target reader for $seconds s"
  mkdir -p "$build/fuzz-found/$target"
  "$build/tests/fuzz/fgn_fuzz_$target" -max_total_time="$seconds" -timeout=20 -rss_limit_mb=2560 -max_len=65536 \
    -print_final_stats=1 -artifact_prefix="$build/fuzz-found/$target/" "$corpus/$target"
done
echo "sanitizers: test suite and fuzzers clean"
