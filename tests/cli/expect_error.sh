# Sourced by the command-line tests: fail MESSAGE, and expect_error PATTERN COMMAND..., which
# requires that COMMAND exits with status 2 (bad input) and that its message names PATTERN.
# The sourcing script sets test_name first; both write out.txt and err.txt in the current folder.
fail() { echo "$test_name: $*" >&2; exit 1; }
expect_error() {
  local pattern=$1
  shift
  set +e
  "$@" > out.txt 2> err.txt
  local rc=$?
  set -e
  [ $rc -eq 2 ] || fail "'$*' exited with $rc, expected 2 ($(cat err.txt))"
  grep -q -- "$pattern" err.txt || fail "'$*': the message does not name '$pattern': $(cat err.txt)"
}
