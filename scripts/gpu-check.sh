#!/usr/bin/env bash
# On a GPU machine: build, run the test suite, run the CUDA tests under compute-sanitizer (memcheck
# and racecheck), the benchmarks, the full-resolution dam-break validation and a paper-size dataset
# generation. Everything is logged; $OUT (or ./gpu-out) receives summary.txt, logs.tar.gz (all logs
# and JSON results) and the validation plots. A summary is printed last.
#   scripts/gpu-check.sh [STAGE...]   stages: test cudatest sanitize bench fgnbench harness stress train validate
#                                     generate model pressure quick
#                                     (quick alone builds only the test and benchmark binaries it runs)
#                                     (default: test sanitize bench fgnbench)
#   environment: FGN_CUDA_ARCH (default 90)
set -uo pipefail
cd "$(dirname "$0")/.."
stages=${*:-test sanitize bench fgnbench}
out=${OUT:-gpu-out}
work=${FGN_GPU_WORK:-/tmp/fgn-gpu-check}
mkdir -p "$out" "$work"
arch=${FGN_CUDA_ARCH:-90}
summary="$work/summary.txt"
: > "$summary"
note() { echo "$*" | tee -a "$summary"; }
has() { [[ " $stages " == *" $1 "* ]]; }

note "== $(date -u +%FT%TZ) commit $(git rev-parse --short=12 HEAD 2>/dev/null || echo unknown) stages: $stages"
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

finish() {
  tar -czf "$out/logs.tar.gz" -C "$work" --exclude='*.h5' --exclude='*.xdmf' . 2>/dev/null
  cp "$summary" "$out/summary.txt"
  for f in "$work"/dam_break_front.png "$work"/dam_break_column.png; do [ -f "$f" ] && cp "$f" "$out/"; done
}
trap finish EXIT

# The CUDA tests of the main test binary.
cuda_unit_tests() {  # cuda_unit_tests TIMEOUT_S
  step cuda_tests "$1" "$work/tests.log" build-gpu/tests/fgn_tests --gtest_filter='*Cuda*'
  grep -E '^\[  (PASSED|FAILED)|FAILED  \]' "$work/tests.log" | tail -15 | tee -a "$summary"
}
# The FGN step with the shipped models' weights and graph radii (models/README.md), 30k and 1M fluid.
bench_fgn_models() {  # bench_fgn_models STEPS WARMUP TIMEOUT_S
  local m
  for m in models/fgn_default.h5 models/fgn_accurate.h5; do
    step "bench_fgn_$(basename "$m" .h5)" "$3" "$work/bench.txt" build-gpu/bench/fgn_bench_fgn --backend cuda --fused \
      --model "$m" --steps "$1" --warmup "$2" --scenes scenes/dam_collapse_30k.json,scenes/dam_collapse_1m.json \
      --json "$work/bench_$(basename "$m" .h5).json"
  done
}

step configure 120 "$work/build.log" cmake -S . -B build-gpu -G Ninja -DCMAKE_BUILD_TYPE=Release \
  -DCMAKE_CUDA_ARCHITECTURES="$arch" || { tail -30 "$work/build.log"; exit 1; }
targets=()
[ "$stages" = quick ] && targets=(--target fgn fgn_tests fgn_test_trajectory_compare fgn_bench_fgn fgn_bench_neighbor_search)
step build 400 "$work/build.log" cmake --build build-gpu -j"$(nproc)" "${targets[@]}" || { grep -E 'error|FAILED' "$work/build.log" | head -30; exit 1; }
fgn=build-gpu/fgn

if has test; then
  # 8 tests at a time, 2 OpenMP threads each, so the CPU tests do not oversubscribe the cores.
  step ctest 400 "$work/tests.log" env OMP_NUM_THREADS=2 ctest --test-dir build-gpu --output-on-failure -j8
  grep -E 'tests passed|tests failed|\(Failed\)|\(SEGFAULT\)|\(Timeout\)' "$work/tests.log" | tail -15 | tee -a "$summary"
