#!/usr/bin/env bash
# System test: gfimu's Debian packages installed and gfimud run under real systemd (PID 1)
# in a QEMU guest booted with Debian bookworm's own kernel and initramfs.
#
#   usage: scripts/system-test.sh [--prepare] [amd64|arm64]        (default: amd64)
#   --prepare: steps 1 and the module build of 2 only (the cached image and modules made
#   or brought up to date, nothing booted), so that a later run only boots; test.sh --full
#   prepares while it builds the other parts.
#
# 1. The guest image (cached in ${GFIMU_SYSTEM_CACHE:-<repo>/build-system}/ARCH/ and reused
#    while its package list is unchanged): mmdebstrap makes a bookworm root from
#    deb.debian.org with systemd, udev, Debian's kernel and initramfs-tools, the run-time
#    libraries the packages depend on and the boot unit tests/system/gfimu-system-test.service;
#    mke2fs -d turns it into an ext4 image (no loop mount). Debian's vmlinuz and initrd are
#    kept beside it.
# 2. Every run: the kernel tier's out-of-tree modules (tests/kernel/modules: gpio-sim and
#    the emulated-ADXL355 SPI controller) are built against the guest kernel's headers
#    (for arm64 in an arm64 root of their own, through binfmt_misc; cached), and a payload disk (ext4, label gfimu-payload) carries the .debs of
#    <repo>/build-deb/ (scripts/package.sh ARCH), the modules, tests/system/guest/,
#    config/ and tests/data/. The root disk is the cached image with snapshot=on (the
#    guest's writes go to a temporary file under the run folder), so it is never written.
# 3. Boots qemu-system-x86_64 (KVM when /dev/kvm is usable, else TCG) or
#    qemu-system-aarch64 (TCG). In the guest the boot unit runs tests/system/guest/run.sh,
#    which installs the packages with dpkg under the running systemd, runs the checks,
#    prints "SYSTEST <name> PASS|FAIL <secs>s [detail]" lines on the console and powers
#    off. This script prints those lines and exits 0 only when every check passed.
#
# Exit status: 0 all checks passed; 1 a check failed, the guest timed out or a
# prerequisite is missing (named).
#
# Environment:
#   GFIMU_SYSTEM_CACHE      image and build cache (default <repo>/build-system)
#   GFIMU_SYSTEM_DEBS       folder of the .debs (default <repo>/build-deb)
#   GFIMU_SYSTEM_TIMEOUT    hard limit for the guest, s (default 600 amd64, 1800 arm64)
#   GFIMU_SYSTEM_MIRROR     Debian mirror (default http://deb.debian.org/debian)
#   GFIMU_SYSTEM_SMP, GFIMU_SYSTEM_MEM   guest CPUs (default 2) and MiB (default 1024)
#   GFIMU_SYSTEM_VERBOSE=1  stream the guest console
#   GFIMU_SYSTEM_FILTER=ERE run only the checks whose name matches (the install step
#                           always runs)
set -euo pipefail

usage() { echo "usage: $0 [--prepare] [amd64|arm64]" >&2; exit 2; }
PREPARE=0
if [ "${1:-}" = --prepare ]; then
  PREPARE=1
  shift
fi
[ $# -le 1 ] || usage
ARCH=${1:-amd64}
case $ARCH in amd64 | arm64) ;; *) usage ;; esac

REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
SYS=$REPO/tests/system
CACHE_ROOT=${GFIMU_SYSTEM_CACHE:-$REPO/build-system}
CACHE=$CACHE_ROOT/$ARCH
DEBS=${GFIMU_SYSTEM_DEBS:-$REPO/build-deb}
MIRROR=${GFIMU_SYSTEM_MIRROR:-http://deb.debian.org/debian}
SECURITY_MIRROR=${MIRROR%/debian}/debian-security
SUITE=bookworm

say() { echo "system-test: $*"; }
die() { echo "system-test: FAIL: $*" >&2; exit 1; }
now() { date +%s; }
T_START=$(now)

[ "$(id -u)" -eq 0 ] || die "needs root (mmdebstrap root mode, an image owned by root)"

case $ARCH in
  amd64)
    QEMU=qemu-system-x86_64 FLAVOUR=amd64 CONSOLE=ttyS0 DEFAULT_TIMEOUT=600
    ;;
  arm64)
    QEMU=qemu-system-aarch64 FLAVOUR=arm64 CONSOLE=ttyAMA0 DEFAULT_TIMEOUT=1800
    ;;
