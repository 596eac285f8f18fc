#!/usr/bin/env bash
# The command line as a user runs it, on the CPU, on a small scene: MPS run, labels, training of all
# three nets, an FGN run with that model, every fgn eval, a picture, a dam-break validation of two runs, quick
# benchmark suites and stress cases; then bad input, which must fail
# with exit status 2 and a message naming the file and the key.
#   tests/cli/smoke.sh FGN_BINARY WORK_DIR
set -euo pipefail
fgn=$1
work=$2
src=$(cd "$(dirname "$0")/../.." && pwd)
rm -rf "$work" && mkdir -p "$work"
cd "$work"
cat > tank.json <<'JSON'
{
  "name": "smoke_tank",
  "physics": {"l0": 0.05, "dt": 0.002},
  "container": {"min": [0.025, 0.025, 0.025], "max": [0.725, 0.275, 0.625]},
  "fluid": [{"shape": "box", "min": [0.025, 0.025, 0.025], "max": [0.275, 0.275, 0.375]},
            {"shape": "box", "min": [0.425, 0.025, 0.325], "max": [0.575, 0.175, 0.475]}],
  "run": {"steps": 30},
  "output": {"every": 10}
}
JSON
test_name=smoke
source "$src/tests/cli/expect_error.sh"

"$fgn" scene info tank.json > info.txt
grep -q fluid info.txt || fail "scene info printed no counts"
"$fgn" simulate tank.json --solver mps --backend cpu -o mps.h5 --quiet
[ -f mps.xdmf ] && [ -f mps_steps.csv ] || fail "simulate wrote no sidecar or step log"
"$fgn" generate tank.json --steps 24 --every 1 --backend cpu -o labels.h5 --quiet
"$fgn" train --net all --data labels.h5 --epochs 2 --backend cpu -o model.h5 --log train.csv --quiet
[ "$(wc -l < train.csv)" -eq 7 ] || fail "the training log should hold 2 epochs of 3 nets"
"$fgn" train --net pressure --init model.h5 --base model.h5 --data labels.h5 --epochs 1 --lr 1e-4 --backend cpu \
  -o tuned.h5 --quiet
[ -s tuned.h5 ] || fail "fine-tuning wrote no model"
"$fgn" train --net pressure --init tuned.h5 --data labels.h5 --epochs 1 --lr 1e-4 --backend cpu -o tuned_p.h5 --quiet
# A pressure net of seven features (w_sum), trained and run.
"$fgn" train --net pressure --weight-sum --base model.h5 --data labels.h5 --epochs 1 --backend cpu -o weighted.h5 --quiet
"$fgn" simulate tank.json --solver fgn --model weighted.h5 --steps 5 --backend cpu -o weighted_run.h5 --quiet --guard
"$fgn" eval nets --model weighted.h5 --data labels.h5 --net pressure --backend cpu | grep -q "| pressure |" ||
  fail "eval nets scored no seven-feature pressure net"
"$fgn" simulate tank.json --solver fgn --model model.h5 --backend cpu -o fgn.h5 --quiet --guard
"$fgn" eval rollout fgn.h5 --reference mps.h5 --scene tank.json --out eval --quiet > rollout.md
grep -q "Chamfer" rollout.md || fail "eval rollout printed no Chamfer distance"
for f in eval/rollout_metrics.csv eval/rollout_summary.md eval/density_deviation.png eval/divergence.png eval/chamfer.png; do
  [ -s "$f" ] || fail "eval rollout did not write $f"