elif has cudatest; then
  cuda_unit_tests 300
  # The distributed solvers' CUDA tests: one process, and two ranks sharing the card where MPI is installed.
  step cuda_mpi_tests_1 200 "$work/tests.log" build-gpu/tests/fgn_mpi_tests --gtest_filter='*Cuda*'
  if command -v mpirun >/dev/null; then
    step cuda_mpi_tests_2 200 "$work/tests.log" env OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 \
      mpirun -np 2 --oversubscribe build-gpu/tests/fgn_mpi_tests --gtest_filter='*Cuda*'
  fi
  grep -E '^\[  (PASSED|FAILED)|FAILED  \]' "$work/tests.log" | tail -6 | tee -a "$summary"
  # Checkpoint, kill and resume on the GPU (the CPU suite's tests/cli/checkpoint_kill.sh, backend cuda).
  step cuda_checkpoint_kill 200 "$work/tests.log" tests/cli/checkpoint_kill.sh "$PWD/$fgn" \
    "$PWD/build-gpu/tests/fgn_test_trajectory_compare" "$work/checkpoint_kill" cuda
  grep -E '^checkpoint_kill' "$work/tests.log" | tail -3 | tee -a "$summary"
fi

if has quick; then
  # The few minutes' check: the CUDA tests of the main test binary, the FGN step (paper architecture
  # and both shipped models) at 30k and 1M fluid, the neighbour search, and fgn simulate --fused.
  cuda_unit_tests 150
  step bench_fgn 60 "$work/bench.txt" build-gpu/bench/fgn_bench_fgn --backend cuda --fused --steps 30 --warmup 5 \
    --scenes scenes/dam_collapse_30k.json,scenes/dam_collapse_1m.json
  bench_fgn_models 30 5 60
  grep -E '^\| dam|^\| scene' "$work/bench.txt" | tee -a "$summary"
  step bench_neighbor 60 "$work/bench.txt" build-gpu/bench/fgn_bench_neighbor_search --benchmark_filter=Cuda \
    --benchmark_min_time=0.1
  grep -E '^BM_' "$work/bench.txt" | awk '{print $1, $2, $3}' | tee -a "$summary"
  # fgn simulate --fused against the layer-by-layer run of the same scene: the same trajectory up to
  # the rounding of the two inferences' summation orders, which 40 steps of the collapse amplify.
  for mode in plain fused; do
    flag=(); [ $mode = fused ] && flag=(--fused)
    step "simulate_$mode" 60 "$work/tests.log" "$fgn" simulate scenes/dam_collapse_4k.json --solver fgn "${flag[@]}" \
      --steps 40 --every 20 --backend cuda -o "$work/simulate_$mode.h5" --overwrite --quiet
  done
  step simulate_fused_vs_plain 30 "$work/tests.log" build-gpu/tests/fgn_test_trajectory_compare --by-id 1e-3 \
    "$work/simulate_fused.h5" "$work/simulate_plain.h5"
fi

if has sanitize && command -v compute-sanitizer >/dev/null; then
  step memcheck 300 "$work/sanitizer.log" compute-sanitizer --tool memcheck --error-exitcode 9 \
    build-gpu/tests/fgn_tests --gtest_filter='*Cuda*'
  step racecheck 200 "$work/sanitizer.log" compute-sanitizer --tool racecheck --error-exitcode 9 \
    build-gpu/tests/fgn_tests --gtest_filter='NeighborSearchCuda.*:ConjugateGradientCuda.*:MpsCuda.OneStep*'
  grep -E 'ERROR SUMMARY|RACECHECK SUMMARY|PASSED|FAILED' "$work/sanitizer.log" | tail -8 | tee -a "$summary"
fi

if has bench; then
  step bench_neighbor 200 "$work/bench.txt" build-gpu/bench/fgn_bench_neighbor_search \
    --benchmark_out="$work/bench_neighbor.json" --benchmark_out_format=json --benchmark_min_time=0.2
  step bench_mps_gpu 240 "$work/bench.txt" build-gpu/bench/fgn_bench_mps --backend cuda --steps 100 --warmup 10 \
    --scenes scenes/dam_collapse_4k.json,scenes/dam_collapse_30k.json,scenes/dam_collapse_200k.json \
    --json "$work/bench_mps.json"
  step bench_mps_1m 240 "$work/bench.txt" build-gpu/bench/fgn_bench_mps --backend cuda --steps 30 --warmup 5 \
    --scenes scenes/dam_collapse_1m.json --json "$work/bench_mps_1m.json"
  grep -E '^\|' "$work/bench.txt" | tee -a "$summary"
  grep -E '^BM_' "$work/bench.txt" | awk '{print $1, $2, $3}' | tee -a "$summary"
