#!/usr/bin/env bash
# Runs `make test` N times in a row (default 3) and prints each failure:
# the run, its time and the failing tests. Exits 1 if any run failed.
# Usage: scripts/soak-tests.sh [N]   (logs in target/soak/run-K.log)
set -uo pipefail
n=${1:-3}
cd "$(dirname "$0")/.."
mkdir -p target/soak
failed=0
for k in $(seq 1 "$n"); do
  log="target/soak/run-$k.log"
  t0=$(date +%s)
  if make test >"$log" 2>&1; then
    echo "soak: run $k of $n passed in $(( $(date +%s) - t0 )) s"
  else
    failed=$((failed + 1))
    echo "soak: run $k of $n FAILED after $(( $(date +%s) - t0 )) s (log: $log)"
    grep -E '^test .* FAILED$|^    [a-z_:]+$|panicked at|^error' "$log" | head -40 | sed 's/^/  /'
  fi
done
echo "soak: $((n - failed)) of $n runs passed"
[ "$failed" -eq 0 ]
