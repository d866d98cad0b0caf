#!/usr/bin/env bash
# Builds and tests gfimu against libgpiod 2 (the v2 C++ API), GCC 14 and trixie's spdlog/fmt
# in a Debian 13 (trixie) amd64 root.
#
#   usage: scripts/dev/gpiod2-check.sh [--new-root] [--guest KT_BUILD_DIR]
#
# The root is made once with mmdebstrap from deb.debian.org, with the project's build
# dependencies, under ${GFIMU_GPIOD2_CACHE:-<repo>/build-gpiod2}/root (--new-root, or a
# change of the package list, makes it again). trixie's catch2 is Catch2 3, whose headers
# and CMake package differ from the Catch2 2.13 (`catch2/catch.hpp`) the tests are written
# for; the root therefore gets bookworm's catch2 2.13 package (header-only, fetched with the
# host's apt-get download) and everything else from trixie. The source is bind-mounted
# read-only at /src, the build folder is <cache>/build (at /build), ccache's at
# <cache>/ccache. The build uses GFIMU_WERROR=ON and fails unless CMake picked libgpiodcxx
# 2.x and the programs link libgpiodcxx.so.2 or newer. Then ctest runs the tests that need
# neither the QEMU guest, the linters, systemd, dtc nor user accounts (hal, core, daemon units,
# cli, fuzz corpora), and every program's --help.
# --guest KT_BUILD_DIR also runs the v2 build against gpio-sim: it takes the initramfs tree
# and kernel that tests/kernel/run-guest.sh left in KT_BUILD_DIR (scripts/dev/kernel-tier.sh
# KT_BUILD_DIR makes them), puts the trixie programs and trixie's libraries (glibc,
# libstdc++, libgpiod 2, ...) in place of the bookworm ones, and boots it to run the
# gpio-sim tests of tests/kernel/guest/tests.txt (GFIMU_KT_FILTER, default
# 'gpio|drdy|e2e-spi'). The kernel stays bookworm's 6.1 (GPIO uAPI v2 is there since 5.10).
# Needs root (mmdebstrap --mode=root, chroot, bind mounts) and mmdebstrap
# (scripts/setup-deps.sh cross).
set -euo pipefail

REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
CACHE=${GFIMU_GPIOD2_CACHE:-$REPO/build-gpiod2}
ROOT=$CACHE/root
MIRROR=http://deb.debian.org/debian

say() { echo "gpiod2-check: $*"; }
die() { echo "gpiod2-check: FAIL: $*" >&2; exit 1; }

usage() { echo "usage: $0 [--new-root] [--guest KT_BUILD_DIR]" >&2; exit 2; }
new_root=0
GUEST_KT=
while [ $# -gt 0 ]; do
  case $1 in
    --new-root) new_root=1 ;;
    --guest) [ $# -ge 2 ] || usage; GUEST_KT=$2; shift ;;
    *) usage ;;
  esac
  shift
done
if [ -n "$GUEST_KT" ]; then
  GUEST_KT=$(cd "$GUEST_KT" && pwd) || die "no folder $GUEST_KT"
  [ -x "$GUEST_KT/kernel-initramfs/init" ] ||
    die "no guest tree in $GUEST_KT/kernel-initramfs: run scripts/dev/kernel-tier.sh $GUEST_KT first"
  VMLINUZ=$(ls "$GUEST_KT"/kernel-cache/extract-*/boot/vmlinuz-* 2>/dev/null | tail -n1 || true)
  [ -n "$VMLINUZ" ] || die "no kernel in $GUEST_KT/kernel-cache: run scripts/dev/kernel-tier.sh $GUEST_KT first"
  for t in qemu-system-x86_64 cpio ldconfig timeout; do
    command -v "$t" >/dev/null 2>&1 || die "missing tool: $t (scripts/setup-deps.sh kernel)"
  done
