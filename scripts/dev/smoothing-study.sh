#!/usr/bin/env bash
# The gains of smoothing (docs/filter.md, "Smoothing"): gfimu's default filter on simulated
# hand-held motion of the paper-like unit (gfimu-sim --motion hand, 60 s at 250 Hz, seeds
# 1-3), scored after a 2 s warm-up: zero lag, gfimu-replay --smooth --lag S (the daemon's
# fixed-lag smoother) and --smooth (RTS over the whole log). Prints a Markdown table.
#   usage: scripts/dev/smoothing-study.sh [BIN_DIR] [OUTDIR]   (default build/src, a temporary folder)
set -euo pipefail
cd "$(dirname "$0")/../.."
BIN=${1:-build/src} PLAN=config/paper-unit.yaml
W=${2:-$(mktemp -d /tmp/gfimu-smoothing-XXXXXX)}
mkdir -p "$W"
seeds="1 2 3" lags="0.02 0.1 0.25 0.5 1"
for s in $seeds; do
  "$BIN/gfimu-sim" --config "$PLAN" --out "$W/hand$s" --motion hand --seconds 60 --seed "$s" --with-ref 2> /dev/null
done
# The first RMS block of gfimu-replay (the EST's states), as the RMS over the three axes:
# a_B (m/s^2), w (deg/s), dw (deg/s^2) summed in squares over the seeds.
row() {
  local name=$1; shift
  for s in $seeds; do
    "$BIN/gfimu-replay" --config "$PLAN" --input "$W/hand$s.csv" --output "$W/est.csv" "$@" 2> /dev/null | head -4
  done | awk -v name="$name" '
    /a_B  m/ { a += $4^2 + $6^2 + $8^2; n++ } /w    deg/ { w += $4^2 + $6^2 + $8^2 } /dw   deg/ { d += $4^2 + $6^2 + $8^2 }
    END { printf "%s|%.3f|%.2f|%.4f\n", name, sqrt(w / (3 * n)), sqrt(d / (3 * n)), sqrt(a / (3 * n)) }'
}
{
  row "zero lag (filter)"
  for l in $lags; do row "fixed lag $l s" --smooth --lag "$l"; done
  row "RTS (--smooth)" --smooth
} | awk -F'|' 'NR == 1 { w0 = $2; d0 = $3; a0 = $4
                         print "| output | w RMS [deg/s] | dw RMS [deg/s^2] | a_B RMS [m/s^2] |"; print "|---|---|---|---|" }
               { printf "| %s | %s (%.2f) | %s (%.2f) | %s (%.2f) |\n", $1, $2, $2 / w0, $3, $3 / d0, $4, $4 / a0 }'
