#!/usr/bin/env bash
# fgn simulate under mpirun, as a user runs it: 2 ranks give the trajectory of one rank with MPS and
# with FGN (same frames, the same particles, positions within 10⁻⁵ m), also when stopped at a
# checkpoint and resumed on 2 ranks or on 1, with a sink and the guard, with an emitter and with
# moving boundaries; bad
# input stops every rank with exit status 2 and the message, without hanging.
#   tests/cli/mpi_simulate.sh FGN_BINARY COMPARE_TOOL MPIEXEC WORK_DIR
set -euo pipefail
fgn=$1
compare=$2
mpiexec=$3
work=$4
here=$(cd "$(dirname "$0")" && pwd)
rm -rf "$work" && mkdir -p "$work"
cd "$work"
cat > dam.json <<'JSON'
{"name": "mpi_dam", "physics": {"l0": 0.05, "dt": 0.002},
 "container": {"min": [0.025, 0.025, 0.025], "max": [2.025, 0.225, 0.625]},
 "fluid": [{"min": [0.025, 0.025, 0.025], "max": [0.825, 0.225, 0.425]}], "run": {"steps": 60}, "output": {"every": 20}}
JSON
test_name=mpi_simulate
expected_status=nonzero  # mpirun may report its own status for a rank that exits with 2
source "$here/expect_error.sh"
mpirun_n() { local n=$1; shift; timeout 300 "$mpiexec" -n "$n" --oversubscribe "$@"; }

"$fgn" simulate dam.json --backend cpu -o one.h5 --quiet
mpirun_n 2 "$fgn" simulate dam.json --backend cpu -o two.h5 --quiet
[ -s two_steps.csv ] && [ "$(wc -l < two_steps.csv)" -eq 61 ] || fail "the 2-rank run wrote no step log of 60 steps"
"$compare" --by-id 1e-5 two.h5 one.h5 || fail "the 2-rank trajectory differs from the 1-rank one"
# Checkpoints: 40 steps on 2 ranks, then resumed to 60 on 2 ranks, and (from a copy) on 1 rank; both
# end as the uninterrupted run.
mpirun_n 2 "$fgn" simulate dam.json --backend cpu -o part.h5 --steps 40 --checkpoint-every 20 --quiet
[ -s part.ckpt.h5 ] || fail "the 2-rank run wrote no checkpoint"
cp part.h5 part1.h5 && cp part.ckpt.h5 part1.ckpt.h5 && cp part_steps.csv part1_steps.csv
mpirun_n 2 "$fgn" simulate dam.json --backend cpu --steps 60 --checkpoint-every 20 --resume part.h5 --quiet
"$compare" --by-id 1e-5 part.h5 one.h5 || fail "the resumed 2-rank trajectory differs from the uninterrupted one"
[ "$(wc -l < part_steps.csv)" -eq 61 ] || fail "the resumed step log does not hold 60 steps"
"$fgn" simulate dam.json --backend cpu --steps 60 --checkpoint-every 20 --resume part1.h5 --quiet
"$compare" --by-id 1e-5 part1.h5 one.h5 || fail "the 2-rank checkpoint resumed on 1 rank differs from the uninterrupted run"
# FGN with the shipped model likewise, over 40 steps. The ranks sum in other orders than one rank
# does, and the collapse amplifies that rounding: on this dam the 1- and 2-rank FGN runs agree to
# 2e-7 m up to step 40, then part by 6e-5 m at step 50, 1e-4 m at step 70 and 1e-3 m at step 120
# (graph 2 built by its own search instead: 1.5e-4 m at step 120, 1.6e-3 m at step 170).
"$fgn" simulate dam.json --solver fgn --backend cpu -o one_fgn.h5 --steps 40 --quiet
mpirun_n 2 "$fgn" simulate dam.json --solver fgn --backend cpu -o two_fgn.h5 --steps 40 --quiet
"$compare" --by-id 1e-5 two_fgn.h5 one_fgn.h5 || fail "the 2-rank FGN trajectory differs from the 1-rank one"
# A sink in the front's way and guard mode under a low speed limit: 2 ranks drain and slow the same
# particles as 1 (the step log's drained and clamped columns).
sed -e 's/"run": {"steps": 60}/"run": {"steps": 40}, "solver": {"max_speed": 0.8}/' \
    -e 's/"fluid": \[/"sinks": [{"min": [0.78, 0, 0], "max": [1.4, 0.3, 0.12]}], "fluid": [/' dam.json > sink.json
