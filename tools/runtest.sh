#!/bin/sh
# tools/runtest.sh RESULTS NAME CMD...: run one test, log its output, record pass/fail.
# Prints one PASS/FAIL line; on failure the log's tail too. Exit status is CMD's.
results=$1; name=$2; shift 2
logdir=$(dirname "$results")/test-logs
mkdir -p "$logdir"
log="$logdir/$(echo "$name" | tr '/ ' '__').log"
start=$(date +%s)
"$@" >"$log" 2>&1
rc=$?
secs=$(( $(date +%s) - start ))
if [ $rc -eq 0 ]; then
  echo "PASS $name (${secs}s)"
  echo "pass $name" >>"$results"
else
  echo "FAIL $name (exit $rc, ${secs}s; log: $log)"
  tail -n 40 "$log" | sed 's/^/    /'
  echo "fail $name" >>"$results"
fi
exit $rc
