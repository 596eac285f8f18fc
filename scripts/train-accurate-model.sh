#!/usr/bin/env bash
# Reproduces models/fgn_accurate.h5: the shipped model's advection and collision nets with a pressure
# net of 4 message-passing layers on a graph of radius 3.1 l0 (the MPS Laplacian's) that reads a
# seventh feature, each node's kernel-weight sum over its graph edges (--weight-sum), trained with
# the pressure equation's residual at weight 100 in its loss (bench/RESULTS.md, the accurate model).
# One run of 3 epochs of 1000 frames on the labels of the first 0.8 s of the 20 training scenes.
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

# Labels: 400 steps of every training scene, every 4th recorded (2000 frames: the labels of the
# shipped model and of scripts/ablation.sh).
"$fgn" generate scenes/training/case*.json --split train --steps 400 --every 4 --backend "$backend" \
  --out "$work/train.h5" --overwrite --quiet
"$fgn" train --net pressure --base "$base" --data "$work/train.h5" --layers 4 --cutoff 3.1 --weight-sum \
  --residual-weight 100 --epochs 3 --max-frames 1000 --lr 1e-3 --lr-step 2 --lr-gamma 0.3333 --seed 0 \
  --backend "$backend" --out "$work/accurate.h5" --overwrite --log "$log"
cp "$work/accurate.h5" "$model"
echo "wrote $model and $log"