done
[ "$(wc -l < eval/rollout_metrics.csv)" -eq 5 ] || fail "eval rollout should score the 4 frames of the runs"
"$fgn" eval nets --model model.h5 --data labels.h5 --first 0.8 --backend cpu --csv nets.csv > nets.md
grep -q "| pressure |" nets.md || fail "eval nets printed no pressure row"
"$fgn" eval steps --model model.h5 --data labels.h5 --frames-per-scene 3 --backend cpu > steps.md
grep -q "one-step" steps.md || fail "eval steps printed no table"
"$fgn" render fgn.h5 --frames 0,-1 --out pictures
ls pictures/*.png > /dev/null || fail "render wrote no picture"
if command -v ffmpeg > /dev/null; then
  "$fgn" render mps.h5 --out video --width 160 --height 96 --video video/mps.mp4 > /dev/null
  [ -s video/mps.mp4 ] && [ ! -e video/mps.mp4.tmp.mp4 ] || fail "render --video wrote no MP4"
fi
"$fgn" export ply mps.h5 --boundary -o ply > ply.txt
[ "$(grep -c 'mps_000.*ply' ply.txt)" -eq 4 ] && [ -s ply/mps_boundary.ply ] || fail "export ply did not write 4 frames and the boundary"
"$fgn" export gauges mps.h5 --gauge height:0.15,0.15 --gauge pressure:0.15,0.15,0.1 --gauge front:+x -o gauges.csv > /dev/null
[ "$(grep -vc '^#' gauges.csv)" -eq 5 ] && grep -q '^step,time,"height:0.15,0.15","pressure:0.15,0.15,0.1","front:+x"$' gauges.csv ||
  fail "export gauges wrote no header and 4 rows"
cat > bunny.json <<JSON
{"physics": {"l0": 0.05}, "container": {"min": [0.025, 0.025, 0.025], "max": [1.025, 1.025, 1.525]},
 "obstacles": [{"shape": "mesh", "mesh": "$src/scenes/meshes/bunny.obj", "scale": 0.6, "translate": [0.525, 0.525, 0.025]}],
 "fluid": [{"min": [0.225, 0.225, 0.825], "max": [0.825, 0.825, 1.125]}], "run": {"steps": 5}}
JSON
"$fgn" simulate bunny.json --backend cpu -o bunny.h5 --quiet
# A moving container: its walls are stored with every frame, drawn and exported where they were.
cat > moving.json <<'JSON'
{"physics": {"l0": 0.05, "dt": 0.002},
 "container": {"min": [0.025, 0.025, 0.025], "max": [0.525, 0.275, 0.525],
               "motion": {"path": [[0, 0, 0, 0], [0.1, 0.05, 0, 0]]}},
 "fluid": [{"min": [0.025, 0.025, 0.025], "max": [0.525, 0.275, 0.175]}], "run": {"steps": 20}, "output": {"every": 10}}
JSON
"$fgn" simulate moving.json --backend cpu -o moving.h5 --quiet --checkpoint-every 10
"$fgn" render moving.h5 --frames 0,-1 --out moving_pictures --width 160 --height 96 > /dev/null
"$fgn" export ply moving.h5 --boundary -o moving_ply > /dev/null
[ -s moving_ply/moving_boundary_00000.ply ] && [ -s moving_ply/moving_boundary_00002.ply ] ||
  fail "export ply wrote no moving boundary per frame"
cmp -s moving_ply/moving_boundary_00000.ply moving_ply/moving_boundary_00002.ply && fail "the moving boundary did not move"
"$fgn" simulate moving.json --backend cpu --quiet --checkpoint-every 10 --resume moving.h5
expect_error_early() { "$@" > /dev/null 2> err.txt && fail "'$*' was accepted"; grep -q -- "moving boundaries" err.txt || fail "'$*': $(cat err.txt)"; }
expect_error_early "$fgn" generate moving.json --steps 5 --backend cpu -o moving_labels.h5 --quiet
"$fgn" bench breakdown kernels --quick --backend cpu -o bench --quiet
for f in bench/results.json bench/results.md; do [ -s "$f" ] || fail "bench did not write $f"; done
grep -q '"breakdown"' bench/results.json && grep -q '"kernels"' bench/results.json || fail "bench results miss a suite"
grep -q "## kernels" bench/results.md || fail "bench results.md has no kernels section"
# Two runs of the tank as a dam break (its first block stands at the back wall), compared in one
# report; the tank is no experiment, so the verdict may be either.
mkdir -p validate
set +e
"$fgn" validate dam-break mps.h5 fgn.h5 --scene tank.json --out validate > validate.md
rc=$?
set -e
[ $rc -le 1 ] || fail "validate dam-break exited with $rc"
for f in mps_dam_break_series.csv fgn_dam_break_front.png dam_break_runs.csv dam_break_front_runs.png dam_break_column_runs.png; do
  [ -s "validate/$f" ] || fail "validate dam-break did not write $f"
done
[ "$(wc -l < validate/dam_break_runs.csv)" -eq 3 ] || fail "validate dam-break should list 2 runs"
grep -q "best-fit time shift" validate.md || fail "validate dam-break printed no time-shift analysis"
grep -q "initial collapse" validate.md || fail "validate dam-break printed no initial collapse"
"$fgn" stress hard --quick --steps 5 --backend cpu -o stress --quiet
grep -q "single_particle" stress/stress.md && [ -s stress/stress.json ] || fail "stress wrote no report"
grep -q "| small_tank_single_particle | FGN | 2 | 5 |" stress/stress.md || fail "stress: a lone particle did not run its 5 steps"
"$fgn" stress hard --quick --steps 5 --dt 0.001 --solver mps --backend cpu -o stress_dt1 --quiet
grep -q "| small_tank_single_particle | MPS | 1 | 5 |" stress_dt1/stress.md || fail "stress --dt 0.001: the hard cases did not run at 1 ms"

# Bad input: exit status 2 and the file and key named.
expect_error "missing.json" "$fgn" simulate missing.json --backend cpu -o bad.h5
expect_error "nosuch" "$fgn" simulate tank.json --nosuch --backend cpu -o bad.h5
expect_error "backend" "$fgn" simulate tank.json --backend gpu -o bad.h5
expect_error "of the FGN solver" "$fgn" simulate tank.json --solver mps --fused --backend cpu -o bad.h5
# --fused on the CPU says that it does not apply there and runs layer by layer.
"$fgn" simulate tank.json --solver fgn --model model.h5 --steps 3 --fused --backend cpu -o fused.h5 --overwrite \
  2> fused_err.txt > /dev/null || fail "simulate --fused on the CPU failed: $(cat fused_err.txt)"
grep -q -- "--fused: the fused kernels are the GPU's" fused_err.txt || fail "simulate --fused on the CPU said nothing of it"
sed 's/"l0": 0.05/"l0": -0.05/' tank.json > bad_l0.json
expect_error "physics.l0" "$fgn" simulate bad_l0.json --backend cpu -o bad.h5
sed 's/"steps": 30/"stepz": 30/' tank.json > bad_key.json
expect_error "run.stepz" "$fgn" simulate bad_key.json --backend cpu -o bad.h5
sed 's/0.05/0.1/' tank.json > coarse.json
expect_error "l0" "$fgn" simulate coarse.json --solver fgn --model model.h5 --backend cpu -o bad.h5
head -c 1000 model.h5 > cut.h5
expect_error "cut.h5" "$fgn" simulate tank.json --solver fgn --model cut.h5 --backend cpu -o bad.h5
expect_error "model.h5" "$fgn" eval nets --model model.h5 --data model.h5 --backend cpu
expect_error "pressure net only" "$fgn" train --net all --residual-weight 1 --data labels.h5 --backend cpu -o bad.h5 --quiet
expect_error "cannot go with --no-divergence" "$fgn" train --net pressure --weight-sum --no-divergence --data labels.h5 --backend cpu -o bad.h5 --quiet
expect_error "drop --layers" "$fgn" train --net pressure --init model.h5 --layers 3 --data labels.h5 --backend cpu -o bad.h5 --quiet
expect_error "no advection network" "$fgn" train --net advection --init tuned_p.h5 --data labels.h5 --backend cpu -o bad.h5 --quiet
expect_error "2 runs and 3 scenes" "$fgn" validate dam-break mps.h5 fgn.h5 --scene tank.json tank.json tank.json --out validate
expect_error "nosuch" "$fgn" bench nosuch --quick -o bench
expect_error "nosuch" "$fgn" stress nosuch --quick -o stress
expect_error "missing.h5" "$fgn" bench breakdown --quick --model missing.h5 -o bench
command -v ffmpeg > /dev/null || expect_error "needs ffmpeg" "$fgn" render mps.h5 --out video --video video/mps.mp4
expect_error "gauge 'depth:1'" "$fgn" export gauges mps.h5 --gauge depth:1 -o bad.csv
sed 's/"scale": 0.6/"scale": 0.6, "side": "above"/' bunny.json > bad_mesh.json
expect_error "obstacles\[0\].side" "$fgn" simulate bad_mesh.json --backend cpu -o bad.h5
echo "smoke: all commands ran"