fi
[ "$(id -u)" = 0 ] || die "needs root (mmdebstrap --mode=root, chroot, mount)"
for t in mmdebstrap apt-get dpkg-deb chroot mount umount mountpoint flock; do
  command -v "$t" >/dev/null 2>&1 || die "missing tool: $t (scripts/setup-deps.sh cross)"
done

mkdir -p "$CACHE/build" "$CACHE/ccache"
exec 9>"$CACHE/.lock"
flock -n 9 || die "another gpiod2-check.sh holds $CACHE/.lock"

# ---------------------------------------------------------------- the trixie root
PKGS=(build-essential cmake pkg-config ccache python3 bsdextrautils binutils
      libeigen3-dev libyaml-cpp-dev libspdlog-dev libbenchmark-dev libgpiod-dev libsystemd-dev)
key="trixie amd64 ${PKGS[*]} catch2=2.13 layout=2"
TMP=
cleanup_root_tmp() { [ -z "$TMP" ] || rm -rf "$TMP"; }
trap cleanup_root_tmp EXIT

if [ "$new_root" = 1 ] || [ "$(cat "$ROOT/.gfimu-root-key" 2>/dev/null || true)" != "$key" ]; then
  TMP=$(mktemp -d "$CACHE/.root-new.XXXXXX")
  chmod 755 "$TMP"  # mmdebstrap's apt reads it as the _apt user
  say "fetching bookworm's catch2 2.13 (trixie's catch2 is Catch2 3)"
  (cd "$TMP" && apt-get -o APT::Sandbox::User=root download catch2 >/dev/null) || die "apt-get download catch2 failed (apt-get update?)"
  deb=$(ls "$TMP"/catch2_*.deb)
  cver=$(dpkg-deb -f "$deb" Version)
  case $cver in 2.13.*) ;; *) die "the host's catch2 is $cver, not 2.13 (the host must be bookworm)";; esac
  say "making a Debian trixie amd64 root in $ROOT (several minutes)"
  mmdebstrap --mode=root --variant=apt --architectures=amd64 --format=directory \
    --include="$(IFS=,; echo "${PKGS[*]}")" \
    --customize-hook='chroot "$1" apt-cache show catch2 | sed -n "s/^Version: //p" | head -n1 > "$1/.gfimu-trixie-catch2"' \
    --customize-hook="copy-in $deb /tmp" \
    --customize-hook='chroot "$1" dpkg -i /tmp/'"$(basename "$deb")" \
    --customize-hook='rm -f "$1"/tmp/*.deb' \
    trixie "$TMP/root" "$MIRROR"
  echo "$key" > "$TMP/root/.gfimu-root-key"
  rm -rf "$ROOT"
  mv "$TMP/root" "$ROOT"
  rm -rf "$TMP"
  TMP=
else
  say "reusing the trixie root in $ROOT"
fi
grep -q '^VERSION_CODENAME=trixie' "$ROOT/etc/os-release" || die "$ROOT is not a Debian trixie root"

