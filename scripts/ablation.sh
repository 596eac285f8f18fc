#!/usr/bin/env bash
# The ablations of the paper: each network trained in several variants on the same labels, budget
# and seed, then scored on held-out test data (the advection net on the varied-g-and-ν test set,
# the others on the test scenes). Writes OUT/ablation.md (one table) and OUT/ablation.csv; the
# models, logs and datasets stay in OUT.
#   Fig. 7, message-passing layers (the default): VARIANTS="L1 L2 L3 L4"
#   Table 3, message functions:  VARIANTS="kernel mean gcn gn mlp" NETS="advection pressure"
#     (kernel: FGN's kernel-weighted mean; mean: GraphSAGE's mean aggregator; gcn: GCN's normalised
#      sum; gn: a graph network's edge MLP, averaged by the kernel; all 2 layers; mlp: no message
#      passing, --layers 0)
#   scripts/ablation.sh [OUT_DIR]          (default: ablation-out)
#   environment: FGN (default build/fgn), FGN_BACKEND (auto), STEPS (400), EVERY (4),
#                PHYSICS_STEPS (60), PHYSICS_EVERY (6), TEST_STEPS (200), EPOCHS (2), FRAMES (600),
#                VARIANTS ("L1 L2 L3 L4"), NETS ("advection collision pressure"), SEED (0: the nets'
#                initialisation and shuffling)
set -euo pipefail
cd "$(dirname "$0")/.."
fgn=${FGN:-build/fgn}
out=${1:-ablation-out}
backend=${FGN_BACKEND:-auto}
steps=${STEPS:-400}
every=${EVERY:-4}
physics_steps=${PHYSICS_STEPS:-60}
physics_every=${PHYSICS_EVERY:-6}
test_steps=${TEST_STEPS:-200}
epochs=${EPOCHS:-2}
frames=${FRAMES:-600}
variants=${VARIANTS:-L1 L2 L3 L4}
seed=${SEED:-0}
nets=${NETS:-advection collision pressure}
mkdir -p "$out"

# Labels (as scripts/train-default-model.sh) and test data (as scripts/eval-model.sh), made once.
[ -f "$out/train.h5" ] || "$fgn" generate scenes/training/case*.json --split train --steps "$steps" --every "$every" \
  --backend "$backend" --out "$out/train.h5" --quiet
[ -f "$out/train_physics.h5" ] || "$fgn" generate scenes/training/case*.json --split physics --random-physics --seed 1 \
  --steps "$physics_steps" --every "$physics_every" --backend "$backend" --out "$out/train_physics.h5" --quiet
[ -f "$out/test.h5" ] || "$fgn" generate scenes/test/case*.json --split test --steps "$test_steps" --every 20 \
  --backend "$backend" --out "$out/test.h5" --quiet
[ -f "$out/test_physics.h5" ] || "$fgn" generate scenes/test/case*.json --split generalization --random-physics \
  --repeat 2 --seed 7 --steps "$test_steps" --every 20 --backend "$backend" --out "$out/test_physics.h5" --quiet

common=(--epochs "$epochs" --max-frames "$frames" --lr 1e-3 --lr-step 2 --lr-gamma 0.3333 --seed "$seed" --backend "$backend")
echo "net,variant,heldout_loss,test_loss,nmae,relative_l1,rmse,relative_tolerance,ms_per_training_step" > "$out/ablation.csv"
for net in $nets; do
  data=("$out/train.h5")
  test="$out/test.h5"
  if [ "$net" = advection ]; then
    data+=("$out/train_physics.h5")
    test="$out/test_physics.h5"
  fi
  for l in $variants; do
    case "$l" in
      L[0-9]*) flags=(--layers "${l#L}") ;;
      kernel) flags=() ;;
      mean|gcn|gn) flags=(--message "$l") ;;
      mlp) flags=(--layers 0) ;;
      *) echo "ablation: unknown variant '$l' (L<layers>, kernel, mean, gcn, gn, mlp)" >&2; exit 2 ;;
    esac
    name="${net}_$l"
    "$fgn" train --net "$net" "${flags[@]}" --data "${data[@]}" "${common[@]}" --out "$out/$name.h5" --overwrite \
      --log "$out/$name.csv" --quiet
    "$fgn" eval nets --model "$out/$name.h5" --data "$test" --net "$net" --backend "$backend" > "$out/$name.md"
    # The last epoch's held-out loss and time per step (training log), the test scores (eval nets).
    read -r heldout ms < <(tail -1 "$out/$name.csv" | awk -F, '{ print $4, $7 }')  # holdout_loss, ms_per_step
    awk -F'|' -v net="$net" -v l="$l" -v h="$heldout" -v ms="$ms" '
      $2 ~ " " net " " { gsub(/ /, "", $4); gsub(/ /, "", $5); gsub(/ /, "", $6); gsub(/ /, "", $7); gsub(/ /, "", $8);
                         split($5, nm, "±"); split($8, tol, "±");
                         print net "," l "," h "," $4 "," nm[1] "," $6 "," $7 "," tol[1] "," ms }' "$out/$name.md" \
      >> "$out/ablation.csv"
  done
done

{
  echo "| net | variant | held-out loss (standardised) | test loss | normalised MAE (eq. 31) | relative L1 | RMSE | relative tolerance (eq. 32) | ms per training step |"
  echo "|---|---|---|---|---|---|---|---|---|"
  tail -n +2 "$out/ablation.csv" | awk -F, '{ printf "| %s | %s | %.4g | %.4g | %s | %s | %s | %s | %.3g |\n", $1, $2, $3, $4, $5, $6, $7, $8, $9 }'
} > "$out/ablation.md"
cat "$out/ablation.md"
