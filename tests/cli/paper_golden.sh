#!/usr/bin/env bash
# filter.model: paper stays bit-identical to the paper's filter as it was before gfimu's own
# model (estimation issue): gfimu-replay on the bundled sample log with `model: paper` must
# reproduce, byte for byte, the t, state, sd and flags columns written by the build of commit
# 446540e (the last one before the extensions became the default).
#   usage: paper_golden.sh BIN_DIR SOURCE_DIR
set -u
BIN=$1 SRC=$2
W=$(mktemp -d /tmp/gfimu-golden-XXXXXX); trap 'rm -rf "$W"' EXIT
GOLDEN=$(grep -v '^#' "$SRC/tests/data/paper-golden.sha256")
{ cat "$SRC/tests/data/sample-unit.yaml"; printf 'filter:\n  model: paper\n'; } > "$W/paper.yaml"
if ! "$BIN/gfimu-replay" --quiet --config "$W/paper.yaml" --input "$SRC/tests/data/sample-table.csv" --output "$W/est.csv"; then
  echo "FAIL gfimu-replay with model: paper"; exit 1
fi
rows=$(grep -vc '^#' "$W/est.csv") rows_in=$(grep -vc '^#' "$SRC/tests/data/sample-table.csv")
got=$(grep -v '^#' "$W/est.csv" | cut -d, -f1-20 | sha256sum | cut -d' ' -f1)
if [ "$rows" != "$rows_in" ]; then echo "FAIL expected $rows_in lines (a header and one estimate per sample), got $rows"; exit 1; fi
if [ "$got" != "$GOLDEN" ]; then
  echo "FAIL model: paper differs from the golden output: sha256 $got, expected $GOLDEN"; exit 1
fi
echo "ok   model: paper reproduces the golden output ($rows lines, sha256 $got)"
