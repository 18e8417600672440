#!/usr/bin/env bash
# Issue 26's load check: the broker-outage plant test N times in a row
# (default 10) while busy loops load every core; each run must end with
# the station's own final status (with `welds`) retained, which the test
# asserts. Prints each run's result and the count that passed.
# Usage: scripts/plant-outage-soak.sh [N]   (after `cargo test --release --no-run`)
set -uo pipefail
n=${1:-10}
cd "$(dirname "$0")/.."
export ORT_DYLIB_PATH=${ORT_DYLIB_PATH:-$PWD/.cache/onnxruntime/libonnxruntime.so.1.31.1}
it=$(ls -t target/release/deps/it-* 2>/dev/null | grep -v '\.d$' | head -n 1)
if [[ -z $it ]]; then
    echo "plant-outage-soak: no test binary (cargo test --release --locked --no-run)" >&2
    exit 1
fi
busy=()
for _ in $(seq "$(nproc)"); do
    sh -c 'while :; do :; done' &
    busy+=($!)
done
trap 'kill "${busy[@]}" 2>/dev/null' EXIT
passed=0
for k in $(seq 1 "$n"); do
    t0=$(date +%s)
    if out=$("$it" --include-ignored --exact plant::a_broker_outage_loses_no_weld_and_modbus_reads_the_run 2>&1); then
        passed=$((passed + 1))
        echo "plant-outage-soak: run $k of $n passed in $(( $(date +%s) - t0 )) s"
    else
        echo "plant-outage-soak: run $k of $n FAILED after $(( $(date +%s) - t0 )) s"
        grep -E 'panicked at|assert' <<<"$out" | head -n 5 | sed 's/^/  /'
    fi
done
echo "plant-outage-soak: $passed of $n runs passed with $(nproc) busy loops"
[[ $passed -eq $n ]]
