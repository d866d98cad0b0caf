#!/usr/bin/env bash
# Builds gfimu and runs only the kernel test tier (real drivers in a QEMU guest).
#   usage: scripts/dev/kernel-tier.sh [BUILD_DIR]      (default: build/, or $BUILD_DIR)
# Environment knobs: see tests/kernel/run-guest.sh (GFIMU_KT_VERBOSE=1 streams the
# guest console, GFIMU_KT_FILTER=REGEX selects tests, GFIMU_SKIP_KERNEL_TESTS=1 skips).
set -euo pipefail
cd "$(dirname "$0")/../.."
./scripts/setup-deps.sh kernel
BUILD_DIR=${1:-${BUILD_DIR:-build}}
cmake -S . -B "$BUILD_DIR" -DCMAKE_BUILD_TYPE=Release > /dev/null
cmake --build "$BUILD_DIR" -j2
exec tests/kernel/run-guest.sh "$BUILD_DIR"
