#!/usr/bin/env bash
# Cross builds gfimu for ARCH in the root of scripts/dev/cross-root.sh (made on first use)
# and runs the ctest suite there under qemu-user: the C++ test programs through
# CMAKE_CROSSCOMPILING_EMULATOR, the shell and Python tiers through GFIMU_TEST_RUNNER's
# wrappers (tests/CMakeLists.txt), so binfmt_misc is not needed. docs/cross.md.
#   usage: scripts/cross.sh ARCH [CTEST_ARG ...]     (ARCH: arm64 | armhf)
#   The build folder is <repo>/build-ARCH; CTEST_ARGs go to ctest (e.g. -R shortest).
#   GFIMU_CROSS_CACHE: where the roots live (scripts/dev/cross-root.sh).
set -euo pipefail

usage() { echo "usage: $0 arm64|armhf [CTEST_ARG ...]" >&2; exit 2; }
[ $# -ge 1 ] || usage
arch=$1
shift
case "$arch" in
  arm64) qemu=/usr/bin/qemu-aarch64 ;;
  armhf) qemu=/usr/bin/qemu-arm ;;
  *) echo "cross: unknown ARCH '$arch' (arm64, armhf)" >&2; usage ;;
esac
[ "$(id -u)" -eq 0 ] || { echo "cross: needs root (chroot, mounts)" >&2; exit 1; }
repo=$(cd "$(dirname "$0")/.." && pwd)

