#!/usr/bin/env bash
# On a GPU machine: build, run the whole test suite, run the CUDA tests under compute-sanitizer
# (memcheck and racecheck) and the benchmarks. Logs go to $OUT (or ./gpu-out); a summary is printed
# last. Usage: scripts/gpu-check.sh [all|test|bench]   (environment: FGN_CUDA_ARCH, default 90)
set -uo pipefail
cd "$(dirname "$0")/.."
what=${1:-all}
out=${OUT:-gpu-out}
mkdir -p "$out"
arch=${FGN_CUDA_ARCH:-90}
summary="$out/summary.txt"
: > "$summary"
note() { echo "$*" | tee -a "$summary"; }

note "== $(date -u +%FT%TZ) commit $(git rev-parse --short=12 HEAD 2>/dev/null || echo unknown)"
nvidia-smi --query-gpu=name,memory.total,driver_version,clocks.max.sm --format=csv,noheader 2>&1 | sed 's/^/gpu: /' | tee -a "$summary"

step() {  # step NAME TIMEOUT_S LOG COMMAND...
  local name=$1 limit=$2 log=$3
  shift 3
  local t0=$SECONDS
  timeout "$limit" "$@" >>"$log" 2>&1
  local rc=$?
  note "$(printf '%-28s rc=%-3s %4ss  (%s)' "$name" "$rc" "$((SECONDS - t0))" "$(basename "$log")")"
  return $rc
}

step configure 120 "$out/build.log" cmake -S . -B build-gpu -G Ninja -DCMAKE_BUILD_TYPE=Release \
  -DCMAKE_CUDA_ARCHITECTURES="$arch" || { tail -30 "$out/build.log"; exit 1; }
step build 400 "$out/build.log" cmake --build build-gpu -j"$(nproc)" || { grep -E 'error|FAILED' "$out/build.log" | head -30; exit 1; }

if [ "$what" = all ] || [ "$what" = test ]; then
  # Tests run 8 at a time; each CPU test gets 2 OpenMP threads so they do not oversubscribe the cores.
  step ctest 400 "$out/tests.log" env OMP_NUM_THREADS=2 ctest --test-dir build-gpu --output-on-failure -j8
  grep -E 'tests passed|tests failed|\(Failed\)|\(SEGFAULT\)|\(Timeout\)' "$out/tests.log" | tail -15 | tee -a "$summary"
  if command -v compute-sanitizer >/dev/null; then
    step memcheck 300 "$out/sanitizer.log" compute-sanitizer --tool memcheck --error-exitcode 9 \
      build-gpu/tests/fgn_tests --gtest_filter='*Cuda*'
    step racecheck 200 "$out/sanitizer.log" compute-sanitizer --tool racecheck --error-exitcode 9 \
      build-gpu/tests/fgn_tests --gtest_filter='NeighborSearchCuda.*:ConjugateGradientCuda.*:MpsCuda.OneStep*'
    grep -E 'ERROR SUMMARY|RACECHECK SUMMARY|PASSED|FAILED' "$out/sanitizer.log" | tail -8 | tee -a "$summary"
  fi
fi

if [ "$what" = all ] || [ "$what" = bench ]; then
  step bench_neighbor 200 "$out/bench.txt" build-gpu/bench/fgn_bench_neighbor_search \
    --benchmark_out="$out/bench_neighbor.json" --benchmark_out_format=json --benchmark_min_time=0.2
  step bench_mps_gpu 240 "$out/bench.txt" build-gpu/bench/fgn_bench_mps --backend cuda --steps 100 --warmup 10 \
    --scenes scenes/dam_collapse_4k.json,scenes/dam_collapse_30k.json,scenes/dam_collapse_200k.json \
    --json "$out/bench_mps.json"
  step bench_mps_1m 240 "$out/bench.txt" build-gpu/bench/fgn_bench_mps --backend cuda --steps 30 --warmup 5 \
    --scenes scenes/dam_collapse_1m.json --json "$out/bench_mps_1m.json"
  grep -E '^\|' "$out/bench.txt" | tee -a "$summary"
  grep -E '^BM_' "$out/bench.txt" | awk '{print $1, $2, $3}' | tee -a "$summary"
fi
