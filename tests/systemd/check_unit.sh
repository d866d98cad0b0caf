#!/usr/bin/env bash
# The shipped unit's hardening, read by systemd itself (systemd-analyze security --offline):
# the exposure of gfimud.service alone and with the SocketCAN drop-in, no capabilities,
# and a restart policy that never gives up. UNIT is the unit as CMake configured it from
# systemd/gfimud.service.in (BUILD/systemd/gfimud.service; ctest passes it in GFIMU_UNIT).
# (That each DeviceAllow= class is one the real drivers register is checked in the kernel
# tier: tests/kernel/guest/sanity.sh unit-devices.)
# Then gfimu-web.service, configured beside UNIT: systemd-analyze verify, its exposure,
# loopback only.
#   usage: tests/systemd/check_unit.sh SOURCE_DIR [UNIT]      (UNIT default: $GFIMU_UNIT)
set -euo pipefail
src=${1:?usage: check_unit.sh SOURCE_DIR [UNIT]}
unit=${2:-${GFIMU_UNIT:-}}
fail() { echo "check_unit: FAIL: $*"; exit 1; }
[ -n "$unit" ] || fail "no configured unit: pass BUILD/systemd/gfimud.service (or set GFIMU_UNIT)"
[ -f "$unit" ] || fail "$unit: no such file (configure the build: cmake -S . -B BUILD)"
if grep -n '@[A-Za-z_]*@' "$unit"; then fail "$unit: placeholders left unconfigured"; fi
exec_start=$(sed -n 's/^ExecStart=\([^ ]*\).*/\1/p' "$unit")
case $exec_start in /*/gfimud) ;; *) fail "$unit: ExecStart='$exec_start', want an absolute path to gfimud" ;; esac
echo "check_unit: $unit: ExecStart=$exec_start ok"
command -v systemd-analyze >/dev/null || fail "systemd-analyze not found (Debian package systemd; scripts/setup-deps.sh daemon)"

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

# exposure FILE...: systemd-analyze's overall exposure of gfimud.service in a root of its own.
exposure() {
  local root=$work/root-$#
  mkdir -p "$root/etc/systemd/system/gfimud.service.d"
  cp "$unit" "$root/etc/systemd/system/gfimud.service"
  [ $# -eq 0 ] || cp "$1" "$root/etc/systemd/system/gfimud.service.d/"
  systemd-analyze security --offline=true --root="$root" gfimud.service 2>&1 |
    sed -n 's/.*Overall exposure level for gfimud.service: \([0-9.]*\).*/\1/p'
}
within() { awk -v v="$1" -v max="$2" 'BEGIN { exit !(v != "" && v + 0 <= max + 0) }'; }

e=$(exposure)
within "$e" 1.2 || fail "exposure of gfimud.service is '$e', want <= 1.2"
echo "check_unit: exposure of gfimud.service $e (<= 1.2) ok"
cp "$src/systemd/gfimud-can.conf" "$work/can.conf"
e=$(exposure "$work/can.conf")
within "$e" 1.7 || fail "exposure with the CAN drop-in is '$e', want <= 1.7"
echo "check_unit: exposure with gfimud-can.conf $e (<= 1.7) ok"

# key NAME: the value of the last NAME= line of the unit (systemd: the last one wins).
key() { sed -n "s/^$1=//p" "$unit" | tail -1; }
grep -q '^AmbientCapabilities=' "$unit" && fail "AmbientCapabilities= is set: LimitRTPRIO/LimitMEMLOCK cover SCHED_FIFO and mlockall"
grep -q '^CapabilityBoundingSet=$' "$unit" && [ "$(key CapabilityBoundingSet)" = "" ] ||
  fail "CapabilityBoundingSet='$(key CapabilityBoundingSet)', want empty"
