#!/usr/bin/env bash
# Tier 2 of gfimu's tests: real kernel drivers in a QEMU guest.
#
#   usage: tests/kernel/run-guest.sh BUILD_DIR
#
# Boots Debian's stock bookworm kernel (linux-image-6.1.*-amd64, fetched with
# apt-get download into BUILD_DIR/kernel-cache, never installed) under
# qemu-system-x86_64 -accel tcg, with a busybox initramfs that carries the
# modules (vcan, i2c-stub, gpio-sim and the emulated-ADXL355 SPI controller built
# out of tree), the stock tools, the project binaries of tests/kernel/manifest.txt
# and their libraries. The guest (tests/kernel/guest/init) sets the devices up and
# runs tests/kernel/guest/tests.txt, printing "KTEST <name> PASS|FAIL <rc>" lines.
#
# Exit status: 0 all tests passed, 1 a failure (or a missing tool), 77 skipped
# (only with GFIMU_SKIP_KERNEL_TESTS=1).
#
# Environment:
#   GFIMU_SKIP_KERNEL_TESTS=1  skip the tier (loudly; ctest reports it skipped)
#   GFIMU_KT_TIMEOUT=240       hard limit for the guest, in seconds
#   GFIMU_KT_TEST_TIMEOUT=90   per-test limit inside the guest, in seconds
#   GFIMU_KT_FILTER=REGEX      run only the tests whose name matches (grep -E)
#   GFIMU_KT_VERBOSE=1         stream the guest console while it runs
#   GFIMU_KT_SMP=1             guest CPUs
#   GFIMU_KT_MEM=1024          guest memory, MiB
set -euo pipefail

HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
SRC_ROOT=$(cd "$HERE/../.." && pwd)

say() { echo "kernel-tier: $*"; }
die() { echo "kernel-tier: FAIL: $*" >&2; exit 1; }

if [ "${GFIMU_SKIP_KERNEL_TESTS:-0}" = 1 ]; then
  echo "##########################################################################"
  echo "### kernel-tier: SKIPPED because GFIMU_SKIP_KERNEL_TESTS=1 is set.     ###"
  echo "### The real-kernel-driver tests (vcan, i2c-stub, gpio-sim, spidev)    ###"
  echo "### did NOT run. Unset the variable to run them.                        ###"
  echo "##########################################################################"
  exit 77
fi

