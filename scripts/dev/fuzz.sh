#!/usr/bin/env bash
# Builds the libFuzzer targets with clang (ASan + UBSan, build-fuzz/) and runs each one
# for SECONDS on its corpus (tests/fuzz/corpus/<target>/). Exits non-zero on any crash,
# leak, timeout or out-of-memory; the reproducer is left in build-fuzz/artifacts/ -- copy
# it into the target's corpus folder so that ctest replays it (fuzz.replay.<target>).
#   usage: scripts/dev/fuzz.sh [SECONDS]        (default 20; FUZZ_TARGETS="a b" for a subset)
set -euo pipefail
cd "$(dirname "$0")/../.."
./scripts/setup-deps.sh fuzz
SECONDS_EACH=${1:-20}
BUILD=${FUZZ_BUILD_DIR:-build-fuzz}
TARGETS=${FUZZ_TARGETS:-"log_csv config protocol candump can_frame calibration"}

san="-fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer"
cmake -S . -B "$BUILD" -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_CXX_COMPILER=clang++ \
  -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -gline-tables-only" \
  -DCMAKE_CXX_FLAGS="$san -fsanitize=fuzzer-no-link" \
  -DCMAKE_EXE_LINKER_FLAGS="$san" -DGFIMU_FUZZ=ON >/dev/null
cmake --build "$BUILD" -j2 --target gfimu-fuzz

mkdir -p "$BUILD/artifacts"
export ASAN_OPTIONS=detect_leaks=1:halt_on_error=1:abort_on_error=1
export UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1
failed=()
for t in $TARGETS; do
  work="$BUILD/corpus/$t"   # grows with what the fuzzer finds; the seeds stay read-only
  mkdir -p "$work"
  echo "fuzz: $t for ${SECONDS_EACH} s"
  if ! "$BUILD/tests/fuzz/fuzz-$t" "$work" "tests/fuzz/corpus/$t" \
        -max_total_time="$SECONDS_EACH" -timeout=10 -rss_limit_mb=2048 -max_len=8192 \
        -artifact_prefix="$BUILD/artifacts/$t-" -print_final_stats=1 \
        >"$BUILD/fuzz-$t.log" 2>&1; then
    echo "fuzz: $t FAILED (log $BUILD/fuzz-$t.log, reproducer $BUILD/artifacts/$t-*)"
    tail -40 "$BUILD/fuzz-$t.log"
    failed+=("$t")
  else
    grep -E "^stat::number_of_executed_units|^Done" "$BUILD/fuzz-$t.log" | tr '\n' ' '; echo
  fi
done
if [ ${#failed[@]} -ne 0 ]; then
  echo "fuzz: failed: ${failed[*]}"
  exit 1
fi
echo "fuzz: all targets clean"
