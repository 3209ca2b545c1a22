#!/bin/sh
# tools/summarize.sh RESULTS: the closing line of make check, "N passed, N failed".
results=$1
p=$(grep -c '^pass ' "$results" 2>/dev/null); p=${p:-0}
f=$(grep -c '^fail ' "$results" 2>/dev/null); f=${f:-0}
echo "make check: $p passed, $f failed"
[ "$f" -eq 0 ] && [ "$p" -gt 0 ]