# Tiers that a cross build leaves out (ctest labels), and why.
excluded_labels=(kernel lint fuzz hardware python web)
left_out() {
  cat <<MSG
cross: left out on $arch (the native x86-64 suite, scripts/test.sh, runs them):
cross:   kernel     (label) boots an x86-64 QEMU guest against real kernel drivers
cross:   lint       (label) clang-format/clang-tidy read the sources, the same on every target
cross:   hardware   (label) dtc compiles the device-tree overlays, the same on every target
cross:   python     (label) the Python client is the same on every target; the daemon it
cross:              talks to is tested under qemu by daemon.e2e
cross:   web        (label) the dashboard is Python and JavaScript in a browser, the same
cross:              on every target (and Chromium is not in the cross root)
cross:   fuzz       (label) corpus replay; fuzzing and its replays belong to the native
cross:              clang/sanitizer builds (scripts/dev/fuzz.sh)
cross:   sanitizers (asan, tsan presets) need the native sanitizer runtimes; not built here
cross:   bench      (scripts/bench.sh) timings under an emulator measure the emulator;
cross:              gfimu-bench-tests (the baseline UKF's numbers) does run
MSG
}

if [ -z "${GFIMU_CROSS_INSIDE:-}" ]; then
  t0=$(date +%s)
  root=$("$repo/scripts/dev/cross-root.sh" "$arch" | tail -n 1)
  t1=$(date +%s)
  echo "cross: root $root ready in $((t1 - t0)) s"
  # A mount namespace of its own: whatever happens, no mount of this build outlives it
  # or shows in the host's tree; the trap below still unmounts in order.
  exec unshare --mount --propagation private \
    env GFIMU_CROSS_INSIDE=1 GFIMU_CROSS_ROOT="$root" "$0" "$arch" "$@"
fi

root=$GFIMU_CROSS_ROOT
[ -x "$root/usr/bin/cmake" ] || { echo "cross: $root is no cross root (scripts/dev/cross-root.sh $arch)" >&2; exit 1; }
mounts=()
cmp_dir=
cleanup() {
  local i
  [ -z "$cmp_dir" ] || rm -rf "$cmp_dir"
  for ((i = ${#mounts[@]} - 1; i >= 0; i--)); do
    umount "${mounts[i]}" 2>/dev/null || umount -l "${mounts[i]}" || echo "cross: could not unmount ${mounts[i]}" >&2
  done
}
trap cleanup EXIT
mnt() {  # mnt TARGET MOUNT-ARGS...: mounts at TARGET inside the root, unmounted on exit
  local target=$root$1
  shift
  mkdir -p "$target"
  mount "$@" "$target"
  mounts+=("$target")
}
# The source at the same path as outside, so paths in build-ARCH and in messages are real.
mnt "$repo" --bind "$repo"
mnt /proc -t proc proc
mnt /dev/shm -t tmpfs -o mode=1777,size=256m tmpfs
mnt /dev/pts -t devpts -o newinstance,ptmxmode=0666 devpts

build=$repo/build-$arch
echo "cross: building $arch in $build"
left_out
t0=$(date +%s)
in_root() {
  chroot "$root" /usr/bin/env -i PATH=/usr/sbin:/usr/bin:/sbin:/bin HOME=/root LANG=C.UTF-8 TERM=dumb \
    CCACHE_DIR=/var/cache/ccache "$@"
}
in_root cmake -S "$repo" -B "$build" -DCMAKE_TOOLCHAIN_FILE="$repo/cmake/toolchain-$arch.cmake" \
  -DCMAKE_BUILD_TYPE=Release -DCMAKE_CXX_COMPILER_LAUNCHER=ccache -DCMAKE_C_COMPILER_LAUNCHER=ccache
# -ffp-contract=off (top-level CMakeLists.txt) on every compile: NEON's fused multiply-add
# would otherwise change results against the x86-64 build.
in_root python3 - "$build/compile_commands.json" <<'PY'
import json, sys
cmds = json.load(open(sys.argv[1]))
bad = [c["file"] for c in cmds if "-ffp-contract=off" not in c.get("command", " ".join(c.get("arguments", [])))]
if not cmds or bad:
    sys.exit("cross: -ffp-contract=off missing from %d of %d compiles: %s" % (len(bad), len(cmds), ", ".join(bad[:5])))
print("cross: -ffp-contract=off in all %d compiles" % len(cmds))
PY
in_root nice -n 10 cmake --build "$build" -j2
t1=$(date +%s)
echo "cross: $arch build took $((t1 - t0)) s"

label_re=$(IFS='|'; echo "^(${excluded_labels[*]})\$")
status=0
(cd "$build" && in_root sh -c 'cd "$1" && shift && exec ctest --output-on-failure -j2 "$@"' ctest "$build" \
  -LE "$label_re" "$@") || status=$?
t2=$(date +%s)
echo "cross: $arch tests took $((t2 - t1)) s (ctest -LE '$label_re')"

# The same estimates as the x86-64 build: gfimu-replay of both builds on the bundled sample
# log, the default filter and the paper's, within 1e-9 of each column's scale.
native=${GFIMU_NATIVE_BUILD:-$repo/build}
if [ ! -x "$native/src/gfimu-replay" ]; then
  echo "cross: building the native gfimu-replay in $native for the comparison"
  cmake -S "$repo" -B "$native" -DCMAKE_BUILD_TYPE=Release > /dev/null
  nice -n 10 cmake --build "$native" -j2 --target gfimu-replay > /dev/null
fi
cmp_dir=$(mktemp -d /tmp/gfimu-cross-XXXXXX)
{ cat "$repo/tests/data/sample-unit.yaml"; printf 'filter:\n  model: paper\n'; } > "$cmp_dir/paper.yaml"
for cfg in "$repo/tests/data/sample-unit.yaml" "$cmp_dir/paper.yaml"; do
  "$native/src/gfimu-replay" --quiet --config "$cfg" --input "$repo/tests/data/sample-table.csv" \
    --output "$cmp_dir/x86.csv"
  cp "$cfg" "$root/tmp/cmp.yaml"
  in_root "$qemu" -L / \
    "$build/src/gfimu-replay" --quiet --config /tmp/cmp.yaml --input "$repo/tests/data/sample-table.csv" \
    --output /tmp/cmp.csv
  printf 'cross: %s against x86-64, %s: ' "$arch" "$([ "$cfg" = "$cmp_dir/paper.yaml" ] && echo "model: paper" || echo "default filter")"
  python3 "$repo/tests/cli/compare_estimates.py" "$root/tmp/cmp.csv" "$cmp_dir/x86.csv" || status=1
  rm -f "$root/tmp/cmp.csv" "$root/tmp/cmp.yaml"
done
left_out
exit "$status"
