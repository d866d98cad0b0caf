#!/usr/bin/env bash
# Installs what is missing (scripts/setup-deps.sh test), configures, builds and runs the
# whole test suite (ctest, lint.format and lint.tidy included), then the sanitizer tiers
# and a short fuzzing run:
#   - the main build is Release with the warnings of our own targets as errors
#     (GFIMU_WERROR, as the werror preset; GFIMU_WERROR=OFF in the environment turns it off);
#   - the whole suite under the asan preset (ASan + UBSan, build-asan/), except the kernel
#     tier (label kernel: its QEMU guest carries the release binaries of build/) and the
#     lint tests (label lint: the same sources as the main build);
#   - the threaded tests (daemon.*: queue, seqlock, protocol, gfimud end to end) under the
#     tsan preset (build-tsan/, only the targets they need);
#   - scripts/dev/fuzz.sh FUZZ_SECONDS (default 15) on every fuzz target.
# GFIMU_SKIP_SANITIZERS=1 runs only the first part.
#   usage: scripts/test.sh [CTEST ARGS]   (build folder: build/, override with BUILD_DIR)
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup-deps.sh test
BUILD_DIR=${BUILD_DIR:-build}
cmake -S . -B "$BUILD_DIR" -DCMAKE_BUILD_TYPE=Release -DGFIMU_WERROR="${GFIMU_WERROR:-ON}"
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
./scripts/dev/fuzz.sh "${FUZZ_SECONDS:-15}"
