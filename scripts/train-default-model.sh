#!/usr/bin/env bash
# Reproduces the shipped model models/fgn_default.h5 from the repository alone: MPS labels of the 20
# training scenes (scenes/training), plus runs of the same scenes with gravity and viscosity drawn
# at random (the advection net's generalisation, paper Table 2), then the three networks, each on
# its own (DESIGN.md §4). Every step is logged; the training log (CSV) lands next to the model.
#   scripts/train-default-model.sh [WORK_DIR] [MODEL]      (defaults: train-work, models/fgn_default.h5)
#   environment: FGN (the fgn binary, default build/fgn), FGN_BACKEND (auto), EPOCHS (4),
#                FRAMES (training frames per epoch and net, 6000), STEPS (1000), EVERY (2),
#                PHYSICS_STEPS (300), PHYSICS_EVERY (3), RESIDUAL_WEIGHT (the pressure net's
#                pressure-equation residual in its loss; 1, as the shipped model; 0: MSE only),
#                WEIGHT_SUM (1: the pressure net reads the kernel-weight sum w_sum as its seventh feature,
#                as the shipped model; 0: the six features of docs/model_format.md without it),
#                PRESSURE_LAYERS and PRESSURE_CUTOFF (its message-passing layers and graph radius in l0;
#                default the paper's 2 and 1.705), PRESSURE_EPOCHS (EPOCHS), PRESSURE_LR_STEP (2)
set -euo pipefail
cd "$(dirname "$0")/.."
fgn=${FGN:-build/fgn}
work=${1:-train-work}
model=${2:-models/fgn_default.h5}
backend=${FGN_BACKEND:-auto}
epochs=${EPOCHS:-4}
frames=${FRAMES:-6000}
steps=${STEPS:-1000}
physics_steps=${PHYSICS_STEPS:-300}
every=${EVERY:-2}
physics_every=${PHYSICS_EVERY:-3}
residual_weight=${RESIDUAL_WEIGHT:-1}
pressure_arch=()
[ "${WEIGHT_SUM:-1}" = 1 ] && pressure_arch+=(--weight-sum)
[ -n "${PRESSURE_LAYERS:-}" ] && pressure_arch+=(--layers "$PRESSURE_LAYERS")
[ -n "${PRESSURE_CUTOFF:-}" ] && pressure_arch+=(--cutoff "$PRESSURE_CUTOFF")
pressure_epochs=${PRESSURE_EPOCHS:-$epochs}
pressure_lr_step=${PRESSURE_LR_STEP:-2}
mkdir -p "$work" "$(dirname "$model")"
log="${model%.h5}_training.csv"

# Labels: 20 scenes x STEPS steps (every EVERY-th step recorded); 20 random-physics runs x
# PHYSICS_STEPS steps with |g| in [1, 100] m/s² and ν in [0.001, 0.1] m²/s.
"$fgn" generate scenes/training/case*.json --split train --steps "$steps" --every "$every" --backend "$backend" \
  --out "$work/train.h5" --overwrite --quiet
"$fgn" generate scenes/training/case*.json --split physics --random-physics --seed 1 --steps "$physics_steps" --every "$physics_every" \
  --backend "$backend" --out "$work/train_physics.h5" --overwrite --quiet

common=(--max-frames "$frames" --lr 1e-3 --lr-gamma 0.3333 --seed 0 --backend "$backend")
schedule=(--epochs "$epochs" --lr-step 2)
"$fgn" train --net advection --data "$work/train.h5" "$work/train_physics.h5" "${common[@]}" "${schedule[@]}" \
  --out "$work/model_a.h5" --overwrite --log "$work/log_advection.csv"
"$fgn" train --net collision --data "$work/train.h5" --base "$work/model_a.h5" "${common[@]}" "${schedule[@]}" \
  --out "$work/model_ac.h5" --overwrite --log "$work/log_collision.csv"
"$fgn" train --net pressure --data "$work/train.h5" --base "$work/model_ac.h5" "${common[@]}" \
  --epochs "$pressure_epochs" --lr-step "$pressure_lr_step" --residual-weight "$residual_weight" "${pressure_arch[@]}" \
  --out "$work/model_acp.h5" --overwrite --log "$work/log_pressure.csv"
{
  head -1 "$work/log_advection.csv"
  for n in advection collision pressure; do tail -n +2 "$work/log_$n.csv"; done
} > "$log"
cp "$work/model_acp.h5" "$model"
echo "wrote $model and $log"