for solver in mps fgn; do
  "$fgn" simulate sink.json --solver $solver --backend cpu -o sink1_$solver.h5 --guard --quiet
  mpirun_n 2 "$fgn" simulate sink.json --solver $solver --backend cpu -o sink2_$solver.h5 --guard --quiet
  "$compare" --by-id 1e-4 sink2_$solver.h5 sink1_$solver.h5 || fail "the 2-rank $solver run with a sink and the guard differs"
  for f in sink1_${solver}_steps.csv sink2_${solver}_steps.csv; do
    awk -F, 'NR == 1 { for (i = 1; i <= NF; ++i) col[$i] = i; next }
             { d = $col["drained"]; c += $col["clamped"] } END { exit !(d > 0 && c > 0) }' "$f" ||
      fail "$f: no particle drained or slowed by the guard"
  done
done
# An emitter above a shallow pool: 2 ranks let in the same particles as 1, also when stopped at a
# checkpoint and resumed (the schedule replayed).
cat > emit.json <<'JSON'
{"name": "mpi_emit", "physics": {"l0": 0.05, "dt": 0.002},
 "container": {"min": [0.025, 0.025, 0.025], "max": [2.025, 0.225, 0.625]},
 "fluid": [{"min": [0.025, 0.025, 0.025], "max": [2.025, 0.225, 0.125]}],
 "emitters": [{"shape": "rect", "center": [1.0, 0.125, 0.45], "velocity": [0, 0, -2], "size": [0.6, 0.15]}],
 "run": {"steps": 40}, "output": {"every": 10}}
JSON
"$fgn" simulate emit.json --backend cpu -o emit1.h5 --quiet
mpirun_n 2 "$fgn" simulate emit.json --backend cpu -o emit2.h5 --steps 20 --checkpoint-every 10 --quiet
mpirun_n 2 "$fgn" simulate emit.json --backend cpu --steps 40 --resume emit2.h5 --quiet
"$compare" --by-id 1e-5 emit2.h5 emit1.h5 || fail "the resumed 2-rank run with an emitter differs from the 1-rank run"
awk -F, 'NR == 1 { for (i = 1; i <= NF; ++i) col[$i] = i; next } { e = $col["emitted"] } END { exit !(e == 144) }' \
  emit2_steps.csv || fail "emit2_steps.csv: the emitted column does not end at 4 layers of 36"
# Moving boundaries (a shaken tank, an obstacle pushed through the water): 2 ranks give the 1-rank
# trajectory, the walls' positions in every frame included, also when stopped at a checkpoint and
# resumed, with both solvers.
cat > moving.json <<'JSON'
{"name": "mpi_moving", "physics": {"l0": 0.05, "dt": 0.002},
 "container": {"min": [0.025, 0.025, 0.025], "max": [2.025, 0.225, 0.625],
               "motion": {"oscillation": {"amplitude": [0.05, 0, 0], "period": 0.4}}},
 "fluid": [{"min": [0.025, 0.025, 0.025], "max": [2.025, 0.225, 0.225], "cut_obstacles": true}],
 "obstacles": [{"shape": "box", "min": [0.725, 0.075, 0.125], "max": [0.875, 0.175, 0.425],
                "motion": {"path": [[0, 0, 0, 0], [1, 0.5, 0, 0]]}}],
 "run": {"steps": 40}, "output": {"every": 10}}
JSON
for solver in mps fgn; do
  "$fgn" simulate moving.json --solver $solver --backend cpu -o moving1_$solver.h5 --quiet
  mpirun_n 2 "$fgn" simulate moving.json --solver $solver --backend cpu -o moving2_$solver.h5 --steps 20 \
    --checkpoint-every 10 --quiet
  mpirun_n 2 "$fgn" simulate moving.json --solver $solver --backend cpu --steps 40 --resume moving2_$solver.h5 --quiet
  "$compare" --by-id 1e-5 moving2_$solver.h5 moving1_$solver.h5 ||
    fail "the resumed 2-rank $solver run with moving boundaries differs from the 1-rank run"
done

expect_error "two.h5" mpirun_n 2 "$fgn" simulate dam.json --backend cpu -o two.h5 --quiet
expect_error "dt" mpirun_n 2 "$fgn" simulate dam.json --backend cpu --steps 60 --dt 0.001 --resume part.h5 --quiet
sed 's/"l0": 0.05/"l0": -1/' dam.json > bad.json
expect_error "physics.l0" mpirun_n 2 "$fgn" simulate bad.json --backend cpu -o b.h5 --quiet
echo "mpi_simulate: ok"
