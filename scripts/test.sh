#!/usr/bin/env bash
# Installs what is missing (scripts/setup-deps.sh), configures, builds and runs the tests.
#   ./scripts/test.sh          the normal tier: a Release build with the warnings of our
#                              own targets as errors (GFIMU_WERROR, as the werror preset;
#                              GFIMU_WERROR=OFF in the environment turns it off) and its
#                              whole ctest suite: unit, CLI, gfimud end to end, the unit
#                              file, the install tree, lint, and the kernel tier (real
#                              drivers in a QEMU guest).
#   ./scripts/test.sh --full   the normal tier, then
#                              - the whole suite under the asan preset (ASan + UBSan,
#                                build-asan/), except the kernel tier (its guest carries
#                                the release binaries of build/), lint and install (the
#                                same sources and the release build's install rules);
#                              - the threaded tests (daemon.*) under the tsan preset;
#                              - scripts/dev/fuzz.sh FUZZ_SECONDS (default 15) on every target;
#                              - scripts/cross.sh arm64 and armhf (built with Debian's cross
#                                toolchains, tested under qemu-user);
#                              - scripts/package.sh (the .debs, checked by lintian) and
#                                scripts/system-test.sh amd64 (them booted under systemd).
#                              GFIMU_FULL="asan tsan fuzz cross package system" (the
#                              default) names the parts of --full to run; the part
#                              system-arm64 (not in the default) adds the arm64 .debs
#                              and scripts/system-test.sh arm64 (TCG, about 12 min cold).
# Each step's time is printed at the end. ccache is used where it is installed.
#   usage: scripts/test.sh [--full] [CTEST ARGS]   (build folder: build/, or BUILD_DIR)
set -euo pipefail
cd "$(dirname "$0")/.."
full=0
if [ "${1:-}" = --full ]; then
  full=1
  shift
fi

launcher=()
if command -v ccache > /dev/null; then
  launcher=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache -DCMAKE_C_COMPILER_LAUNCHER=ccache)
fi
times=()
t0=$SECONDS
step() {  # NAME COMMAND...: runs the command, records its time
  local name=$1 start=$SECONDS
  shift
  echo "test.sh: == $name (at $((SECONDS - t0)) s)"
  "$@"
  times+=("$(printf '%-34s %4d s' "$name" $((SECONDS - start)))")
}
summary() {
  echo "test.sh: times"
  printf '  %s\n' "${times[@]}"
  printf '  %-34s %4d s\n' total $((SECONDS - t0))
}

BUILD_DIR=${BUILD_DIR:-build}
# --full: the cross roots (mostly download and unpacking) are made while the normal tier
# builds; their log is BUILD_DIR/cross-roots.log.
parts=" ${GFIMU_FULL:-asan tsan fuzz cross package system} "
for p in $parts; do
  case $p in asan | tsan | fuzz | cross | package | system | system-arm64) ;; *) echo "test.sh: unknown GFIMU_FULL part '$p'" >&2; exit 2 ;; esac
done
part() { [[ "$parts" == *" $1 "* ]]; }
jobs=(test)
if [ "$full" = 1 ]; then
  for p in fuzz cross package system system-arm64; do part "$p" && jobs+=("$p"); done
fi
./scripts/setup-deps.sh "${jobs[@]}"
roots_pid=
if [ "$full" = 1 ] && part cross; then
  mkdir -p "$BUILD_DIR"
  (./scripts/dev/cross-root.sh arm64 && ./scripts/dev/cross-root.sh armhf) > "$BUILD_DIR/cross-roots.log" 2>&1 &
  roots_pid=$!
fi
step "configure" cmake -S . -B "$BUILD_DIR" -DCMAKE_BUILD_TYPE=Release -DGFIMU_WERROR="${GFIMU_WERROR:-ON}" \
  "${launcher[@]}"
step "build" cmake --build "$BUILD_DIR" -j2
run_ctest() { (cd "$BUILD_DIR" && ctest --output-on-failure -j2 "$@"); }
step "ctest (normal tier)" run_ctest "$@"
if [ "$full" = 0 ]; then
  summary
  exit 0
fi

# The package build runs no tests of its own here: the normal tier ran them on this source.
# The system test's image (mostly download and unpacking) is made from the packages'
# dependencies while the other parts build; its log is BUILD_DIR/system-prepare.log.
system_pid=
if part package || part system; then
  step "packages amd64" env DEB_BUILD_OPTIONS=nocheck ./scripts/package.sh amd64
fi
if part system; then
  ./scripts/system-test.sh --prepare amd64 > "$BUILD_DIR/system-prepare.log" 2>&1 &
  system_pid=$!
fi
if part asan; then
  step "asan: build" bash -c 'cmake --preset asan "$@" > /dev/null && cmake --build --preset asan' _ "${launcher[@]}"
  step "asan: ctest" ctest --preset asan
fi
if part tsan; then
  step "tsan: build" bash -c 'cmake --preset tsan "$@" > /dev/null && cmake --build --preset tsan' _ "${launcher[@]}"
  step "tsan: ctest" ctest --preset tsan
fi
part fuzz && step "fuzz" ./scripts/dev/fuzz.sh "${FUZZ_SECONDS:-15}"
if part cross; then
  wait_roots() {
    wait "$roots_pid" || { cat "$BUILD_DIR/cross-roots.log"; echo "test.sh: the cross roots failed" >&2; return 1; }
  }
  step "cross roots (after the overlap)" wait_roots
  step "cross arm64" ./scripts/cross.sh arm64
  step "cross armhf" ./scripts/cross.sh armhf
fi
if part system; then
  wait_system() {
    wait "$system_pid" || { cat "$BUILD_DIR/system-prepare.log"; echo "test.sh: preparing the system test failed" >&2; return 1; }
  }
  step "system image (after the overlap)" wait_system
  step "system test amd64" ./scripts/system-test.sh amd64
fi
if part system-arm64; then
  step "packages arm64" env DEB_BUILD_OPTIONS=nocheck ./scripts/package.sh arm64
  step "system test arm64" ./scripts/system-test.sh arm64
fi
summary