# ---------------------------------------------------------------- mounts
MOUNTS=()
cleanup() {
  local i
  for ((i = ${#MOUNTS[@]} - 1; i >= 0; i--)); do
    umount "${MOUNTS[$i]}" 2>/dev/null || umount -l "${MOUNTS[$i]}" || echo "gpiod2-check: cannot unmount ${MOUNTS[$i]}" >&2
  done
  cleanup_root_tmp
}
trap cleanup EXIT
bind() {  # bind SRC DST [ro]
  mkdir -p "$2"
  mountpoint -q "$2" && die "$2 is already a mount point (a run that was killed? umount it)"
  mount --bind "$1" "$2"
  MOUNTS+=("$2")
  [ "${3:-}" != ro ] || mount -o remount,bind,ro "$2"
}
bind "$REPO" "$ROOT/src" ro
bind "$CACHE/build" "$ROOT/build"
bind "$CACHE/ccache" "$ROOT/ccache"
bind /dev "$ROOT/dev"
mkdir -p "$ROOT/proc"
mountpoint -q "$ROOT/proc" && die "$ROOT/proc is already a mount point (a run that was killed? umount it)"
mount -t proc proc "$ROOT/proc"
MOUNTS+=("$ROOT/proc")

# ---------------------------------------------------------------- build and test
in_root() {
  chroot "$ROOT" /usr/bin/env -i PATH=/usr/sbin:/usr/bin:/sbin:/bin HOME=/root LANG=C.UTF-8 \
    CCACHE_DIR=/ccache TMPDIR=/tmp "$@"
}
say "trixie: $(in_root sh -c '. /etc/os-release; echo "$PRETTY_NAME"'), $(in_root g++ --version | head -n1)"
say "libgpiodcxx $(in_root pkg-config --modversion libgpiodcxx), spdlog $(in_root pkg-config --modversion spdlog)," \
    "fmt $(in_root pkg-config --modversion fmt), Catch2 $(in_root dpkg-query -W -f '${Version}' catch2)" \
    "(trixie's own catch2: $(cat "$ROOT/.gfimu-trixie-catch2"))"

in_root cmake -S /src -B /build -DCMAKE_BUILD_TYPE=Release -DGFIMU_WERROR=ON \
  -DCMAKE_CXX_COMPILER_LAUNCHER=ccache -DCMAKE_C_COMPILER_LAUNCHER=ccache > "$CACHE/cmake.log" \
  || { cat "$CACHE/cmake.log"; die "cmake configure failed in the trixie root"; }
grep -E 'libgpiodcxx' "$CACHE/cmake.log" || true
api=$(sed -n 's/^GFIMU_GPIOD_API:INTERNAL=//p' "$CACHE/build/CMakeCache.txt")
[ "$api" = 2 ] || die "the trixie build selected the libgpiod v${api:-?} API, not v2 (CMakeCache GFIMU_GPIOD_API)"

say "building (nice, -j2)"
in_root nice -n 10 cmake --build /build -j2

PROGRAMS=(gfimud gfimuctl gfimu-replay gfimu-calibrate gfimu-sim gfimu-cansim)
for p in "${PROGRAMS[@]}"; do
  exe=$(cd "$CACHE/build" && find . -type f -name "$p" -perm -u+x | head -n1)
  [ -n "$exe" ] || die "no $p in $CACHE/build"
  exe=/build/${exe#./}
  if [ "$p" = gfimud ]; then
    needed=$(in_root readelf -d "$exe" | sed -n 's/.*Shared library: \[\(libgpiodcxx\.so\.[0-9]*\)\].*/\1/p')
    case $needed in
      libgpiodcxx.so.[2-9]*) say "gfimud links $needed" ;;
      *) die "gfimud links '${needed:-no libgpiodcxx}', not libgpiodcxx 2.x" ;;
    esac
  fi
  out=$(in_root "$exe" --help 2>&1) || die "$p --help failed: $out"
  grep -q "usage: $p" <<<"$out" || die "$p --help prints no 'usage: $p' line: $out"
  say "$p --help: ok"
done

# Excluded: the kernel tier (QEMU guest of bookworm binaries), lint (clang-format/-tidy
# of bookworm), systemd.unit (systemd-analyze) and daemon.e2e (user accounts, systemd tools).
say "ctest"
in_root ctest --test-dir /build --output-on-failure -j2 --timeout 600 -LE '^(kernel|lint|systemd|hardware)$' -E '^daemon\.e2e'
say "PASS: gfimu builds against libgpiodcxx 2.x in Debian trixie and its tests pass"
[ -n "$GUEST_KT" ] || exit 0

# ---------------------------------------------------------------- the v2 build on gpio-sim
G=$CACHE/guest-root
INITRD=$CACHE/guest-initramfs.cpio
LOG=$CACHE/guest.log
say "guest: the tree of $GUEST_KT/kernel-initramfs with the trixie programs and libraries"
rm -rf "$G" "$INITRD"
cp -a "$GUEST_KT/kernel-initramfs" "$G"
put_lib() {  # put_lib PATH_IN_TRIXIE_ROOT: in place of any file of that name in the guest
  local real name
  real=$(in_root readlink -f "$1")
  name=$(basename "$1")
  find "$G" -path "$G/gfimu" -prune -o -name "$name" -print0 | xargs -0 rm -f
  if [ "$name" = ld-linux-x86-64.so.2 ]; then
    mkdir -p "$G/lib64" && cp "$ROOT$real" "$G/lib64/$name"
  else
    mkdir -p "$G/lib/x86_64-linux-gnu" && cp "$ROOT$real" "$G/lib/x86_64-linux-gnu/$name"
  fi
}
declare -A libs=()
while IFS= read -r entry || [ -n "$entry" ]; do
  entry=${entry%%#*}; entry=$(echo "$entry" | xargs); entry=${entry#\?}; entry=$(echo "$entry" | xargs)
  [ -n "$entry" ] || continue
  [ -f "$CACHE/build/$entry" ] || die "the trixie build has no $entry (tests/kernel/manifest.txt)"
  cp "$CACHE/build/$entry" "$G/gfimu/bin/$(basename "$entry")"
  while read -r lib; do libs[$lib]=1; done < <(in_root ldd "/build/$entry" | awk '/=> \//{print $3} /^\t\/[^ ]+ \(/{print $1}')
done < "$REPO/tests/kernel/manifest.txt"
for lib in "${!libs[@]}"; do put_lib "$lib"; done
ldconfig -r "$G"
[ -e "$G/lib/x86_64-linux-gnu/libgpiodcxx.so.2" ] || die "libgpiodcxx.so.2 did not reach the guest"
echo "GFIMU_KT_TEST_TIMEOUT=${GFIMU_KT_TEST_TIMEOUT:-90}" > "$G/etc/gfimu-kt.conf"
echo "GFIMU_KT_FILTER='${GFIMU_KT_FILTER:-gpio|drdy|e2e-spi}'" >> "$G/etc/gfimu-kt.conf"
(cd "$G" && find . -print0 | cpio --null -o -H newc --quiet > "$INITRD")
say "guest: booting $(basename "$VMLINUZ") under qemu (tcg), console log $LOG"
rc=0
timeout -k 5 "${GFIMU_KT_TIMEOUT:-300}" qemu-system-x86_64 -accel tcg -cpu max -smp 1 -m 1024 -nographic \
  -no-reboot -nic none -kernel "$VMLINUZ" -initrd "$INITRD" -append "console=ttyS0 panic=-1 quiet" \
  < /dev/null > "$LOG" 2>&1 || rc=$?
tr -d '\r' < "$LOG" > "$LOG.txt"
grep -a -E '^(KSETUP|KTEST) ' "$LOG.txt" || true
[ "$rc" -ne 124 ] && [ "$rc" -ne 137 ] || die "guest timed out (GFIMU_KT_TIMEOUT=${GFIMU_KT_TIMEOUT:-300} s)"
grep -a -q '^KTEST-DONE' "$LOG.txt" || die "no KTEST-DONE in $LOG.txt"
npass=$(grep -a -c -E '^KTEST [^ ]+ PASS' "$LOG.txt" || true)
nbad=$(grep -a -c -E '^(KTEST|KSETUP) [^ ]+ FAIL' "$LOG.txt" || true)
[ "$nbad" -eq 0 ] || { tail -n 60 "$LOG.txt"; die "$nbad guest test(s) or setup step(s) failed"; }
[ "$npass" -gt 0 ] || die "no guest test passed (GFIMU_KT_FILTER matched none?)"
say "PASS: the libgpiod 2 build passed $npass gpio-sim test(s) in the guest"