[ "$(key LimitRTPRIO)" -ge 1 ] && [ "$(key LimitMEMLOCK)" = infinity ] || fail "LimitRTPRIO/LimitMEMLOCK"
echo "check_unit: no capabilities, LimitRTPRIO=$(key LimitRTPRIO) LimitMEMLOCK=$(key LimitMEMLOCK) ok"
[ "$(key StartLimitIntervalSec)" = 0 ] || fail "StartLimitIntervalSec='$(key StartLimitIntervalSec)': a start limit gives up on a device missing at boot"
[ "$(key Restart)" = on-failure ] && [ -n "$(key RestartSec)" ] || fail "Restart=$(key Restart) RestartSec=$(key RestartSec)"
[ -n "$(key RestartMaxDelaySec)" ] && [ "$(key RestartSteps)" -ge 1 ] || fail "no restart back-off (RestartSteps=, RestartMaxDelaySec=)"
echo "check_unit: restarts every $(key RestartSec) growing to $(key RestartMaxDelaySec), no start limit ok"

# gfimu-web.service (the dashboard, systemd/gfimu-web.service.in), configured beside UNIT:
# systemd-analyze verify finds nothing to say (an unknown key is only a warning there, so
# any output fails; ExecStart= pointed at a stand-in program), its exposure, and the
# loopback-only defaults.
web=$(dirname "$unit")/gfimu-web.service
[ -f "$web" ] || fail "$web: no such file (configure the build: cmake -S . -B BUILD)"
if grep -n '@[A-Za-z_]*@' "$web"; then fail "$web: placeholders left unconfigured"; fi
mkdir -p "$work/web/bin" "$work/web/root/etc/systemd/system"
cp /bin/true "$work/web/bin/gfimu-web"
sed "s|^ExecStart=[^ ]*/gfimu-web |ExecStart=$work/web/bin/gfimu-web |" "$web" >"$work/web/gfimu-web.service"
grep -q "^ExecStart=$work/web/bin/gfimu-web " "$work/web/gfimu-web.service" || fail "$web: ExecStart= does not run .../gfimu-web"
out=$(systemd-analyze verify --man=no "$work/web/gfimu-web.service" 2>&1) && [ -z "$out" ] ||
  fail "systemd-analyze verify $web: $out"
echo "check_unit: systemd-analyze verify $web ok"
cp "$web" "$work/web/root/etc/systemd/system/gfimu-web.service"
e=$(systemd-analyze security --offline=true --root="$work/web/root" gfimu-web.service 2>&1 |
  sed -n 's/.*Overall exposure level for gfimu-web.service: \([0-9.]*\).*/\1/p')
within "$e" 1.5 || fail "exposure of gfimu-web.service is '$e', want <= 1.5"
echo "check_unit: exposure of gfimu-web.service $e (<= 1.5) ok"
wkey() { sed -n "s/^$1=//p" "$web" | tail -1; }
[ "$(wkey IPAddressAllow)" = localhost ] && [ "$(wkey IPAddressDeny)" = any ] ||
  fail "gfimu-web.service: IPAddressAllow=$(wkey IPAddressAllow) IPAddressDeny=$(wkey IPAddressDeny), want localhost, any"
[ "$(wkey RestrictAddressFamilies)" = "AF_UNIX AF_INET AF_INET6" ] || fail "gfimu-web.service: RestrictAddressFamilies=$(wkey RestrictAddressFamilies)"
exec_web=$(wkey ExecStart)
[[ $exec_web == *" --listen 127.0.0.1:"* && $exec_web != *--allow-remote* ]] ||
  fail "gfimu-web.service: ExecStart= must listen on loopback, without --allow-remote"
[ "$(wkey DynamicUser)" = yes ] && [ "$(wkey SupplementaryGroups)" = gfimu ] && [ "$(wkey ProtectSystem)" = strict ] ||
  fail "gfimu-web.service: want DynamicUser=yes, SupplementaryGroups=gfimu (the socket's group), ProtectSystem=strict"
grep -q '^After=.*gfimud\.service' "$web" || fail "gfimu-web.service: not After=gfimud.service"
echo "check_unit: gfimu-web.service loopback only (IPAddressAllow=localhost), in the gfimu group ok"
