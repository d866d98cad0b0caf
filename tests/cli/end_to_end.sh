#!/usr/bin/env bash
# The CLI end to end on short simulated logs: gfimu-sim -> gfimu-calibrate -> gfimu-replay,
# and the bad-input contract (non-zero exit, message with file and line, no partial or
# clobbered output).  usage: end_to_end.sh BIN_DIR PLAN_CONFIG
set -u
BIN=$1 PLAN=$2
. "$(dirname "$0")/lib.sh" e2e

"$BIN/gfimu-sim" --config "$PLAN" --out "$W/cal" --motion calibration --seconds 60 --perturb-mm 0.5 --perturb-deg 0.5 \
  --offset-std 0.1 --geom-seed 7 --seed 1 --with-ref 2>/dev/null
"$BIN/gfimu-sim" --config "$PLAN" --out "$W/run" --motion table --seconds 10 --perturb-mm 0.5 --perturb-deg 0.5 \
  --offset-std 0.1 --geom-seed 7 --seed 2 --with-ref 2>/dev/null
expect "gfimu-sim writes log, truth and configs" '[ -s "$W/cal.csv" ] && [ -s "$W/run.truth.csv" ] && [ -s "$W/run.true.yaml" ]'
rows_in=$(grep -vc '^#' "$W/run.csv")
expect "gfimu-sim log has a header and 2500 samples" '[ "$rows_in" = 2501 ]'

cp "$PLAN" "$W/plan.yaml"; cksum_before=$(cksum < "$W/plan.yaml")
"$BIN/gfimu-calibrate" --config "$W/plan.yaml" --input "$W/cal.csv" --output "$W/cal.yaml" > "$W/cal.report" 2>&1
expect "gfimu-calibrate exits 0" '[ $? = 0 ]'
expect "calibrated config has a calibration block with 12 rows" \
  '[ "$(grep -c "^    - \[" "$W/cal.yaml")" = 12 ] && grep -q "^  offset: \[" "$W/cal.yaml"'
expect "the input config is untouched" '[ "$(cksum < "$W/plan.yaml")" = "$cksum_before" ]'
expect "the report lists every sensor" '[ "$(grep -cE "^S[0-9]+ " "$W/cal.report")" = 12 ]'
"$BIN/gfimu-calibrate" --config "$W/plan.yaml" --input "$W/cal.csv" --output "$W/plan.yaml" > "$W/same.out" 2>&1
expect "gfimu-calibrate refuses to overwrite its input config" '[ $? = 1 ] && grep -q "refusing" "$W/same.out" && [ "$(cksum < "$W/plan.yaml")" = "$cksum_before" ]'

"$BIN/gfimu-replay" --config "$W/plan.yaml" --input "$W/run.csv" --output "$W/plan.est.csv" > "$W/plan.out" 2>&1
"$BIN/gfimu-replay" --config "$W/cal.yaml" --input "$W/run.csv" --output "$W/cal.est.csv" > "$W/cal.out" 2>&1
expect "gfimu-replay exits 0" '[ $? = 0 ]'
expect "EST header starts with the contract columns" \
  '[ "$(head -1 "$W/cal.est.csv" | cut -d, -f1-10)" = "t,ax,ay,az,wx,wy,wz,dwx,dwy,dwz" ]'
expect "one EST row per input sample" '[ "$(wc -l < "$W/cal.est.csv")" = "$rows_in" ]'
expect "EST t equals the input t" \
  '[ "$(grep -v "^#" "$W/run.csv" | tail -n +2 | cut -d, -f1 | md5sum)" = "$(tail -n +2 "$W/cal.est.csv" | cut -d, -f1 | md5sum)" ]'
