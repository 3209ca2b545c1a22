# lib.sh: helpers shared by sdray's shell tests (sourced; run from the repository root).
# fail WHAT counts and prints a failure; ok counts a passed check. Each test prints its own
# summary from $checks and $fails and exits non-zero when fails > 0.
fails=0
checks=0

fail() {
  echo "FAIL: $*"
  fails=$((fails + 1))
}

ok() {
  checks=$((checks + 1))
}
