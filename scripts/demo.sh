#!/usr/bin/env bash
# The main job on the bundled sample log, with no hardware and no root:
#  1. gfimu-replay over tests/data/sample-table.csv with its calibrated unit, and the RMS
#     error against the log's reference columns;
#  2. gfimud replaying the same log in real time, watched live with gfimuctl for a few
#     seconds (through the socket, then through the shared-memory ring), then its STATUS,
#     then a clean stop (SIGTERM).
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup-deps.sh demo
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release > /dev/null
cmake --build build -j2 --target gfimu-replay gfimud gfimuctl > /dev/null
BIN=build/src
CFG=tests/data/sample-unit.yaml
LOG=tests/data/sample-table.csv
W=$(mktemp -d /tmp/gfimu-demo-XXXXXX)
DPID=
cleanup() { [ -n "$DPID" ] && kill "$DPID" 2>/dev/null; rm -rf "$W"; }
trap cleanup EXIT

echo "== 1. offline replay: gfimu-replay --config $CFG --input $LOG"
"$BIN/gfimu-replay" --config "$CFG" --input "$LOG" --output "$W/estimate.csv"
echo "first estimates (SI units: m/s^2, rad/s, rad/s^2):"
head -4 "$W/estimate.csv" | cut -d, -f1-10 | column -t -s,

GFIMUD=$(find build -name gfimud -type f -perm -u+x | head -1)
GFIMUCTL=$(find build -name gfimuctl -type f -perm -u+x | head -1)
if [ -z "$GFIMUD" ] || [ -z "$GFIMUCTL" ]; then
  echo "(gfimud is not built in this tree; the daemon part of the demo is skipped)"
  exit 0
fi
echo
echo "== 2. daemon: gfimud replaying the log in real time, watched with gfimuctl"
{ cat "$CFG"
  printf 'backend:\n  type: replay\n  file: %s\n  speed: 1.0\n  loop: true\n' "$PWD/$LOG"
  printf 'socket:\n  path: %s\n' "$W/gfimu.sock"; } > "$W/demo.yaml"
"$GFIMUD" --config "$W/demo.yaml" > "$W/gfimud.log" 2>&1 &
DPID=$!
for _ in $(seq 50); do [ -S "$W/gfimu.sock" ] && break; sleep 0.1; done
[ -S "$W/gfimu.sock" ] || { echo "gfimud did not start:"; cat "$W/gfimud.log"; exit 1; }
echo "gfimuctl watch -n 15 --rate 5 --csv    (3 s of live state)"
"$GFIMUCTL" --socket "$W/gfimu.sock" watch -n 15 --rate 5 --csv | cut -d, -f1-9 | column -t -s,
echo
echo "gfimuctl watch --shm -n 5 --rate 5 --csv    (the same states from the shared-memory ring)"
"$GFIMUCTL" --socket "$W/gfimu.sock" watch --shm -n 5 --rate 5 --csv | cut -d, -f1-9 | column -t -s,
echo
echo "gfimuctl status"
"$GFIMUCTL" --socket "$W/gfimu.sock" status
kill -TERM "$DPID"
wait "$DPID" && echo "gfimud stopped cleanly (exit 0)"
DPID=