expect "no NaN or Inf in the output" '! grep -qiE "nan|inf" "$W/cal.est.csv"'
# Calibration beats the construction plan on w and comes close to the true parameters
# (gfimu-replay scores against the ref_* columns).
"$BIN/gfimu-replay" --config "$W/run.true.yaml" --input "$W/run.csv" --output "$W/true.est.csv" > "$W/true.out" 2>&1
wmax() { awk '/w    deg/{m=$4; if ($6>m) m=$6; if ($8>m) m=$8; print m}' "$1"; }
wp=$(wmax "$W/plan.out"); wc_=$(wmax "$W/cal.out"); wt=$(wmax "$W/true.out")
expect "calibration: w RMS plan $wp -> calibrated $wc_ deg/s (true parameters $wt)" \
  "awk -v a=$wp -v b=$wc_ -v c=$wt 'BEGIN{exit !(b*3 < a && b < 1.2*c)}'"

# Bad input.
awk -F, -v OFS=, 'NR==40{$3="abc"}1' "$W/run.csv" > "$W/text.csv"
"$BIN/gfimu-replay" --config "$W/cal.yaml" --input "$W/text.csv" --output "$W/o1.csv" > "$W/o1.err" 2>&1
rc=$?
expect "a text field: exit 1 naming file, line 40 and the column" \
  '[ $rc = 1 ] && grep -q "text.csv:40: column" "$W/o1.err"'
expect "no partial output after an error" '[ ! -e "$W/o1.csv" ] && [ -z "$(ls "$W" | grep tmp)" ]'
echo keep > "$W/keep.csv"
awk 'NR==2000{$0="1,2,3"}1' "$W/run.csv" > "$W/late.csv"
"$BIN/gfimu-replay" --config "$W/cal.yaml" --input "$W/late.csv" --output "$W/keep.csv" > "$W/late.err" 2>&1
expect "an existing output survives a failed run" '[ $? = 1 ] && [ "$(cat "$W/keep.csv")" = keep ] && grep -q "late.csv:2000:" "$W/late.err"'
"$BIN/gfimu-replay" --config "$W/cal.yaml" --input "$W/nope.csv" --output "$W/o2.csv" > "$W/o2.err" 2>&1
expect "a missing input is named" '[ $? = 1 ] && grep -q "nope.csv" "$W/o2.err"'
printf 'sensors:\n  - name: S1\n    position: [0, 0\n' > "$W/broken.yaml"
"$BIN/gfimu-replay" --config "$W/broken.yaml" --input "$W/run.csv" --output "$W/o3.csv" > "$W/o3.err" 2>&1
expect "a YAML syntax error names the file" '[ $? = 1 ] && grep -q "broken.yaml:" "$W/o3.err"'
"$BIN/gfimu-replay" --config "$W/cal.yaml" --input "$W/run.csv" > "$W/o4.err" 2>&1
expect "a missing option is a usage error (exit 2)" '[ $? = 2 ] && grep -q "missing --output" "$W/o4.err"'
"$BIN/gfimu-sim" --config "$PLAN" --out "$W/z" --motion zrot --seconds 20 --with-ref 2>/dev/null
"$BIN/gfimu-calibrate" --config "$W/plan.yaml" --input "$W/z.csv" --output "$W/z.yaml" > "$W/z.err" 2>&1
expect "an under-excited calibration run is refused, naming the entries" \
  '[ $? = 1 ] && grep -q "wx\^2" "$W/z.err" && [ ! -e "$W/z.yaml" ]'
"$BIN/gfimu-calibrate" --config "$W/plan.yaml" --input "$W/run.csv" --output "$W/o5.yaml" > /dev/null 2>&1 <<< ""
grep -v '^#' "$W/run.csv" | cut -d, -f1-13 > "$W/noref.csv"
"$BIN/gfimu-calibrate" --config "$W/plan.yaml" --input "$W/noref.csv" --output "$W/o6.yaml" > "$W/o6.err" 2>&1
expect "calibration without ref_* columns is refused" '[ $? = 1 ] && grep -q "no ref_\* columns" "$W/o6.err" && grep -q "method static" "$W/o6.err"'
for t in gfimu-replay gfimu-calibrate gfimu-sim; do
  "$BIN/$t" --help > "$W/help" 2>&1; expect "$t --help" '[ $? = 0 ] && grep -q "^usage: $t" "$W/help"'
done

finish
