#!/usr/bin/env bash
# Runs the station window under a private Xvfb display and saves a PNG of it.
# usage: scripts/screenshot.sh OUT.png [SECONDS]
set -euo pipefail
out=${1:-docs/screenshot.png}
secs=${2:-6}
root=$(cd "$(dirname "$0")/.." && pwd)
disp=:$((90 + RANDOM % 9))
Xvfb "$disp" -screen 0 1600x1000x24 >/dev/null 2>&1 &
xv=$!
trap 'kill $app $xv 2>/dev/null || true' EXIT
sleep 1
DISPLAY=$disp XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-/tmp} "$root/target/release/ylgs" &
app=$!
sleep "$secs"
kill -0 "$app" || { echo "screenshot: the app exited early" >&2; exit 1; }
DISPLAY=$disp import -window root "$out"
echo "screenshot: $out"
