#!/usr/bin/env bash
# gfimu-replay --smooth end to end on a simulated hand-held log: the smoothed EST has the
# filter's rows and columns, a lower error against the simulator's truth, and the option
# contract (usage errors, no partial output).  usage: smooth.sh BIN_DIR PLAN_CONFIG
set -u
BIN=$1 PLAN=$2
. "$(dirname "$0")/lib.sh" smooth

"$BIN/gfimu-sim" --config "$PLAN" --out "$W/run" --motion hand --seconds 20 --seed 3 2>/dev/null
"$BIN/gfimu-replay" --config "$PLAN" --input "$W/run.csv" --output "$W/f.csv" > "$W/f.out" 2>&1
expect "gfimu-replay (filter) exits 0" '[ $? = 0 ]'
"$BIN/gfimu-replay" --config "$PLAN" --input "$W/run.csv" --output "$W/s.csv" --smooth > "$W/s.out" 2>&1
expect "gfimu-replay --smooth exits 0" '[ $? = 0 ]'
"$BIN/gfimu-replay" --config "$PLAN" --input "$W/run.csv" --output "$W/l.csv" --smooth --lag 0.2 > "$W/l.out" 2>&1
expect "gfimu-replay --smooth --lag 0.2 exits 0" '[ $? = 0 ]'
expect "the same header" '[ "$(head -1 "$W/s.csv")" = "$(head -1 "$W/f.csv")" ] && [ "$(head -1 "$W/l.csv")" = "$(head -1 "$W/f.csv")" ]'
expect "the same rows: one per sample, the same t" \
  '[ "$(wc -l < "$W/s.csv")" = "$(wc -l < "$W/f.csv")" ] && [ "$(cut -d, -f1 "$W/s.csv" | md5sum)" = "$(cut -d, -f1 "$W/f.csv" | md5sum)" ] && [ "$(cut -d, -f1 "$W/l.csv" | md5sum)" = "$(cut -d, -f1 "$W/f.csv" | md5sum)" ]'
expect "the flags are the filter's" '[ "$(cut -d, -f20 "$W/s.csv" | md5sum)" = "$(cut -d, -f20 "$W/f.csv" | md5sum)" ]'
expect "the states differ from the filter's" '[ "$(cut -d, -f5-7 "$W/s.csv" | md5sum)" != "$(cut -d, -f5-7 "$W/f.csv" | md5sum)" ]'
expect "no NaN or Inf" '! grep -qiE "nan|inf" "$W/s.csv" "$W/l.csv"'
expect "--smooth says how many rows it smoothed" 'grep -q "5000 of 5000 rows smoothed (RTS" "$W/s.out"'

# RMS of w (deg/s) against run.truth.csv after a 2 s warm-up; rows match one to one.
wrms() {
  paste -d, "$1" "$W/run.truth.csv" | awk -F, -v n="$(head -1 "$1" | tr , '\n' | wc -l)" '
    NR > 1 && $1 >= 2 { for (i = 5; i <= 7; ++i) { e = $i - $(n + i); s += e * e }; c += 3 }
    END { printf "%.4f", sqrt(s / c) * 57.29577951308232 }'
}
wf=$(wrms "$W/f.csv") ws=$(wrms "$W/s.csv") wl=$(wrms "$W/l.csv")
expect "RTS-smoothed w RMS $ws deg/s < 0.8 x the filter's $wf" "awk -v s=$ws -v f=$wf 'BEGIN{exit !(s < 0.8 * f)}'"
expect "fixed-lag (0.2 s) w RMS $wl deg/s between the two" "awk -v s=$ws -v l=$wl -v f=$wf 'BEGIN{exit !(s < l && l < f)}'"

# Options and the bad-input contract.
"$BIN/gfimu-replay" --config "$PLAN" --input "$W/run.csv" --output "$W/o1.csv" --lag 0.1 > "$W/o1.err" 2>&1
expect "--lag without --smooth is a usage error" '[ $? = 2 ] && grep -q "needs --smooth" "$W/o1.err" && [ ! -e "$W/o1.csv" ]'
"$BIN/gfimu-replay" --config "$PLAN" --input "$W/run.csv" --output "$W/o2.csv" --smooth --lag 0 > "$W/o2.err" 2>&1
expect "--lag 0 is a usage error" '[ $? = 2 ] && grep -q "\-\-lag must be" "$W/o2.err"'
echo keep > "$W/keep.csv"
awk -F, -v OFS=, 'NR==3000{$4="x"}1' "$W/run.csv" > "$W/bad.csv"
"$BIN/gfimu-replay" --config "$PLAN" --input "$W/bad.csv" --output "$W/keep.csv" --smooth > "$W/o3.err" 2>&1
expect "a failed --smooth run leaves the existing output and no temporary file" \
  '[ $? = 1 ] && [ "$(cat "$W/keep.csv")" = keep ] && grep -q "bad.csv:3000:" "$W/o3.err" && [ -z "$(ls "$W" | grep tmp)" ]'
"$BIN/gfimu-replay" --help > "$W/help" 2>&1
expect "--help documents --smooth and --lag" 'grep -q "^  --smooth" "$W/help" && grep -q "^  --lag S" "$W/help"'

finish