[ $# -eq 1 ] || { echo "usage: $0 BUILD_DIR" >&2; exit 2; }
mkdir -p "$1"
BUILD_DIR=$(cd "$1" && pwd)

CACHE=$BUILD_DIR/kernel-cache
MODDIR=$BUILD_DIR/kernel-modules
ROOT=$BUILD_DIR/kernel-initramfs
INITRD=$BUILD_DIR/kernel-initramfs.cpio
LOG=$BUILD_DIR/kernel-guest.log
mkdir -p "$CACHE" "$MODDIR"

# ---------------------------------------------------------------- tools
need_tools=(qemu-system-x86_64 busybox dash bash cpio dpkg-deb apt-get apt-cache make gcc
            depmod modprobe ldd ldconfig timeout sha256sum tar xz
            ip i2cset i2cget i2cdetect gpiodetect gpiomon gpioinfo gpioget cansend candump)
missing=()
for t in "${need_tools[@]}"; do
  command -v "$t" >/dev/null 2>&1 || missing+=("$t")
done
[ ${#missing[@]} -eq 0 ] || die "missing tools: ${missing[*]} (run scripts/setup-deps.sh kernel)"
BUSYBOX=$(command -v busybox)
if ldd "$BUSYBOX" >/dev/null 2>&1; then
  die "$BUSYBOX is dynamically linked; install busybox-static (scripts/setup-deps.sh kernel)"
fi
LINUX_SRC_TAR=/usr/src/linux-source-6.1.tar.xz
[ -f "$LINUX_SRC_TAR" ] || die "$LINUX_SRC_TAR missing; install linux-source-6.1 (scripts/setup-deps.sh kernel)"

# ---------------------------------------------------------------- kernel
# The version behind linux-image-amd64 (apt index); fall back to the cached deb.
KVER=
dep=$(apt-cache depends linux-image-amd64 2>/dev/null | sed -n 's/^ *Depends: linux-image-\(6\.1\.[^ ]*-amd64\)$/\1/p' | head -n1 || true)
if [ -n "$dep" ]; then
  KVER=$dep
else
  cached=$(ls "$CACHE"/linux-image-6.1.*-amd64_*.deb 2>/dev/null | tail -n1 || true)
  [ -n "$cached" ] || die "cannot resolve linux-image-amd64 (apt index missing? run apt-get update) and nothing cached in $CACHE"
  KVER=$(basename "$cached" | sed 's/^linux-image-\(6\.1\.[^_]*-amd64\)_.*/\1/')
fi
case $KVER in 6.1.*-amd64) ;; *) die "unexpected kernel version '$KVER' (want Debian bookworm's 6.1.*-amd64)";; esac
KHEADERS=/usr/src/linux-headers-$KVER
[ -f "$KHEADERS/Makefile" ] || die "$KHEADERS missing; install linux-headers-$KVER (scripts/setup-deps.sh kernel installs linux-headers-amd64)"

deb=$(ls "$CACHE"/linux-image-"$KVER"_*.deb 2>/dev/null | tail -n1 || true)
if [ -z "$deb" ]; then
  say "downloading linux-image-$KVER into $CACHE"
  chmod 0777 "$CACHE" 2>/dev/null || true   # lets apt's _apt user write there
  (cd "$CACHE" && apt-get download -q "linux-image-$KVER" 2>&1 | grep -v '^W: Download is performed unsandboxed' || true)
  deb=$(ls "$CACHE"/linux-image-"$KVER"_*.deb 2>/dev/null | tail -n1 || true)
  [ -n "$deb" ] || die "apt-get download linux-image-$KVER failed"
fi

KROOT=$CACHE/extract-$KVER
if [ ! -f "$KROOT/.done" ] || [ "$deb" -nt "$KROOT/.done" ]; then
  say "extracting $(basename "$deb")"
  rm -rf "$KROOT"
  mkdir -p "$KROOT"
  dpkg-deb -x "$deb" "$KROOT"
  # busybox modprobe/insmod cannot read compressed modules: decompress them.
  find "$KROOT/lib/modules" -name '*.ko.xz' -exec xz -d -f {} + 2>/dev/null || true
  find "$KROOT/lib/modules" -name '*.ko.zst' -exec sh -c 'for f; do zstd -q -d --rm "$f"; done' sh {} + 2>/dev/null || true
  find "$KROOT/lib/modules" -name '*.ko.gz' -exec gzip -d -f {} + 2>/dev/null || true
  depmod -b "$KROOT" "$KVER"
  touch "$KROOT/.done"
fi
VMLINUZ=$KROOT/boot/vmlinuz-$KVER
[ -f "$VMLINUZ" ] || die "no vmlinuz in $deb"

# ---------------------------------------------------------------- out-of-tree modules
MB=$MODDIR/$KVER
key=$( { echo "$KVER"; stat -c '%s %Y' "$LINUX_SRC_TAR"; cat "$HERE/modules/gfimu_spi_adxl355.c" "$HERE/modules/Kbuild" "$HERE/module-sources.sh" "$HERE/tools/spi_xfer.c"; } | sha256sum | cut -d' ' -f1)
if [ "$(cat "$MB/.key" 2>/dev/null || true)" != "$key" ] || [ ! -f "$MB/gpio-sim.ko" ] || [ ! -f "$MB/gfimu_spi_adxl355.ko" ] || [ ! -x "$MB/spi_xfer" ]; then
  say "building gpio-sim.ko and gfimu_spi_adxl355.ko against $KHEADERS"
  rm -rf "$MB"
  "$HERE/module-sources.sh" "$LINUX_SRC_TAR" "$MB" || die "module sources"
  make -s -C "$KHEADERS" M="$MB" modules > "$MB/build.log" 2>&1 || { cat "$MB/build.log" >&2; die "module build failed"; }
  gcc -O2 -Wall -static -o "$MB/spi_xfer" "$HERE/tools/spi_xfer.c" || die "spi_xfer build failed"
  echo "$key" > "$MB/.key"
fi

# ---------------------------------------------------------------- initramfs
say "assembling the initramfs"
rm -rf "$ROOT" "$INITRD"
mkdir -p "$ROOT"/{bin,sbin,usr/bin,usr/sbin,lib64,etc,proc,sys,dev,tmp,run,mnt,root,gfimu/bin,lib/x86_64-linux-gnu}
cp "$BUSYBOX" "$ROOT/bin/busybox"
# (the applet links are made by the guest init with busybox --install -s: one
#  fork per applet here costs seconds; existing files, the real tools, are kept)

# copy FILE (and, for ELF files, every library ldd names plus the loader)
declare -A copied=()
copy_libs() {
  local f=$1 lib out
  out=$(ldd "$f" 2>/dev/null) || return 0   # static or not ELF
  while read -r lib; do
    [ -n "$lib" ] || continue
    [ -n "${copied[$lib]:-}" ] && continue
    copied[$lib]=1
    mkdir -p "$ROOT$(dirname "$lib")"
    cp -L "$lib" "$ROOT$lib"
  done < <(awk '/=> \//{print $3} /^\t\/[^ ]+ \(/{print $1}' <<< "$out")
}
# put a host tool at DEST (path in the guest), replacing a busybox applet of the same name
add_tool() {
  local src=$1 dest=$2 name
  name=$(basename "$dest")
  rm -f "$ROOT"/{bin,sbin,usr/bin,usr/sbin}/"$name"
  mkdir -p "$ROOT$(dirname "$dest")"
  cp -L "$src" "$ROOT$dest"
  copy_libs "$src"
}
for t in ip i2cset i2cget i2cdetect i2cdump i2ctransfer gpiodetect gpiomon gpioinfo gpioget gpioset gpiofind \
         cansend candump cangen cansequence; do
  p=$(command -v "$t" 2>/dev/null || true)
  [ -n "$p" ] || continue
  add_tool "$p" "/usr/sbin/$t"
done
add_tool "$MB/spi_xfer" /usr/sbin/spi_xfer
# Debian's busybox ash runs its own applets before PATH (FEATURE_SH_STANDALONE), which
# would hide iproute2's ip and i2c-tools: /bin/sh is dash, bash is there too.
add_tool "$(command -v dash)" /bin/sh
add_tool "$(command -v bash)" /bin/bash

# modules: the closure of what the guest loads, from the stock tree, plus ours
GROOT_MOD=$ROOT/lib/modules/$KVER
mkdir -p "$GROOT_MOD/extra"
for f in modules.order modules.builtin modules.builtin.modinfo; do
  [ -f "$KROOT/lib/modules/$KVER/$f" ] && cp "$KROOT/lib/modules/$KVER/$f" "$GROOT_MOD/"
done
for m in can can_raw can_dev vcan i2c_stub i2c_dev spidev configfs; do
  out=$(modprobe -d "$KROOT" -S "$KVER" --show-depends "$m" 2>&1) || die "module $m not in the kernel package: $out"
  while read -r kind path _; do
    [ "$kind" = insmod ] || continue
    rel=${path#"$KROOT"}
    mkdir -p "$ROOT$(dirname "$rel")"
    cp "$path" "$ROOT$rel"
  done <<< "$out"
done
cp "$MB/gpio-sim.ko" "$MB/gfimu_spi_adxl355.ko" "$GROOT_MOD/extra/"
depmod -b "$ROOT" "$KVER"

# project binaries (manifest: paths relative to BUILD_DIR; a leading '?' marks an optional one)
MANIFEST=$HERE/manifest.txt
declare -A seen_bin=()
if [ -f "$MANIFEST" ]; then
  while IFS= read -r line || [ -n "$line" ]; do
    line=${line%%#*}; line=$(echo "$line" | xargs)
    [ -n "$line" ] || continue
    optional=0
    if [ "${line:0:1}" = "?" ]; then optional=1; line=$(echo "${line:1}" | xargs); fi
    f=$BUILD_DIR/$line
    if [ ! -f "$f" ]; then
      if [ $optional = 1 ]; then say "note: optional $line not built, not carried"; continue; fi
      die "manifest entry $line: $f does not exist (build it first)"
    fi
    b=$(basename "$f")
    [ -z "${seen_bin[$b]:-}" ] || die "manifest: two binaries named $b"
    seen_bin[$b]=1
    cp -L "$f" "$ROOT/gfimu/bin/$b"
    copy_libs "$f"
  done < "$MANIFEST"
fi

# scripts and data, at their repository paths
mkdir -p "$ROOT/tests/kernel" "$ROOT/tests/data" "$ROOT/config" "$ROOT/systemd"
cp -r "$HERE/guest" "$ROOT/tests/kernel/guest"
cp -r "$SRC_ROOT/tests/data/." "$ROOT/tests/data/" 2>/dev/null || true
cp -r "$SRC_ROOT/config/." "$ROOT/config/" 2>/dev/null || true
cp -r "$SRC_ROOT/systemd/." "$ROOT/systemd/"
cp "$ROOT/tests/kernel/guest/init" "$ROOT/init"
chmod +x "$ROOT/init" "$ROOT"/tests/kernel/guest/*.sh 2>/dev/null || true

# run-time parameters for the guest
{
  echo "GFIMU_KT_TEST_TIMEOUT=${GFIMU_KT_TEST_TIMEOUT:-90}"
  echo "GFIMU_KT_FILTER='${GFIMU_KT_FILTER:-}'"
} > "$ROOT/etc/gfimu-kt.conf"
echo "root:x:0:0:root:/root:/bin/sh" > "$ROOT/etc/passwd"
echo "root:x:0:" > "$ROOT/etc/group"
ldconfig -r "$ROOT" 2>/dev/null || true

(cd "$ROOT" && find . -print0 | cpio --null -o -H newc --quiet > "$INITRD")
say "initramfs: $(du -h "$INITRD" | cut -f1)"

# ---------------------------------------------------------------- boot
TIMEOUT=${GFIMU_KT_TIMEOUT:-240}
say "booting $KVER under qemu (tcg, limit ${TIMEOUT}s), console log: $LOG"
t0=$(date +%s)
qemu_cmd=(qemu-system-x86_64 -accel tcg -cpu max -smp "${GFIMU_KT_SMP:-1}" -m "${GFIMU_KT_MEM:-1024}"
          -nographic -no-reboot -nic none
          -kernel "$VMLINUZ" -initrd "$INITRD"
          -append "console=ttyS0 panic=-1 quiet")
rc=0
if [ "${GFIMU_KT_VERBOSE:-0}" = 1 ]; then
  timeout -k 5 "$TIMEOUT" "${qemu_cmd[@]}" < /dev/null 2>&1 | tee "$LOG" || rc=$?
  rc=${PIPESTATUS[0]}
else
  timeout -k 5 "$TIMEOUT" "${qemu_cmd[@]}" < /dev/null > "$LOG" 2>&1 || rc=$?
fi
t1=$(date +%s)
say "guest ran $((t1 - t0)) s (qemu status $rc)"

# ---------------------------------------------------------------- verdict
tr -d '\r' < "$LOG" > "$LOG.txt"
grep -a -E '^KSETUP ' "$LOG.txt" || true
grep -a -E '^KTEST ' "$LOG.txt" || true
fail=0
[ "$rc" -ne 124 ] && [ "$rc" -ne 137 ] || { echo "kernel-tier: guest TIMED OUT after ${TIMEOUT}s"; fail=1; }
grep -a -q '^KTEST-DONE' "$LOG.txt" || { echo "kernel-tier: no KTEST-DONE in the guest log"; fail=1; }
npass=$(grep -a -c -E '^KTEST [^ ]+ PASS' "$LOG.txt" || true)
nfail=$(grep -a -c -E '^KTEST [^ ]+ FAIL' "$LOG.txt" || true)
nsetup=$(grep -a -c -E '^KSETUP [^ ]+ FAIL' "$LOG.txt" || true)
[ "$nfail" -eq 0 ] || fail=1
[ "$nsetup" -eq 0 ] || { echo "kernel-tier: $nsetup guest setup step(s) failed"; fail=1; }
[ "$npass" -gt 0 ] || { echo "kernel-tier: no test passed"; fail=1; }
if [ $fail -ne 0 ]; then
  echo "kernel-tier: FAILED ($npass passed, $nfail failed); last 80 lines of $LOG:"
  tail -n 80 "$LOG.txt"
  exit 1
fi
echo "kernel-tier: all $npass tests passed"
exit 0
