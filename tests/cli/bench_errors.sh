#!/usr/bin/env bash
# The benchmark programs on bad input: a missing scene, an option value that is no number or too
# small, a JSON report that cannot be written. Each must exit with status 2 and a message naming
# what is wrong, and leave no report behind; a good run writes a whole report.
#   tests/cli/bench_errors.sh FGN_BENCH_FGN FGN_BENCH_MPS WORK_DIR
set -euo pipefail
bench_fgn=$1
bench_mps=$2
work=$3
here=$(cd "$(dirname "$0")" && pwd)
rm -rf "$work" && mkdir -p "$work"
cd "$work"
cat > tank.json <<'JSON'
{
  "name": "bench_tank",
  "physics": {"l0": 0.05, "dt": 0.002},
  "container": {"min": [0.025, 0.025, 0.025], "max": [0.425, 0.275, 0.425]},
  "fluid": [{"shape": "box", "min": [0.025, 0.025, 0.025], "max": [0.225, 0.275, 0.275]}]
}
JSON
test_name=bench_errors
source "$here/expect_error.sh"
for b in "$bench_fgn" "$bench_mps"; do
  expect_error "missing.json" "$b" --backend cpu --scenes missing.json
  expect_error "\-\-steps" "$b" --backend cpu --scenes tank.json --steps ten
  expect_error "\-\-steps" "$b" --backend cpu --scenes tank.json --steps 0
  expect_error "\-\-warmup" "$b" --backend cpu --scenes tank.json --warmup 2x
  expect_error "no_such_dir/report.json" "$b" --backend cpu --scenes tank.json --steps 1 --warmup 0 \
    --json no_such_dir/report.json
  [ ! -e no_such_dir ] || fail "$b made a folder for a report it could not write"
  "$b" --backend cpu --scenes tank.json --steps 2 --warmup 1 --json report.json > out.txt
  grep -q '"rows"' report.json && tail -1 report.json | grep -q '^]}$' || fail "$b wrote no whole report"
  grep -q "bench_tank" report.json || fail "$b's report has no row of the scene"
  [ ! -e report.json.tmp ] || fail "$b left its temporary report"
  rm -f report.json
done
expect_error "missing.h5" "$bench_fgn" --backend cpu --scenes tank.json --model missing.h5
echo "bench_errors: ok"
