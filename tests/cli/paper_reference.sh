#!/usr/bin/env bash
# filter.model: paper against its stored reference: gfimu-replay on the bundled sample log with
# `model: paper` must reproduce tests/data/paper-reference.csv (every 10th estimate, columns t..flags)
# within a relative 1e-9. The tolerance, not the bits, is what holds on every architecture and
# Eigen version: a different summation order or a fused multiply-add changes the last bits of
# each step, and the filter does not amplify them. Each entry is compared to 1e-9 of its column's
# largest magnitude (an entry near zero has no relative precision of its own); the sd columns
# are written with 10 significant digits, so they get that resolution on top. flags must be equal.
#   usage: paper_reference.sh BIN_DIR SOURCE_DIR
set -u
BIN=$1 SRC=$2
W=$(mktemp -d /tmp/gfimu-paper-XXXXXX); trap 'rm -rf "$W"' EXIT
REF=$SRC/tests/data/paper-reference.csv
{ cat "$SRC/tests/data/sample-unit.yaml"; printf 'filter:\n  model: paper\n'; } > "$W/paper.yaml"
if ! "$BIN/gfimu-replay" --quiet --config "$W/paper.yaml" --input "$SRC/tests/data/sample-table.csv" --output "$W/est.csv"; then
  echo "FAIL gfimu-replay with model: paper"; exit 1
fi
rows=$(grep -vc '^#' "$W/est.csv") rows_in=$(grep -vc '^#' "$SRC/tests/data/sample-table.csv")
if [ "$rows" != "$rows_in" ]; then echo "FAIL expected $rows_in lines (a header and one estimate per sample), got $rows"; exit 1; fi
grep -v '^#' "$W/est.csv" | cut -d, -f1-20 | awk -F, 'NR == 1 || (NR - 2) % 10 == 0' > "$W/got.csv"
awk -F, -v tol="${PAPER_TOL:-1e-9}" '
  function abs(v) { return v < 0 ? -v : v }
  /^#/ { next }
  NR == FNR { if (++r > 1) { n++; for (c = 1; c <= NF; c++) { ref[n, c] = $c; if (abs($c) > big[c]) big[c] = abs($c) } } else head = $0; next }
  FNR == 1 { if ($0 != head) { print "FAIL header differs: " $0; bad = 1 } next }
  { m++
    if (NF != 20) { printf "FAIL row %d has %d columns\n", m, NF; bad = 1; next }
    for (c = 1; c <= NF; c++) {
      d = abs($c - ref[m, c])
      if (c == 20) { if ($c != ref[m, c]) { printf "FAIL t=%s flags %s, reference %s\n", $1, $c, ref[m, c]; bad = 1 } continue }
      lim = tol * big[c] + (c >= 11 ? 5e-10 * abs(ref[m, c]) : 0)
      if (d / big[c] > worst) worst = d / big[c]
      if (d > lim) { if (++nbad <= 5) printf "FAIL t=%s column %d: %.17g, reference %.17g\n", $1, c, $c, ref[m, c]; bad = 1 }
    }
  }
  END {
    if (m != n) { printf "FAIL %d rows compared, the reference has %d\n", m, n; bad = 1 }
    if (bad) exit 1
    printf "ok   model: paper matches its reference (%d rows, largest difference %.2g of a column scale, tolerance %s)\n", m, worst, tol
  }' "$REF" "$W/got.csv"
