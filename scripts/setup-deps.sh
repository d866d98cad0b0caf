#!/usr/bin/env bash
# Installs the Debian (bookworm) packages gfimu builds, tests and demos with.
# Does nothing when every package is already installed.
set -euo pipefail

PKGS=(
  build-essential cmake pkg-config
  libeigen3-dev libyaml-cpp-dev libspdlog-dev catch2 libbenchmark-dev
  libgpiod-dev libsystemd-dev
  clang libclang-rt-14-dev passwd util-linux systemd strace
  python3 python3-numpy python3-yaml python3-matplotlib
)

# The kernel test tier (tests/kernel): QEMU, a busybox initramfs, the stock tools it
# carries, and headers + sources to build gpio-sim and the emulated SPI controller.
# linux-headers-amd64 pulls the headers of the kernel behind linux-image-amd64,
# which tests/kernel/run-guest.sh fetches with apt-get download (not installed).
KERNEL_PKGS=(
  qemu-system-x86 busybox-static cpio kmod xz-utils
  linux-headers-amd64 linux-source-6.1
  gpiod i2c-tools can-utils iproute2
)

missing=()
for p in "${PKGS[@]}" "${KERNEL_PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed' || missing+=("$p")
done

if [ ${#missing[@]} -eq 0 ]; then
  exit 0
fi

echo "setup-deps: installing ${missing[*]}"
SUDO=
if [ "$(id -u)" -ne 0 ]; then SUDO=sudo; fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
