#!/usr/bin/env bash
# Installs the Debian (bookworm) packages that the named jobs need; does nothing when
# every one of them is already installed.
#   usage: scripts/setup-deps.sh [JOB ...]        (default: all)
#   demo    build gfimu (tools, gfimud, the test programs) and run scripts/demo.sh
#   test    what scripts/test.sh runs: demo + daemon + kernel + lint + dtc + help2man
#   full    what scripts/test.sh --full runs: test + fuzz + cross + package + system
#   daemon  demo + the programs the gfimud end-to-end and systemd unit tests start
#   kernel  demo + the kernel test tier (tests/kernel, scripts/dev/kernel-tier.sh)
#   lint    demo + clang-format and clang-tidy (ctest lint.format, lint.tidy)
#   fuzz    demo + clang with libFuzzer and its sanitizer runtimes (scripts/dev/fuzz.sh)
#   bench   demo (scripts/bench.sh needs nothing more)
#   study   demo + numpy, PyYAML and matplotlib (scripts/dev/accuracy-report.sh, the studies)
#   cross   mmdebstrap and qemu-user for scripts/cross.sh (arm64, armhf)
#   package debhelper, help2man and lintian for scripts/package.sh
#   system  package + kernel + mmdebstrap and QEMU for scripts/system-test.sh (amd64)
#   system-arm64  system + qemu-system-arm, qemu-user-static and arch-test for
#                 scripts/system-test.sh arm64 (its root is made through binfmt_misc)
#   all     every job
set -euo pipefail

# CMake configures the tests too (Catch2, Google Benchmark, Python for the end-to-end
# tests); demo.sh prints with column (bsdextrautils).
DEMO_PKGS=(
  build-essential cmake pkg-config python3 bsdextrautils
  libeigen3-dev libyaml-cpp-dev libspdlog-dev catch2 libbenchmark-dev
  libgpiod-dev libsystemd-dev libmosquitto-dev
)
# useradd/groupadd (passwd), setpriv (util-linux), systemd-socket-activate and
# systemd-analyze (systemd), strace: tests/daemon/e2e.py, tests/systemd/check_unit.sh;
# matplotlib and Chromium (headless): gfimu-plot and gfimu-web against gfimud
# (tests/python/test_plot.py, test_web.py).
# mosquitto, mosquitto-clients and openssl: the MQTT bridge's tests (tests/bridge/mqtt_e2e.py:
# a broker on loopback, mosquitto_sub, mosquitto_passwd, a test CA).
DAEMON_PKGS=(passwd util-linux systemd strace python3-matplotlib chromium mosquitto mosquitto-clients openssl)
# QEMU, a busybox initramfs, the stock tools it carries, and headers + sources to build
# gpio-sim and the emulated SPI controller. linux-headers-amd64 pulls the headers of the
# kernel behind linux-image-amd64, which tests/kernel/run-guest.sh fetches with
# apt-get download (not installed).
KERNEL_PKGS=(
  qemu-system-x86 busybox-static cpio kmod xz-utils
  linux-headers-amd64 linux-source-6.1
  gpiod i2c-tools can-utils iproute2
)
LINT_PKGS=(clang-format clang-tidy)
# dtc and fdtget for the device-tree overlays' test (tests/hardware), help2man for the man
# pages that the install test (tests/install) checks.
DTS_PKGS=(device-tree-compiler help2man)
FUZZ_PKGS=(clang libclang-rt-14-dev)
STUDY_PKGS=(python3-numpy python3-yaml python3-matplotlib)
CROSS_PKGS=(mmdebstrap qemu-user)
PACKAGE_PKGS=(debhelper help2man lintian fakeroot)
SYSTEM_PKGS=(mmdebstrap qemu-system-x86)
SYSTEM_ARM64_PKGS=(qemu-system-arm qemu-user-static binfmt-support arch-test)

jobs=("$@")
[ ${#jobs[@]} -gt 0 ] || jobs=(all)
want=("${DEMO_PKGS[@]}")
for job in "${jobs[@]}"; do
  case "$job" in
    demo | bench) ;;
    daemon) want+=("${DAEMON_PKGS[@]}") ;;
    kernel) want+=("${KERNEL_PKGS[@]}") ;;
    lint) want+=("${LINT_PKGS[@]}") ;;
    fuzz) want+=("${FUZZ_PKGS[@]}") ;;
    study) want+=("${STUDY_PKGS[@]}") ;;
    cross) want+=("${CROSS_PKGS[@]}") ;;
    package) want+=("${PACKAGE_PKGS[@]}") ;;
    system) want+=("${PACKAGE_PKGS[@]}" "${SYSTEM_PKGS[@]}" "${KERNEL_PKGS[@]}") ;;
    system-arm64) want+=("${PACKAGE_PKGS[@]}" "${SYSTEM_PKGS[@]}" "${KERNEL_PKGS[@]}" "${SYSTEM_ARM64_PKGS[@]}") ;;
    test) want+=("${DAEMON_PKGS[@]}" "${KERNEL_PKGS[@]}" "${LINT_PKGS[@]}" "${DTS_PKGS[@]}") ;;
    full) want+=("${DAEMON_PKGS[@]}" "${KERNEL_PKGS[@]}" "${LINT_PKGS[@]}" "${DTS_PKGS[@]}" "${FUZZ_PKGS[@]}"
                 "${CROSS_PKGS[@]}" "${PACKAGE_PKGS[@]}" "${SYSTEM_PKGS[@]}") ;;
    all) want+=("${DAEMON_PKGS[@]}" "${KERNEL_PKGS[@]}" "${LINT_PKGS[@]}" "${DTS_PKGS[@]}" "${FUZZ_PKGS[@]}" "${STUDY_PKGS[@]}"
                "${CROSS_PKGS[@]}" "${PACKAGE_PKGS[@]}" "${SYSTEM_PKGS[@]}" "${SYSTEM_ARM64_PKGS[@]}") ;;
    *)
      echo "setup-deps: unknown job '$job' (demo, test, full, daemon, kernel, lint, fuzz, bench, study, cross, package, system, system-arm64, all)" >&2
      exit 2
      ;;
  esac
done

missing=()
for p in "${want[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed' || missing+=("$p")
done
[ ${#missing[@]} -eq 0 ] && exit 0
# One package named by several jobs is asked for once.
mapfile -t missing < <(printf '%s\n' "${missing[@]}" | sort -u)

echo "setup-deps: installing ${missing[*]}"
SUDO=
if [ "$(id -u)" -ne 0 ]; then SUDO=sudo; fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
