# Sourced by the command-line tests: fail MESSAGE, and expect_error PATTERN COMMAND..., which
# requires that COMMAND exits with status 2 (bad input) and that its message names PATTERN.
# The sourcing script sets test_name first, and may set expected_status=nonzero where a launcher
# (mpirun) reports a status of its own: then any failure but 124 (timeout: it hung) is accepted.
# Both write out.txt and err.txt in the current folder.
fail() { echo "$test_name: $*" >&2; exit 1; }
expect_error() {
  local pattern=$1
  shift
  set +e
  "$@" > out.txt 2> err.txt
  local rc=$?
  set -e
  if [ "${expected_status:-2}" = nonzero ]; then
    [ $rc -ne 0 ] && [ $rc -ne 124 ] || fail "'$*' exited with $rc (124: it hung)"
  else
    [ $rc -eq "${expected_status:-2}" ] || fail "'$*' exited with $rc, expected ${expected_status:-2} ($(cat err.txt))"
  fi
  grep -q -- "$pattern" err.txt || fail "'$*': the message does not name '$pattern': $(cat err.txt)"
}