esac
TIMEOUT=${GFIMU_SYSTEM_TIMEOUT:-$DEFAULT_TIMEOUT}

need=(mmdebstrap "$QEMU" mke2fs dpkg-deb sha256sum make gcc timeout xz)
[ "$ARCH" = amd64 ] || need+=(arch-test update-binfmts)
missing=()
for t in "${need[@]}"; do command -v "$t" >/dev/null 2>&1 || missing+=("$t"); done
[ ${#missing[@]} -eq 0 ] || die "missing tools: ${missing[*]} (scripts/setup-deps.sh $([ "$ARCH" = amd64 ] && echo system || echo system-arm64))"
if [ "$ARCH" = arm64 ] && [ ! -e /proc/sys/fs/binfmt_misc/qemu-aarch64 ]; then
  # mmdebstrap runs the arm64 root's maintainer scripts, and the module build its gcc,
  # through binfmt_misc with qemu-user-static.
  mountpoint -q /proc/sys/fs/binfmt_misc || mount -t binfmt_misc binfmt_misc /proc/sys/fs/binfmt_misc ||
    die "binfmt_misc is not mounted at /proc/sys/fs/binfmt_misc and cannot be"
  update-binfmts --enable qemu-aarch64 > /dev/null 2>&1 || true
  [ -e /proc/sys/fs/binfmt_misc/qemu-aarch64 ] || die "qemu-aarch64 is not registered in binfmt_misc (update-binfmts --enable qemu-aarch64 failed; qemu-user-static installed?)"
fi
LINUX_SRC_TAR=/usr/src/linux-source-6.1.tar.xz
[ -f "$LINUX_SRC_TAR" ] || die "$LINUX_SRC_TAR missing; install linux-source-6.1 (scripts/setup-deps.sh kernel)"

mkdir -p "$CACHE"
WORK=$(mktemp -d "$CACHE/run.XXXXXX")
cleanup() { rm -rf "$WORK" "$CACHE/image.new"; }
trap cleanup EXIT

# ---------------------------------------------------------------- the packages
shopt -s nullglob
debs=()
for f in "$DEBS"/*_"$ARCH".deb "$DEBS"/*_all.deb; do
  case $(basename "$f") in *-dbgsym_* | *dbgsym*) continue ;; esac
  debs+=("$f")
done
shopt -u nullglob
[ ${#debs[@]} -gt 0 ] || die "no $ARCH .deb in $DEBS (build them with scripts/package.sh $ARCH)"
own=()
for f in "${debs[@]}"; do own+=("$(dpkg-deb -f "$f" Package)"); done
say "packages: $(for f in "${debs[@]}"; do basename "$f"; done | tr '\n' ' ')"

# The run-time dependencies of the .debs (first alternative, no version), installed in the
# image: the guest has no network, so dpkg -i there finds them already present.
deb_deps() {
  local f
  for f in "${debs[@]}"; do dpkg-deb -f "$f" Depends; echo; dpkg-deb -f "$f" Pre-Depends; echo; done |
    tr ',' '\n' | sed -e 's/|.*//' -e 's/(.*)//' -e 's/:any//' -e 's/[[:space:]]//g' | grep -v '^$' |
    grep -v -x -F -f <(printf '%s\n' "${own[@]}") | sort -u
}

# ---------------------------------------------------------------- the image
# The kernel: the ABI of the amd64 headers installed here (linux-headers-amd64, which the
# out-of-tree modules are built against), in the FLAVOUR of ARCH.
hdr=$(ls -d /usr/src/linux-headers-6.1.*-amd64 2>/dev/null | sort -V | tail -n1 || true)
[ -n "$hdr" ] && [ -f "$hdr/Makefile" ] || die "no /usr/src/linux-headers-6.1.*-amd64 (scripts/setup-deps.sh kernel)"
KABI=${hdr#/usr/src/linux-headers-}
KVER=${KABI%-amd64}-$FLAVOUR

# mosquitto and its clients: the broker the mqtt check points gfimu-mqtt at.
base_pkgs=(
  systemd systemd-sysv udev kmod passwd util-linux procps mawk e2fsprogs
  initramfs-tools zstd "linux-image-$KVER" mosquitto mosquitto-clients
)
mapfile -t dep_pkgs < <(deb_deps)
mapfile -t image_pkgs < <(printf '%s\n' "${base_pkgs[@]}" "${dep_pkgs[@]}" | sort -u)
# The image is made anew when what it is made from changes, or when a .deb depends on a
# package it lacks (image.packages: what dpkg had installed in it).
image_key=$( {
  printf '%s\n' "suite=$SUITE" "mirror=$MIRROR" "arch=$ARCH" "${base_pkgs[@]}"
  cat "$SYS/gfimu-system-test.service" "$SYS/image-setup.sh" "$SYS/initramfs-setup.sh"
} | sha256sum | cut -d' ' -f1)
lacking=()
if [ -f "$CACHE/image.packages" ]; then
  for p in "${dep_pkgs[@]}"; do grep -q -x -F "$p" "$CACHE/image.packages" || lacking+=("$p"); done
fi

IMG=$CACHE/root.ext4
if [ "$(cat "$CACHE/image.key" 2>/dev/null || true)" = "$image_key" ] && [ ${#lacking[@]} -eq 0 ] &&
   [ -f "$IMG" ] && [ -f "$CACHE/vmlinuz" ] && [ -f "$CACHE/initrd.img" ] && [ -f "$CACHE/image.packages" ]; then
  say "image up to date ($IMG)"
  T_IMAGE=0
else
  t0=$(now)
  [ ${#lacking[@]} -eq 0 ] || say "the cached image lacks ${lacking[*]}"
  say "creating the $ARCH image ($SUITE from $MIRROR): ${image_pkgs[*]}"
  rm -f "$CACHE/image.key" "$CACHE/image.packages"
  NEW=$CACHE/image.new
  rm -rf "$NEW"
  mkdir -p "$NEW"
  mmdebstrap --variant=minbase --mode=root --architectures="$ARCH" \
    --include="$(IFS=,; echo "${image_pkgs[*]}")" \
    --aptopt='Acquire::Retries "3"' \
    --dpkgopt='path-exclude=/usr/share/doc/*' --dpkgopt='path-include=/usr/share/doc/*/copyright' \
    --dpkgopt='path-exclude=/usr/share/man/*' --dpkgopt='path-exclude=/usr/share/locale/*' \
    --setup-hook="sh '$SYS/initramfs-setup.sh' \"\$1\"" \
    --customize-hook="cp '$SYS/gfimu-system-test.service' \"\$1/etc/systemd/system/\"" \
    --customize-hook="sh '$SYS/image-setup.sh' \"\$1\" '$CONSOLE'" \
    "$SUITE" "$NEW/root" \
    "deb $MIRROR $SUITE main" "deb $MIRROR $SUITE-updates main" "deb $SECURITY_MIRROR $SUITE-security main" \
    > "$CACHE/mmdebstrap.log" 2>&1 || { tail -n 40 "$CACHE/mmdebstrap.log" >&2; die "mmdebstrap failed (log: $CACHE/mmdebstrap.log)"; }
  [ -f "$NEW/root/boot/vmlinuz-$KVER" ] || die "the image has no /boot/vmlinuz-$KVER"
  [ -f "$NEW/root/boot/initrd.img-$KVER" ] || die "the image has no /boot/initrd.img-$KVER (initramfs-tools)"
  chroot "$NEW/root" dpkg-query -W -f '${Package}\n' | sort > "$NEW/image.packages"
  cp "$NEW/root/boot/vmlinuz-$KVER" "$NEW/vmlinuz"
  cp "$NEW/root/boot/initrd.img-$KVER" "$NEW/initrd.img"
  # ext4 straight from the folder: no loop device, owners and modes as they are there.
  mb=$(( $(du -sm "$NEW/root" | cut -f1) + 1024 ))
  mke2fs -q -t ext4 -L gfimu-root -m 0 -d "$NEW/root" "$NEW/root.ext4" "${mb}M" > /dev/null ||
    die "mke2fs -d failed"
  rm -rf "$NEW/root"
  mv -f "$NEW/root.ext4" "$IMG"
  mv -f "$NEW/vmlinuz" "$CACHE/vmlinuz"
  mv -f "$NEW/initrd.img" "$CACHE/initrd.img"
  mv -f "$NEW/image.packages" "$CACHE/image.packages"
  echo "$KVER" > "$CACHE/kernel.version"
  echo "$image_key" > "$CACHE/image.key"
  rm -rf "$NEW"
  T_IMAGE=$(( $(now) - t0 ))
  say "image created in ${T_IMAGE}s ($(du -h --apparent-size "$IMG" | cut -f1), $(du -h "$IMG" | cut -f1) used)"
fi

# ---------------------------------------------------------------- out-of-tree modules
# The kernel tier's sources, built the way tests/kernel/run-guest.sh builds them: against
# the amd64 headers installed here, or for arm64 against Debian's arm64 headers in an arm64
# root of their own (cached beside the image), compiled there by the arm64 gcc under
# qemu-user through binfmt_misc.
t0=$(now)
mkey=$( { echo "$KVER"; stat -c '%s %Y' "$LINUX_SRC_TAR"; cat "$REPO/tests/kernel/modules/gfimu_spi_adxl355.c" "$REPO/tests/kernel/modules/Kbuild" "$REPO/tests/kernel/module-sources.sh"; } | sha256sum | cut -d' ' -f1)
if [ "$ARCH" = amd64 ]; then
  MB=$CACHE/modules/$KVER
  kbuild() { nice -n 10 make -s -j2 -C "$hdr" M="$MB" modules; }
else
  KB_ROOT=$CACHE/kbuild-root
  if [ "$(cat "$KB_ROOT/.kver" 2>/dev/null || true)" != "$KVER" ]; then
    say "creating the $ARCH module build root (linux-headers-$KVER, gcc, make)"
    rm -rf "$KB_ROOT"
    mmdebstrap --variant=minbase --mode=root --architectures="$ARCH" \
      --include="linux-headers-$KVER,gcc-12,make,libc6-dev" --aptopt='Acquire::Retries "3"' \
      --dpkgopt='path-exclude=/usr/share/doc/*' --dpkgopt='path-exclude=/usr/share/man/*' \
      "$SUITE" "$KB_ROOT" \
      "deb $MIRROR $SUITE main" "deb $MIRROR $SUITE-updates main" "deb $SECURITY_MIRROR $SUITE-security main" \
      > "$CACHE/kbuild-root.log" 2>&1 || { tail -n 40 "$CACHE/kbuild-root.log" >&2; die "mmdebstrap of the module build root failed (log: $CACHE/kbuild-root.log)"; }
    echo "$KVER" > "$KB_ROOT/.kver"
  fi
  MB=$KB_ROOT/build/modules
  kbuild() { nice -n 10 chroot "$KB_ROOT" make -s -j2 -C "/usr/src/linux-headers-$KVER" M=/build/modules modules; }
fi
if [ "$(cat "$MB/.key" 2>/dev/null || true)" = "$mkey" ] && [ -f "$MB/gpio-sim.ko" ] && [ -f "$MB/gfimu_spi_adxl355.ko" ]; then
  MODULES_OK=1
else
  say "building gpio-sim.ko and gfimu_spi_adxl355.ko for linux $KVER"
  rm -rf "$MB"
  "$REPO/tests/kernel/module-sources.sh" "$LINUX_SRC_TAR" "$MB" || die "module sources"
  kbuild > "$MB/build.log" 2>&1 || { cat "$MB/build.log" >&2; die "module build failed"; }
  echo "$mkey" > "$MB/.key"
  MODULES_OK=1
fi
T_MODULES=$(( $(now) - t0 ))
if [ "$PREPARE" = 1 ]; then
  say "prepared: image ${T_IMAGE}s (0 = cached), modules ${T_MODULES}s"
  exit 0
fi

# ---------------------------------------------------------------- payload and disks
P=$WORK/payload
mkdir -p "$P/debs" "$P/modules" "$P/config" "$P/data"
cp "${debs[@]}" "$P/debs/"
cp -r "$SYS/guest" "$P/guest"
cp -r "$REPO/config/." "$P/config/"
cp -r "$REPO/tests/data/." "$P/data/"
[ "$MODULES_OK" = 0 ] || cp "$MB/gpio-sim.ko" "$MB/gfimu_spi_adxl355.ko" "$P/modules/"
{
  echo "ARCH=$ARCH"
  echo "KVER=$KVER"
  echo "FILTER='${GFIMU_SYSTEM_FILTER:-}'"
  echo "MODULES_OK=$MODULES_OK"
} > "$P/params"
pmb=$(( $(du -sm "$P" | cut -f1) + 16 ))
mke2fs -q -t ext4 -L gfimu-payload -m 0 -d "$P" "$WORK/payload.ext4" "${pmb}M" > /dev/null

# ---------------------------------------------------------------- boot
accel=tcg
if [ "$ARCH" = amd64 ] && [ -r /dev/kvm ] && [ -w /dev/kvm ]; then accel=kvm; fi
case $ARCH in
  amd64)
    machine=(-machine q35 -accel "$accel" -cpu max)
    disk_if=virtio-blk-pci
    ;;
  arm64)
    # pauth-impdef: the cheap pointer-authentication algorithm (the architected one is slow under TCG).
    # shellcheck disable=SC2054
    machine=(-machine virt -accel tcg -cpu max,pauth-impdef=on)
    disk_if=virtio-blk-pci
    ;;
esac
LOG=$CACHE/console.log
cmdline="root=LABEL=gfimu-root rw console=$CONSOLE quiet loglevel=3 systemd.show_status=false panic=-1"
qemu_cmd=("$QEMU" "${machine[@]}" -smp "${GFIMU_SYSTEM_SMP:-2}" -m "${GFIMU_SYSTEM_MEM:-1024}"
  -nographic -no-reboot -nic none
  -kernel "$CACHE/vmlinuz" -initrd "$CACHE/initrd.img" -append "$cmdline"
  -drive "file=$IMG,format=raw,if=none,id=root,snapshot=on" -device "$disk_if,drive=root"
  -drive "file=$WORK/payload.ext4,format=raw,if=none,id=payload,readonly=on" -device "$disk_if,drive=payload")
say "booting $KVER ($ARCH, $accel, limit ${TIMEOUT}s), console log: $LOG"
t0=$(now)
rc=0
if [ "${GFIMU_SYSTEM_VERBOSE:-0}" = 1 ]; then
  TMPDIR=$WORK timeout -k 5 "$TIMEOUT" "${qemu_cmd[@]}" < /dev/null 2>&1 | tee "$LOG" || true
  rc=${PIPESTATUS[0]}
else
  TMPDIR=$WORK timeout -k 5 "$TIMEOUT" "${qemu_cmd[@]}" < /dev/null > "$LOG" 2>&1 || rc=$?
fi
T_GUEST=$(( $(now) - t0 ))

# ---------------------------------------------------------------- verdict
# journal+console prefixes each line with "[ uptime] sh[pid]: ".
tr -d '\r' < "$LOG" | sed -E -e 's/\x1bc//g' -e 's/\x1b\[[0-9;?]*[A-Za-z]//g' -e 's/^\[ *[0-9]+\.[0-9]+\] [^ ]+\[[0-9]+\]: //' > "$LOG.txt"
grep -a -E '^SYSTEST( |-BOOT|-NOTE|-DONE)' "$LOG.txt" || true
fail=0
if [ "$rc" -eq 124 ] || [ "$rc" -eq 137 ]; then
  echo "system-test: guest TIMED OUT after ${TIMEOUT}s"
  fail=1
fi
grep -a -q '^SYSTEST-DONE' "$LOG.txt" || { echo "system-test: no SYSTEST-DONE in the guest log"; fail=1; }
npass=$(grep -a -c -E '^SYSTEST [^ ]+ PASS' "$LOG.txt" || true)
nfail=$(grep -a -c -E '^SYSTEST [^ ]+ FAIL' "$LOG.txt" || true)
[ "$nfail" -eq 0 ] || fail=1
[ "$npass" -gt 0 ] || { echo "system-test: no check passed"; fail=1; }
boot=$(sed -n 's/^SYSTEST-BOOT \([0-9.]*\)s.*/\1/p' "$LOG.txt" | head -n1)
say "timings: image ${T_IMAGE}s (0 = cached), modules ${T_MODULES}s, guest ${T_GUEST}s (boot to the test unit ${boot:-?}s), total $(( $(now) - T_START ))s"
if [ $fail -ne 0 ]; then
  echo "system-test: last 60 lines of $LOG.txt:"
  tail -n 60 "$LOG.txt"
fi
echo "system-test: $npass passed, $nfail failed"
exit $fail
