#!/usr/bin/env bash
# Reproduces models/fgn_accurate.h5: the shipped model's advection and collision nets with a pressure
# net of 4 message-passing layers on a graph of radius 3.1 l0 (the MPS Laplacian's), trained with the
# pressure equation's residual at weight 100 in its loss (bench/RESULTS.md, the pressure net). Three
# stages: 12 epochs on the labels of the first 0.8 s of the 20 training scenes, then two fine-tuning
# stages (fgn train --init) on those labels together with labels over each scene's whole 2 s.
#   scripts/train-accurate-model.sh [WORK_DIR] [MODEL]   (defaults: train-accurate-work, models/fgn_accurate.h5)
#   environment: FGN (the fgn binary, default build/fgn), FGN_BACKEND (auto), BASE (the model whose
#                advection and collision nets are kept, default models/fgn_default.h5)
set -euo pipefail
cd "$(dirname "$0")/.."
fgn=${FGN:-build/fgn}
work=${1:-train-accurate-work}
model=${2:-models/fgn_accurate.h5}
backend=${FGN_BACKEND:-auto}
base=${BASE:-models/fgn_default.h5}
mkdir -p "$work" "$(dirname "$model")"
log="${model%.h5}_training.csv"

# Labels: 400 steps of every training scene, every 4th recorded (2000 frames: the labels of the shipped
# model and of scripts/ablation.sh), and 1000 steps (2 s), every 10th recorded (2000 frames).
"$fgn" generate scenes/training/case*.json --split train --steps 400 --every 4 --backend "$backend" \
  --out "$work/train.h5" --overwrite --quiet
"$fgn" generate scenes/training/case0*.json --split train --steps 1000 --every 10 --backend "$backend" \
  --out "$work/train_long_a.h5" --overwrite --quiet
"$fgn" generate scenes/training/case1*.json --split train --steps 1000 --every 10 --backend "$backend" \
  --out "$work/train_long_b.h5" --overwrite --quiet
all=("$work/train.h5" "$work/train_long_a.h5" "$work/train_long_b.h5")

common=(--net pressure --base "$base" --residual-weight 100 --lr-gamma 0.3333 --backend "$backend")
"$fgn" train "${common[@]}" --data "$work/train.h5" --layers 4 --cutoff 3.1 --epochs 12 --max-frames 1500 \
  --lr 1e-3 --lr-step 4 --seed 0 --out "$work/stage1.h5" --overwrite --log "$work/log_stage1.csv"
"$fgn" train "${common[@]}" --init "$work/stage1.h5" --data "${all[@]}" --epochs 8 --max-frames 1500 \
  --lr 3.3e-4 --lr-step 3 --seed 1 --out "$work/stage2.h5" --overwrite --log "$work/log_stage2.csv"
"$fgn" train "${common[@]}" --init "$work/stage2.h5" --data "${all[@]}" --epochs 6 --max-frames 1800 \
  --lr 1.1e-4 --lr-step 3 --seed 2 --out "$work/stage3.h5" --overwrite --log "$work/log_stage3.csv"
{
  echo "stage,$(head -1 "$work/log_stage1.csv")"
  for s in 1 2 3; do tail -n +2 "$work/log_stage$s.csv" | sed "s/^/$s,/"; done
} > "$log"
cp "$work/stage3.h5" "$model"
echo "wrote $model and $log"
