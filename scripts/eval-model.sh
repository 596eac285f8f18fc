#!/usr/bin/env bash
# Scores a model as the paper does (DESIGN.md §6): each network on held-out test data (paper
# Table 2), FGN rollouts against the MPS ground truth of the dam collapse and the water fall (Table
# 1, Fig. 3), and the time-step study (Fig. 5: the model trained at 2 ms run at 2, 4 and 8 ms).
#   scripts/eval-model.sh [MODEL] [OUT_DIR]     (defaults: models/fgn_default.h5, eval-out)
#   environment: FGN (default build/fgn), FGN_BACKEND (auto), STEPS_4K (1000), STEPS_25K (1000),
#                TEST_STEPS (steps of each test-set run, 400), PRESSURE_TEST_STEPS (1000: the pressure
#                net is scored as the paper does, on the test scenes over 1000 steps, a frame every 25;
#                0 skips it)
set -euo pipefail
cd "$(dirname "$0")/.."
fgn=${FGN:-build/fgn}
model=${1:-models/fgn_default.h5}
out=${2:-eval-out}
backend=${FGN_BACKEND:-auto}
s4k=${STEPS_4K:-1000}
s25k=${STEPS_25K:-1000}
test_steps=${TEST_STEPS:-400}
pressure_test_steps=${PRESSURE_TEST_STEPS:-1000}
mkdir -p "$out"

# Test data: the 5 test scenes (random initial velocities, unseen obstacles) and, for the advection
# net, 10 runs of them with |g| in [1, 100] m/s² and ν in [0.001, 0.1] m²/s.
"$fgn" generate scenes/test/case*.json --split test --steps "$test_steps" --every 20 --backend "$backend" \
  --out "$out/test.h5" --overwrite --quiet
"$fgn" generate scenes/test/case*.json --split generalization --random-physics --repeat 2 --seed 7 --steps "$test_steps" \
  --every 20 --backend "$backend" --out "$out/test_physics.h5" --overwrite --quiet
{
  echo "## Networks on the varied-g-and-ν test set (advection) and the test scenes"
  echo
  "$fgn" eval nets --model "$model" --data "$out/test_physics.h5" --net advection --backend "$backend" \
    --csv "$out/nets_advection_physics.csv"
  echo
  "$fgn" eval nets --model "$model" --data "$out/test.h5" --backend "$backend" --csv "$out/nets_test.csv"
  echo
  if [ "$pressure_test_steps" -gt 0 ]; then
    echo "## The pressure net on the test scenes over $pressure_test_steps steps, a frame every 25 (the paper's protocol)"
    echo
    "$fgn" generate scenes/test/case*.json --split test --steps "$pressure_test_steps" --every 25 --backend "$backend" \
      --out "$out/test_pressure.h5" --overwrite --quiet
    "$fgn" eval nets --model "$model" --data "$out/test_pressure.h5" --net pressure --backend "$backend" \
      --csv "$out/nets_pressure_long.csv"
    echo
  fi
  echo "## One- and two-step position error from ground-truth states (Table 4)"
  echo
  "$fgn" generate scenes/test/case*.json --split steps --steps 40 --every 1 --backend "$backend" \
    --out "$out/test_steps.h5" --overwrite --quiet
  "$fgn" eval steps --model "$model" --data "$out/test_steps.h5" --frames-per-scene 10 --backend "$backend"
} | tee "$out/nets.md"

run() {  # run NAME SOLVER SCENE STEPS DT EVERY
  local name=$1 solver=$2 scene=$3 steps=$4 dt=$5 every=$6
  "$fgn" simulate "$scene" --solver "$solver" --model "$model" --backend "$backend" --steps "$steps" --dt "$dt" \
    --every "$every" --out "$out/$name.h5" --overwrite --timing > "$out/$name.log" 2>&1 ||
    echo "$name: stopped early (its trajectory keeps every finished frame)" | tee -a "$out/$name.log"
  echo "$name: $(grep -E "^done" "$out/$name.log" | tail -1)"
}
# Ground truth at 2 ms, a frame every 0.02 s.
run dam_4k_mps mps scenes/dam_collapse_4k.json "$s4k" 0.002 10
run fall_25k_mps mps scenes/water_fall_25k.json "$s25k" 0.002 10
run dam_4k_fgn fgn scenes/dam_collapse_4k.json "$s4k" 0.002 10
run fall_25k_fgn fgn scenes/water_fall_25k.json "$s25k" 0.002 10
run dam_4k_fgn_dt4 fgn scenes/dam_collapse_4k.json $((s4k / 2)) 0.004 5
run dam_4k_fgn_dt8 fgn scenes/dam_collapse_4k.json $((s4k / 4)) 0.008 5  # a frame every 0.04 s
{
  for r in dam_4k_fgn:dam_4k_mps:dam_collapse_4k fall_25k_fgn:fall_25k_mps:water_fall_25k \
           dam_4k_fgn_dt4:dam_4k_mps:dam_collapse_4k dam_4k_fgn_dt8:dam_4k_mps:dam_collapse_4k; do
    IFS=: read -r run ref scene <<<"$r"
    echo "### $run"
    "$fgn" eval rollout "$out/$run.h5" --reference "$out/$ref.h5" --scene "scenes/$scene.json" \
      --out "$out/$run" --label "FGN" --quiet
    echo
  done
} | tee "$out/rollouts.md"
