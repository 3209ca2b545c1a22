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

# exit_has CODE WHAT TEXT: the last run's exit ($rc) is CODE and its stderr ($L/err) holds TEXT;
# true if so, else the failure is reported (a crash is an exit >= 128, a hang 124)
exit_has() {
  if [ "$rc" -ne "$1" ]; then
    fail "$2: exit $rc, want $1; stderr: $(head -c 400 "$L/err")"
    return 1
  fi
  if ! grep -qF -- "$3" "$L/err"; then
    fail "$2: stderr lacks '$3': $(head -c 400 "$L/err")"
    return 1
  fi
  return 0
}
