#!/bin/bash
# End to end in the guest: gfimud on real kernel devices, watched by gfimuctl, and the
# daemon's raw recording replayed by gfimu-replay must give the same states.
#   e2e.sh can   CAN backend on vcan0 with SYNC; gfimu-cansim plays the four nodes.
#   e2e.sh spi   SPI backend on the four emulated ADXL355 (gfimu_spi_adxl355), data-ready
#                edges on gpio-sim line 17 made by toggling its pull.
set -u
kind=$1
W=/tmp/kt-e2e-$kind
rm -rf "$W"; mkdir -p "$W"
pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null; done; }
trap cleanup EXIT
fail() { echo "e2e-$kind: FAIL: $*"; [ -f "$W/gfimud.log" ] && tail -20 "$W/gfimud.log"; exit 1; }

case $kind in
  can)
    sed -e "s/interface: can0/interface: $GFIMU_KT_CAN/" -e "s#path: /run/gfimu/gfimu.sock#path: $W/g.sock#" \
      config/can-4-nodes.yaml > "$W/cfg.yaml"
    printf 'recording:\n  path: %s/rec.csv\n' "$W" >> "$W/cfg.yaml"
    gfimu-cansim --config "$W/cfg.yaml" --seconds 60 --seed 3 > /dev/null 2> "$W/cansim.log" &
    pids+=($!)
    ;;
  spi)
    sed -e "s#chip: /dev/gpiochip0#chip: $GFIMU_KT_GPIOCHIP#" -e "s#path: /run/gfimu/gfimu.sock#path: $W/g.sock#" \
      -e "s/^  group: gfimu//" -e "s/rate: 1000 /rate: 250 /" config/spi-4x-adxl355.yaml > "$W/cfg.yaml"
    printf 'recording:\n  path: %s/rec.csv\n' "$W" >> "$W/cfg.yaml"
    PULL="$GFIMU_KT_GPIO_SYSFS/sim_gpio17/pull"
    [ -w "$PULL" ] || fail "no gpio-sim line 17 ($PULL)"
    ( while :; do echo pull-up > "$PULL"; echo pull-down > "$PULL"; sleep 0.004; done ) &
    pids+=($!)
    ;;
  *) fail "unknown kind $kind" ;;
esac

gfimud --config "$W/cfg.yaml" > "$W/gfimud.log" 2>&1 &
dpid=$!
pids+=($dpid)
for _ in $(seq 100); do [ -S "$W/g.sock" ] && break; sleep 0.1; done
[ -S "$W/g.sock" ] || fail "gfimud did not open its socket"
timeout 60 gfimuctl --socket "$W/g.sock" watch -n 300 --csv > "$W/watch.csv" || fail "gfimuctl watch"
# The shared-memory ring on this kernel (memfd, F_SEAL_FUTURE_WRITE, SCM_RIGHTS, eventfd).
timeout 60 gfimuctl --socket "$W/g.sock" watch --shm -n 100 --csv > "$W/shm.csv" || fail "gfimuctl watch --shm"
gfimuctl --socket "$W/g.sock" status > "$W/status.json" || fail "gfimuctl status"
# STATUS timing: one row per chip or CAN node, each with its samples of the last second.
gfimuctl --socket "$W/g.sock" timing > "$W/timing.txt" || fail "gfimuctl timing"
sed "s/^/e2e-$kind: timing: /" "$W/timing.txt"
[ "$(grep -cE '^(/dev/spidev0\.[0-3]|0x18[1-4]) ' "$W/timing.txt")" = 4 ] || fail "gfimuctl timing: not 4 nodes"
kill -TERM $dpid
wait $dpid || fail "gfimud exit status $?"
[ ! -e "$W/g.sock" ] || fail "socket not removed"

rows=$(($(wc -l < "$W/watch.csv") - 1))
[ "$rows" = 300 ] || fail "watched $rows states, expected 300"
grep -q "\"backend\":\"$( [ $kind = can ] && echo can || echo spi:adxl355)\"" "$W/status.json" || fail "STATUS backend: $(cat "$W/status.json")"
grep -q '"dropped_epochs":0' "$W/status.json" || echo "e2e-$kind: note: $(grep -o '"backend_counters":{[^}]*}' "$W/status.json")"
[ -s "$W/rec.csv" ] || fail "no recording"
gfimu-replay --quiet --config "$W/cfg.yaml" --input "$W/rec.csv" --output "$W/est.csv" || fail "gfimu-replay of the recording"

# Every watched state must equal the replayed row of the same t (columns: watch t,seq,ax..dwz;
# est t,ax..dwz); the shared-memory watcher's too. Gaps in seq are printed, not failed: on
# this emulated CPU a paced backend may drop samples (STATUS "dropped").
same_as_replay() {
  awk -F, -v want="$2" -v what="$1" 'NR == FNR { if (FNR > 1) { est[$1] = $0 }; next }
    FNR == 1 { next }
    { n++; if (!($1 in est)) { missing++; next }
      if (n > 1 && $2 != prev + 1) gaps++
      prev = $2
      split(est[$1], e, ",")
      for (i = 2; i <= 10; i++) { d = $(i + 1) - e[i]; if (d < 0) d = -d; s = (e[i] < 0 ? -e[i] : e[i]); if (d > 1e-9 * (1 + s)) bad++ }
      matched++ }
    END { printf "e2e: %s: %d watched, %d matched, %d missing, %d values differ, %d seq gaps\n", what, n, matched, missing, bad, gaps
          exit !(n == want && matched == want && bad == 0) }' "$W/est.csv" "$3"
}
same_as_replay socket 300 "$W/watch.csv" ||
  fail "daemon and replay disagree ($(grep -o '"recording":{[^}]*}' "$W/status.json"))"
same_as_replay shm 100 "$W/shm.csv" || fail "shared-memory watcher and replay disagree"
echo "e2e-$kind: PASS ($(grep -o '"backend_counters":{[^}]*}' "$W/status.json"))"
