#!/usr/bin/env bash
# Checkpoint and restart with real kills, on the CPU (or the GPU): an MPS run with --checkpoint-every is killed
# with SIGKILL after a checkpoint exists, resumed and killed again a few times, then resumed to the
# end. The trajectory must then open, hold exactly the frames of an uninterrupted run, each equal to
# it byte for byte, with a sidecar listing every frame and a step log equal to its log; resuming
# against a changed time step or without a checkpoint must fail with exit status 2. With BACKEND
# cuda (scripts/gpu-check.sh) the same runs are made on the GPU, whose steps are deterministic too
# (fixed-order sums), so the same byte-for-byte comparisons apply.
#   tests/cli/checkpoint_kill.sh FGN_BINARY COMPARE_TOOL WORK_DIR [BACKEND]   (default cpu)
set -euo pipefail
fgn=$1
compare=$2
work=$3
backend=${4:-cpu}
rm -rf "$work" && mkdir -p "$work"
cd "$work"
cat > tank.json <<'JSON'
{
  "name": "ckpt_tank",
  "physics": {"l0": 0.05, "dt": 0.002},
  "container": {"min": [0.025, 0.025, 0.025], "max": [0.725, 0.275, 0.625]},
  "fluid": [{"shape": "box", "min": [0.025, 0.025, 0.025], "max": [0.275, 0.275, 0.375]},
            {"shape": "box", "min": [0.425, 0.025, 0.325], "max": [0.575, 0.175, 0.475]}],
  "solver": {"mps": {"cg_warm_start": true}},
  "run": {"steps": 1200},
  "output": {"every": 5}
}
JSON
fail() { echo "checkpoint_kill: $*" >&2; exit 1; }
run_opts=(--solver mps --backend "$backend" --quiet)

"$fgn" simulate tank.json "${run_opts[@]}" -o ref.h5

# Starts the run in the background ($pid), waits until it has written a checkpoint it did not start
# from, then kills it at a random moment of the next few steps. Returns 1 when it finished first.
kill_after_checkpoint() {
  local before
  before=$(stat -c %i run.ckpt.h5 2> /dev/null || echo none)
  "$fgn" simulate "$scene_file" "${run_opts[@]}" --checkpoint-every 25 "$@" 2> run_err.txt &
  local pid=$!
  while kill -0 "$pid" 2> /dev/null; do
    local now
    now=$(stat -c %i run.ckpt.h5 2> /dev/null || echo none)
    if [ "$now" != none ] && [ "$now" != "$before" ]; then
      sleep "$(printf '0.%03d' $((RANDOM % 250)))"
      if kill -9 "$pid" 2> /dev/null; then
        wait "$pid" 2> /dev/null || true
        return 0
      fi
      break
    fi
    sleep 0.01
  done
  wait "$pid" || fail "the run failed: $(cat run_err.txt)"
  return 1
}

scene_file=tank.json
kills=0
if kill_after_checkpoint -o run.h5; then kills=$((kills + 1)); fi
for _ in 1 2 3 4; do
  [ -f run.ckpt.h5 ] || fail "no checkpoint next to the killed run"
  if kill_after_checkpoint --resume run.h5; then kills=$((kills + 1)); else break; fi
done
[ "$kills" -ge 1 ] || fail "the run finished before it could be killed"
echo "checkpoint_kill: killed $kills times"

# Refusals: another dt, and a trajectory without a checkpoint.
set +e
"$fgn" simulate tank.json "${run_opts[@]}" --resume run.h5 --dt 0.001 > out.txt 2> err.txt
rc=$?
set -e
[ $rc -eq 2 ] || fail "resuming with another dt exited with $rc, expected 2 ($(cat err.txt))"
grep -q "run.ckpt.h5" err.txt && grep -q "dt" err.txt || fail "the refusal does not name the file and dt: $(cat err.txt)"
set +e
"$fgn" simulate tank.json "${run_opts[@]}" --resume ref.h5 > out.txt 2> err.txt
rc=$?
set -e
[ $rc -eq 2 ] || fail "resuming without a checkpoint exited with $rc, expected 2 ($(cat err.txt))"
grep -q "ref.ckpt.h5" err.txt || fail "the refusal does not name the missing checkpoint: $(cat err.txt)"

# To the end.
"$fgn" simulate tank.json "${run_opts[@]}" --checkpoint-every 25 --resume run.h5
"$compare" run.h5 ref.h5 || fail "the resumed trajectory differs from the uninterrupted one"
frames=$(grep -c "<Time " run.xdmf)
[ "$frames" -eq 241 ] || fail "the sidecar lists $frames frames, expected 241"
awk -F, 'NR > 1 && $1 != NR - 1 { bad = 1 } END { exit bad || NR != 1201 }' run_steps.csv ||
  fail "the step log does not hold steps 1..1200 once each"
cmp -s run_steps.csv ref_steps.csv || fail "the step log differs from the reference's"
# A fresh run over the trajectory removes the checkpoint of the run it replaces.
"$fgn" simulate tank.json "${run_opts[@]}" --steps 10 -o run.h5 --overwrite
[ ! -e run.ckpt.h5 ] || fail "the checkpoint of a replaced trajectory was left next to the new one"

# A moving container: killed once after a checkpoint, resumed; its walls too equal the uninterrupted run's.
cat > moving.json <<'JSON'
{
  "name": "ckpt_moving",
  "physics": {"l0": 0.05, "dt": 0.002},
  "container": {"min": [0.025, 0.025, 0.025], "max": [0.725, 0.275, 0.625],
                "motion": {"oscillation": {"amplitude": [0.03, 0, 0], "period": 0.5}}},
  "fluid": [{"shape": "box", "min": [0.025, 0.025, 0.025], "max": [0.725, 0.275, 0.225]}],
  "run": {"steps": 600},
  "output": {"every": 5}
}
JSON
"$fgn" simulate moving.json "${run_opts[@]}" -o moving_ref.h5
rm -f run.h5 run.ckpt.h5 run.xdmf run_steps.csv
scene_file=moving.json
kill_after_checkpoint -o run.h5 || fail "the moving run finished before it could be killed"
"$fgn" simulate moving.json "${run_opts[@]}" --checkpoint-every 25 --resume run.h5
"$compare" run.h5 moving_ref.h5 || fail "the resumed moving-container trajectory differs from the uninterrupted one"
echo "checkpoint_kill: ok"
