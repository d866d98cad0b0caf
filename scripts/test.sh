#!/usr/bin/env bash
# Installs what is missing, configures, builds and runs the whole test suite (ctest).
#   usage: scripts/test.sh            (build folder: build/, override with BUILD_DIR)
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup-deps.sh
BUILD_DIR=${BUILD_DIR:-build}
cmake -S . -B "$BUILD_DIR" -DCMAKE_BUILD_TYPE=Release
cmake --build "$BUILD_DIR" -j2
cd "$BUILD_DIR"
ctest --output-on-failure -j2 "$@"