fi

if has fgnbench; then
  # FGN step time with the paper's architecture (untrained weights: the cost does not depend on them).
  step bench_fgn 240 "$work/bench.txt" build-gpu/bench/fgn_bench_fgn --backend cuda --fused --steps 100 --warmup 10 \
    --scenes scenes/dam_collapse_4k.json,scenes/dam_collapse_30k.json,scenes/dam_collapse_200k.json,scenes/dam_collapse_1m.json \
    --json "$work/bench_fgn.json"
  bench_fgn_models 100 10 120
  grep -E '^\| dam|^\| scene' "$work/bench.txt" | tail -13 | tee -a "$summary"
fi

if has harness; then
  # fgn bench all: breakdown, scaling, accuracy, kernels; the results folder goes to $OUT.
  step fgn_bench_all 560 "$work/harness.log" "$fgn" bench all --backend cuda -o "$work/bench-results"
  mkdir -p "$out/bench-results" && cp "$work"/bench-results/* "$out/bench-results/" 2>/dev/null
  grep -E '^\| ' "$work/bench-results/results.md" 2>/dev/null | head -60 | tee -a "$summary"
fi

if has stress; then
  # Long rollouts of every shipped scene up to 30k fluid (10,000 steps, both solvers) and the
  # time-step sweep, on the GPU; the report goes to $OUT.
  step stress 560 "$work/stress.log" "$fgn" stress long dt --backend cuda -o "$work/stress-results" --quiet
  mkdir -p "$out/stress-results" && cp "$work"/stress-results/* "$out/stress-results/" 2>/dev/null
  grep -E '^\| ' "$work/stress-results/stress.md" 2>/dev/null | head -40 | tee -a "$summary"
fi

if has train; then
  # Training speed: two training scenes x 200 steps, one epoch of each net.
  step generate_small 200 "$work/train.log" "$fgn" generate scenes/training/case00.json scenes/training/case01.json \
    --steps 200 --backend cuda --out "$work/small.h5" --overwrite --quiet
  step train_small 300 "$work/train.log" "$fgn" train --net all --data "$work/small.h5" --epochs 2 --backend cuda \
    --out "$work/small_model.h5" --overwrite --log "$work/train_log.csv"
  grep -E 'epoch' "$work/train.log" | tee -a "$summary"
fi

if has validate; then
  # Full-resolution quasi-2D dam break (l0 = 0.01 m, 121k particles), compared with the experiments.
  step dam_break_2d 300 "$work/validate.log" "$fgn" simulate scenes/validation/dam_break_2d.json --backend cuda \
    --out "$work/dam_break_2d.h5" --overwrite --quiet --timing
  step validate 120 "$work/validate.log" "$fgn" validate dam-break "$work/dam_break_2d.h5" \
    --scene scenes/validation/dam_break_2d.json --out "$work"
  grep -E '^\||PASS|FAIL|done:' "$work/validate.log" | tee -a "$summary"
  # The resolution study beyond what the CPU reaches (validation/README.md): a/25, a/50 and a/100.
  step resolution_study 500 "$work/validate.log" env FGN="$fgn" FGN_BACKEND=cuda scripts/dam-break-resolution.sh \
    "$work/resolution" l0_01 l0_005 l0_0025
  grep -E '^\| ' "$work/resolution/validation.md" 2>/dev/null | tail -4 | tee -a "$summary"
  cp "$work"/resolution/dam_break_runs.csv "$work"/resolution/dam_break_front_runs.png "$out/" 2>/dev/null
fi

if has model; then
  # The shipped model: labels, the three nets (scripts/train-default-model.sh), then its scores
  # (scripts/eval-model.sh) and the FGN benchmark with it. $OUT receives the model, its training log
  # and the evaluation tables and plots.
  # With the pressure-equation residual in the pressure net's loss (bench/RESULTS.md, the ablation).
  step train_model 900 "$work/model.log" env FGN="$fgn" FGN_BACKEND=cuda RESIDUAL_WEIGHT=1 scripts/train-default-model.sh \
    "$work/model-work" "$work/fgn_default.h5"
  grep -E "epoch|wrote" "$work/model.log" | tail -12 | tee -a "$summary"
  cp "$work/fgn_default.h5" "$work/fgn_default_training.csv" "$out/" 2>/dev/null
  step eval_model 600 "$work/eval.log" env FGN="$fgn" FGN_BACKEND=cuda scripts/eval-model.sh "$work/fgn_default.h5" \
    "$work/eval"
  cat "$work/eval/nets.md" "$work/eval/rollouts.md" 2>/dev/null | grep -E "^\||^#" | tee -a "$summary"
  mkdir -p "$out/eval" && cp -r "$work"/eval/*.md "$work"/eval/*.csv "$out/eval/" 2>/dev/null
  for d in "$work"/eval/*/; do [ -d "$d" ] && mkdir -p "$out/eval/$(basename "$d")" && cp "$d"/* "$out/eval/$(basename "$d")/"; done
  step bench_fgn_model 240 "$work/bench.txt" build-gpu/bench/fgn_bench_fgn --backend cuda --fused \
    --model "$work/fgn_default.h5" --steps 100 --warmup 10 \
    --scenes scenes/dam_collapse_4k.json,scenes/dam_collapse_30k.json,scenes/dam_collapse_200k.json,scenes/dam_collapse_1m.json \
    --json "$work/bench_fgn_model.json"
  grep -E '^\| dam' "$work/bench.txt" | tail -8 | tee -a "$summary"
fi

if has pressure; then
  # The accurate model's pressure net (models/README.md: 4 layers, graph radius 3.1 l0, the weight-sum
  # feature, residual weight 100), trained in one run from scratch on labels over each training
  # scene's whole 2 s (the GPU's training speed), scored on the paper's protocol (the test scenes over 1000 steps, a frame
  # every 25), and the FGN step with it. The other two nets are the default model's. $OUT receives
  # the model and its log.
  step generate_long 400 "$work/pressure.log" "$fgn" generate scenes/training/case*.json --split train \
    --steps 1000 --every 5 --backend cuda --out "$work/train_long.h5" --overwrite --quiet
  step generate_test 200 "$work/pressure.log" "$fgn" generate scenes/test/case*.json --split test \
    --steps 1000 --every 25 --backend cuda --out "$work/test_1000.h5" --overwrite --quiet
  step train_pressure "${PRESSURE_TRAIN_S:-900}" "$work/pressure.log" "$fgn" train --net pressure \
    --data "$work/train_long.h5" --base models/fgn_default.h5 --layers 4 --cutoff 3.1 --weight-sum --residual-weight 100 \
    --epochs "${PRESSURE_EPOCHS:-12}" --max-frames "${PRESSURE_FRAMES:-1500}" --lr 1e-3 --lr-step 4 --lr-gamma 0.3333 \
    --seed 0 --backend cuda --out "$work/pressure_model.h5" --overwrite --log "$work/pressure_training.csv" --quiet
  cp "$work/pressure_model.h5" "$work/pressure_training.csv" "$out/" 2>/dev/null
  step eval_pressure 300 "$work/pressure.log" "$fgn" eval nets --model "$work/pressure_model.h5" \
    --data "$work/test_1000.h5" --net pressure --backend cuda --csv "$work/pressure_frames.csv"
  cp "$work/pressure_frames.csv" "$out/" 2>/dev/null
  grep -E '^\|' "$work/pressure.log" | tee -a "$summary"
  cat "$work/pressure_training.csv" | tee -a "$summary"
  for m in models/fgn_default.h5 "$work/pressure_model.h5"; do
    step bench_fgn_pressure 120 "$work/bench.txt" build-gpu/bench/fgn_bench_fgn --backend cuda --fused --model "$m" \
      --steps 100 --warmup 10 --scenes scenes/dam_collapse_30k.json,scenes/dam_collapse_1m.json
  done
  grep -E '^\| dam' "$work/bench.txt" | tail -4 | tee -a "$summary"
fi

if has generate; then
  # The paper-size training set: 20 scenes x 1000 steps, every step recorded.
  step generate_train 540 "$work/generate.log" "$fgn" generate scenes/training/case*.json --split train \
    --steps 1000 --backend cuda --out "$work/train.h5" --overwrite --quiet
  note "dataset: $(du -h "$work/train.h5" 2>/dev/null | cut -f1) for 20 scenes x 1000 frames; disk free $(df -h "$work" | awk 'NR==2{print $4}')"
  tail -3 "$work/generate.log" | tee -a "$summary"
  rm -f "$work/train.h5"
fi
