#!/usr/bin/env bash
# Reproduces the paper's Table 1 (and Fig. 4-6) in simulation. Builds first.
#   usage: scripts/accuracy-report.sh [OUTDIR]     (default build/accuracy)
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup-deps.sh
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release > /dev/null
cmake --build build -j2 --target gfimu-sim gfimu-replay gfimu-calibrate > /dev/null
exec /usr/bin/python3 scripts/accuracy_report.py --bin build/src --plan config/paper-unit.yaml --out "${1:-build/accuracy}"
