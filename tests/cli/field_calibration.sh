#!/usr/bin/env bash
# gfimu-calibrate's field methods end to end (docs/hardware.md, "Calibrating without a
# rotation table"): --method static on gfimu-sim --motion poses, --method gyro on a hand-held
# run with gfimu-sim --gyro-out, the refusals and the choice of method.
#   usage: field_calibration.sh BIN_DIR PLAN_CONFIG
set -u
BIN=$1 PLAN=$2
. "$(dirname "$0")/lib.sh" fieldcal

real=(--perturb-mm 0.5 --perturb-deg 0.5 --scale-std 0.01 --offset-std 0.1 --geom-seed 7)
sim() { "$BIN/gfimu-sim" --config "$PLAN" --out "$W/$1" "${@:2}" "${real[@]}" 2>/dev/null; }
cal() { "$BIN/gfimu-calibrate" --config "$PLAN" --input "$W/$1.csv" --output "$W/$1.cal.yaml" "${@:2}" > "$W/$1.out" 2>&1; }

sim poses --motion poses --poses 12 --pose-seconds 3
expect "gfimu-sim --motion poses: 12 poses of 3 s and 11 turns of 2 s" '[ $(grep -vc "^[#t]" "$W/poses.csv") = $(((12 * 3 + 11 * 2) * 250)) ]'
expect "the poses log has no ref_* columns" '! grep -q ref_ax "$W/poses.csv"'
cal poses --method static
expect "--method static exits 0 and writes CFG_OUT" '[ $? = 0 ] && [ -s "$W/poses.cal.yaml" ] && grep -q "^calibration:" "$W/poses.cal.yaml"'
expect "its report counts the poses" 'grep -q "static calibration: 12 poses (12 still parts" "$W/poses.out"'
# Scales within 0.2 % of the true unit's (|A row's first 3 entries|), per sensor.
scales() { awk '/^calibration:/ { c = 1 } c && /^    - \[/ { gsub(/[][,]/, " "); print sqrt($2 * $2 + $3 * $3 + $4 * $4) }' "$1"; }
worst=$(paste <(scales "$W/poses.true.yaml") <(scales "$W/poses.cal.yaml") | awk '{ d = $1 - $2; d = d < 0 ? -d : d; if (d > m) m = d } END { print m + 0 }')
expect "static scales within 0.002 of the truth (worst $worst)" "awk -v w=$worst 'BEGIN { exit !(w < 0.002) }'"

sim few --motion poses --poses 5
cal few --method static
expect "5 poses: exit 1 naming the count, nothing written" '[ $? = 1 ] && grep -q "5 still poses found.*6 needed" "$W/few.out" && [ ! -e "$W/few.cal.yaml" ]'
cal few
expect "no ref_* columns and no --method: exit 1 naming the methods" \
  '[ $? = 1 ] && grep -q "method static" "$W/few.out" && grep -q "method gyro" "$W/few.out" && [ ! -e "$W/few.cal.yaml" ]'
cal few --method spin
expect "an unknown --method is a usage error" '[ $? = 2 ] && grep -q "table, static, gyro" "$W/few.out"'
cal few --method static --gyro "$W/few.csv"
expect "--gyro without --method gyro is a usage error" '[ $? = 2 ]'
cal few --method gyro
expect "--method gyro without --gyro is a usage error" '[ $? = 2 ]'

sim table --motion calibration --seconds 30 --with-ref
cal table
expect "a log with ref_* columns defaults to --method table" '[ $? = 0 ] && grep -q "condition number of \[Z 1\]" "$W/table.out"'

# The gyro method on an irregular unit (tilted, non-orthogonal triads within +-2.5 cm).
irregular() {
  printf "sensors:\n"
  k=1
  for g in \
    "-0.003469,0.004340,0.011892,0.884906,0.125306,0.448598" \
    "-0.003469,0.004340,0.011892,-0.069183,0.963882,0.257188" \
    "-0.003469,0.004340,0.011892,-0.178329,-0.058685,0.982219" \
    "0.022813,-0.010790,0.007427,0.989274,0.019766,0.144731" \
    "0.022813,-0.010790,0.007427,-0.484080,0.859468,-0.164257" \
    "0.022813,-0.010790,0.007427,-0.334019,0.055338,0.940940" \
    "0.009811,-0.010364,-0.024925,0.957071,-0.289769,0.007033" \
    "0.009811,-0.010364,-0.024925,-0.009665,0.990530,0.136956" \
    "0.009811,-0.010364,-0.024925,0.048959,0.280807,0.958515" \
    "0.023673,-0.010080,-0.009301,0.965831,0.183501,0.183024" \
    "0.023673,-0.010080,-0.009301,-0.066459,0.995268,0.070891" \
    "0.023673,-0.010080,-0.009301,-0.481126,0.133140,0.866482"; do
    IFS=, read -r x y z ax ay az <<< "$g"
    printf "  - {name: S%d, position: [%s, %s, %s], axis: [%s, %s, %s], noise_std: 0.03}\n" $k $x $y $z $ax $ay $az
    k=$((k + 1))
  done
}
irregular > "$W/irregular.yaml"
PLAN=$W/irregular.yaml
sim hand --motion hand --seconds 40 --linear 0 --gyro-out "$W/gyro.csv" --gyro-offset 0.0137 --gyro-rate 800
expect "gfimu-sim --gyro-out writes t,wx,wy,wz at its rate" \
  '[ "$(grep -v "^#" "$W/gyro.csv" | head -1)" = "t,wx,wy,wz" ] && [ $(grep -vc "^[#t]" "$W/gyro.csv") = 32000 ]'
cal hand --method gyro --gyro "$W/gyro.csv"
expect "--method gyro exits 0 and writes CFG_OUT" '[ $? = 0 ] && grep -q "^calibration:" "$W/hand.cal.yaml"'
off=$(sed -n 's/.*clock offset \([-+0-9.]*\) ms.*/\1/p' "$W/hand.out")
expect "the clock offset $off ms within 1 ms of 13.7" "awk -v o=${off:-99} 'BEGIN { d = o - 13.7; exit !(d < 1 && d > -1) }'"
worst=$(paste <(scales "$W/hand.true.yaml") <(scales "$W/hand.cal.yaml") | awk '{ d = $1 - $2; d = d < 0 ? -d : d; if (d > m) m = d } END { print m + 0 }')
expect "gyro scales within 0.015 of the truth (worst $worst)" "awk -v w=$worst 'BEGIN { exit !(w < 0.015) }'"
finish
