#!/usr/bin/env bash
# Reproduces the paper's Table 1 (and Fig. 4-6) in simulation. Builds first.
#   usage: scripts/dev/accuracy-report.sh [OUTDIR]     (default BUILD_DIR/accuracy)
#   (build folder: build/, override with BUILD_DIR)
set -euo pipefail
cd "$(dirname "$0")/../.."
./scripts/setup-deps.sh study
BUILD_DIR=${BUILD_DIR:-build}
cmake -S . -B "$BUILD_DIR" -DCMAKE_BUILD_TYPE=Release > /dev/null
cmake --build "$BUILD_DIR" -j2 --target gfimu-sim gfimu-replay gfimu-calibrate > /dev/null
exec /usr/bin/python3 scripts/dev/accuracy_report.py --bin "$BUILD_DIR/src" --plan config/paper-unit.yaml \
  --out "${1:-$BUILD_DIR/accuracy}"
