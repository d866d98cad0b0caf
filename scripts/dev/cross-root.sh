#!/usr/bin/env bash
# Creates the amd64 Debian bookworm root in which scripts/cross.sh (and a cross
# dpkg-buildpackage -a ARCH) builds gfimu for ARCH: the cross toolchain, qemu-user, and
# the ARCH build of every library gfimu links against. libyaml-cpp-dev is not Multi-Arch
# co-installable, so each ARCH has a root of its own holding only its ARCH one.
# Created once; a later run reuses it and builds it anew only when the package list below
# (or the mirror) has changed. Prints the root's path on its last stdout line.
#   usage: scripts/dev/cross-root.sh ARCH        (ARCH: arm64 | armhf)
#   GFIMU_CROSS_CACHE   where the roots live (default: <repo>/build-cross); the root is
#                       $GFIMU_CROSS_CACHE/ARCH/root
#   GFIMU_CROSS_MIRROR  Debian mirror (default: http://deb.debian.org/debian)
set -euo pipefail

usage() { echo "usage: $0 arm64|armhf" >&2; exit 2; }
[ $# -eq 1 ] || usage
arch=$1
case "$arch" in
  arm64 | armhf) ;;
  *) echo "cross-root: unknown ARCH '$arch' (arm64, armhf)" >&2; usage ;;
esac
[ "$(id -u)" -eq 0 ] || { echo "cross-root: needs root (mmdebstrap root mode, chroot)" >&2; exit 1; }
command -v mmdebstrap >/dev/null || { echo "cross-root: mmdebstrap not found (scripts/setup-deps.sh cross)" >&2; exit 1; }

repo=$(cd "$(dirname "$0")/../.." && pwd)
cache=${GFIMU_CROSS_CACHE:-$repo/build-cross}/$arch
root=$cache/root
mirror=${GFIMU_CROSS_MIRROR:-http://deb.debian.org/debian}
suite=bookworm

# Native (amd64) tools: the cross compilers, CMake, qemu-user to run the ARCH programs,
# Python and the programs that tests/daemon/e2e.py starts (useradd, setpriv, runuser,
# systemd-socket-activate, strace), the broker, its clients and openssl that
# tests/bridge/mqtt_e2e.py starts, and what dpkg-buildpackage -a ARCH needs (debhelper,
# help2man, fakeroot, dpkg-dev, build-essential, which the build-dependency check always
# requires). Eigen and Catch2 are headers for every architecture.
native=(
  "crossbuild-essential-$arch" build-essential dpkg-dev debhelper help2man fakeroot
  cmake ccache pkg-config python3 qemu-user
  libeigen3-dev catch2
  passwd util-linux systemd strace
  mosquitto mosquitto-clients openssl
)
# The ARCH libraries gfimu builds against; pkg-config:ARCH brings the
# <triplet>-pkg-config that searches the ARCH multiarch folders.
foreign=(
  libyaml-cpp-dev libspdlog-dev libfmt-dev libgpiod-dev libsystemd-dev libbenchmark-dev
  libmosquitto-dev libstdc++6 pkg-config
)
pkgs=("${native[@]}")
for p in "${foreign[@]}"; do pkgs+=("$p:$arch"); done
# What the root was made from; a different list or mirror makes a new root.
want=$(printf '%s\n' "suite=$suite" "mirror=$mirror" "architectures=amd64,$arch" "${pkgs[@]}" | sort)

# Removing a root must never descend into a mount (scripts/cross.sh bind-mounts the source
# tree and /proc there while it builds).
assert_unmounted() {
  local dir
  dir=$(realpath -m "$1")
  if awk -v d="$dir" '$5 == d || index($5, d "/") == 1 { found = 1 } END { exit !found }' /proc/self/mountinfo; then
    echo "cross-root: something is mounted under $dir (a scripts/cross.sh still running?); not touching it" >&2
    exit 1
  fi
}

# /etc/hosts as an installed Debian system has it: the tests' brokers listen on localhost.
hosts() {
  [ -s "$1/etc/hosts" ] || printf '127.0.0.1\tlocalhost\n::1\tlocalhost ip6-localhost ip6-loopback\n' >"$1/etc/hosts"
}

if [ -d "$root" ] && [ -f "$cache/root.pkgs" ] && [ "$(cat "$cache/root.pkgs")" = "$want" ]; then
  hosts "$root"
  echo "cross-root: $arch root up to date"
  echo "$root"
  exit 0
fi

mkdir -p "$cache"
new=$cache/root.new
assert_unmounted "$new"
rm -rf "$new"
trap 'rm -rf "$new"' EXIT
echo "cross-root: creating the $arch root ($suite, $mirror) at $root"
start=$(date +%s)
mmdebstrap --variant=apt --mode=root --architectures="amd64,$arch" \
  --include="$(IFS=,; echo "${pkgs[*]}")" \
  --aptopt='Acquire::Retries "3"' \
  --dpkgopt='path-exclude=/usr/share/doc/*' --dpkgopt='path-include=/usr/share/doc/*/copyright' \
  --dpkgopt='path-exclude=/usr/share/man/*' --dpkgopt='path-exclude=/usr/share/locale/*' \
  "$suite" "$new" "$mirror"
# The ARCH loader that qemu-user starts programs with (-L /).
case "$arch" in
  arm64) loader=/lib/ld-linux-aarch64.so.1 ;;
  armhf) loader=/lib/ld-linux-armhf.so.3 ;;
esac
[ -e "$new$loader" ] || { echo "cross-root: $loader missing from the new root" >&2; exit 1; }
hosts "$new"
if [ -d "$root" ]; then
  assert_unmounted "$root"
  rm -rf "$root"
fi
mv "$new" "$root"
trap - EXIT
printf '%s\n' "$want" >"$cache/root.pkgs.tmp" && mv "$cache/root.pkgs.tmp" "$cache/root.pkgs"
echo "cross-root: $arch root made in $(($(date +%s) - start)) s"
echo "$root"
