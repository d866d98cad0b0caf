#!/usr/bin/env bash
# Installs what is missing, configures, builds and runs the whole test suite (ctest), then
# the sanitizer tiers and a short fuzzing run:
#   - the whole suite under the asan preset (ASan + UBSan, build-asan/), except the kernel
#     tier (label kernel): its QEMU guest carries the release binaries of build/;
#   - the threaded tests (daemon.*: queue, seqlock, protocol, gfimud end to end) under the
#     tsan preset (build-tsan/, only the targets they need);
#   - scripts/fuzz.sh FUZZ_SECONDS (default 15) on every fuzz target.
# GFIMU_SKIP_SANITIZERS=1 runs only the first part.
#   usage: scripts/test.sh [CTEST ARGS]   (build folder: build/, override with BUILD_DIR)
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup-deps.sh
BUILD_DIR=${BUILD_DIR:-build}
cmake -S . -B "$BUILD_DIR" -DCMAKE_BUILD_TYPE=Release
cmake --build "$BUILD_DIR" -j2
(cd "$BUILD_DIR" && ctest --output-on-failure -j2 "$@")

if [ -n "${GFIMU_SKIP_SANITIZERS:-}" ]; then
  echo "test.sh: GFIMU_SKIP_SANITIZERS set: sanitizer tiers and fuzzing skipped"
  exit 0
fi
cmake --preset asan >/dev/null
cmake --build --preset asan
ctest --preset asan
cmake --preset tsan >/dev/null
cmake --build --preset tsan
ctest --preset tsan
./scripts/fuzz.sh "${FUZZ_SECONDS:-15}"
