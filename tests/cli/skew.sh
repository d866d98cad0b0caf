#!/usr/bin/env bash
# gfimu-sim --skew and the sample-instant alignment end to end (docs/filter.md, "Sample
# instants"): node k of the unit read k*S late, the matching delay: per sensor in the
# configs it writes, gfimu-replay with those delays near the unskewed accuracy and with
# filter.align: false far from it; a log's delay_ columns do what the config's delays do.
#   usage: skew.sh BIN_DIR PLAN_CONFIG
set -u
BIN=$1 PLAN=$2
. "$(dirname "$0")/lib.sh" skew

sim() { "$BIN/gfimu-sim" --config "$1" --out "$W/$2" --motion hand --seconds 20 --rate 286 --seed 4 "${@:3}" 2>/dev/null; }
sim "$PLAN" plain
sim "$PLAN" zero --skew 0
expect "--skew 0 changes nothing" 'cmp -s "$W/plain.csv" "$W/zero.csv" && cmp -s "$W/plain.true.yaml" "$W/zero.true.yaml"'
expect "no delay: without a skew" '! grep -q delay "$W/plain.true.yaml"'
sim "$PLAN" skew --skew 0.001
expect "gfimu-sim --skew exits 0" '[ $? = 0 ]'
# The delay of each sensor, in config order (a sensor without a delay: line reads 0).
delays() { awk '/- name:/ { if (n++) print d; d = 0 } /delay:/ { d = $2 } END { print d }' "$1" | tr '\n' ' '; }
want="0 0 0 0.001 0.001 0.001 0.002 0.002 0.002 0.003 0.003 0.003 "
expect "without backend nodes: groups of 3 sensors, node k delay k*S ($(delays "$W/skew.true.yaml"))" \
  '[ "$(delays "$W/skew.true.yaml")" = "$want" ] && [ "$(delays "$W/skew.offsetadj.yaml")" = "$want" ]'
expect "the skewed log differs from the unskewed only in nodes 1-3" \
  '[ "$(grep -v "^#" "$W/skew.csv" | cut -d, -f1-4 | md5sum)" = "$(grep -v "^#" "$W/plain.csv" | cut -d, -f1-4 | md5sum)" ] &&
   [ "$(grep -v "^#" "$W/skew.csv" | cut -d, -f5 | md5sum)" != "$(grep -v "^#" "$W/plain.csv" | cut -d, -f5 | md5sum)" ]'
expect "the truth is the row's" 'cmp -s "$W/plain.truth.csv" "$W/skew.truth.csv"'
# A unit with chips: its nodes are the chips, in backend.nodes order (here S10-S12 first).
{ grep -v '^backend' "$PLAN"; printf 'backend:\n  type: spi\n  nodes:\n'
  for c in "S10 S11 S12" "S1 S2 S3" "S4 S5 S6" "S7 S8 S9"; do
    set -- $c; printf '    - {device: /dev/spidev0.%d, axes: {x: %s, y: %s, z: %s}}\n' "${1#S}" "$1" "$2" "$3"
  done; } > "$W/spi.yaml"
sim "$W/spi.yaml" spi --skew 0.001
expect "with backend nodes: a chip's sensors share its node's delay ($(delays "$W/spi.true.yaml"))" \
  '[ "$(delays "$W/spi.true.yaml")" = "0.001 0.001 0.001 0.002 0.002 0.002 0.003 0.003 0.003 0 0 0 " ]'
sim "$PLAN" far --skew 0.004
expect "a skew beyond +/-0.01 s is a usage error" '[ $? = 2 ] && [ ! -e "$W/far.csv" ]'
"$BIN/gfimu-sim" --help > "$W/help" 2>&1
expect "--help says what the nodes are" 'grep -q "^  --skew S" "$W/help" && grep -q "groups of 3 sensors" "$W/help"'

# gfimu-calibrate keeps the sensors' delays in the config it writes.
"$BIN/gfimu-sim" --config "$PLAN" --out "$W/cal" --motion calibration --seconds 60 --skew 0.001 --with-ref 2>/dev/null
"$BIN/gfimu-calibrate" --config "$W/skew.offsetadj.yaml" --input "$W/cal.csv" --output "$W/cal.yaml" --quiet 2>/dev/null
expect "gfimu-calibrate keeps delay: ($(delays "$W/cal.yaml"))" '[ $? = 0 ] && [ "$(delays "$W/cal.yaml")" = "$want" ]'

# w RMS (deg/s) of an estimate against the truth after a 2 s warm-up.
wrms() {
  paste -d, "$1" "$W/plain.truth.csv" | awk -F, -v n="$(head -1 "$1" | tr , '\n' | wc -l)" '
    NR > 1 && $1 >= 2 { for (i = 5; i <= 7; ++i) { e = $i - $(n + i); s += e * e }; c += 3 }
    END { printf "%.4f", sqrt(s / c) * 57.29577951308232 }'
}
replay() { "$BIN/gfimu-replay" --config "$1" --input "$2" --output "$3" --quiet; }
replay "$W/plain.true.yaml" "$W/plain.csv" "$W/plain.est"
replay "$W/skew.true.yaml" "$W/skew.csv" "$W/comp.est"
{ cat "$W/skew.true.yaml"; printf 'filter:\n  align: false\n'; } > "$W/noalign.yaml"
replay "$W/noalign.yaml" "$W/skew.csv" "$W/unc.est"
base=$(wrms "$W/plain.est") comp=$(wrms "$W/comp.est") unc=$(wrms "$W/unc.est")
expect "compensated w RMS $comp deg/s within 1.05x the unskewed $base" "awk -v c=$comp -v b=$base 'BEGIN{exit !(c <= 1.05 * b)}'"
expect "uncompensated (align: false) $unc deg/s above 1.2x" "awk -v u=$unc -v b=$base 'BEGIN{exit !(u >= 1.2 * b)}'"
# The same skew as measured offsets: delay_ columns in the log, no delay: in the config.
# The values as the config writes them, so that both are the same doubles.
awk -F, -v OFS=, -v d="$(delays "$W/skew.true.yaml")" '/^#/ { print; next }
  !h { h = 1; split(d, v, " "); s = $0; for (i = 2; i <= 13; ++i) s = s ",delay_" $i; print s; next }
  { s = $0; for (i = 1; i <= 12; ++i) s = s "," v[i]; print s }' "$W/skew.csv" > "$W/measured.csv"
replay "$W/plain.true.yaml" "$W/measured.csv" "$W/measured.est"
expect "delay_ columns in the log give the states of the config's delays" 'cmp -s "$W/measured.est" "$W/comp.est"'
awk -F, -v OFS=, 'NR == 100 { $NF = 0.02 } 1' "$W/measured.csv" > "$W/badd.csv"
replay "$W/plain.true.yaml" "$W/badd.csv" "$W/bad.est" 2> "$W/badd.err"
expect "a delay_ value beyond 0.01 s names the file, line and column" \
  '[ $? = 1 ] && grep -q "badd.csv:100: column .delay_S12.: 0.02 s" "$W/badd.err" && [ ! -e "$W/bad.est" ]'

finish
