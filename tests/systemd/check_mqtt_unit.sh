#!/usr/bin/env bash
# gfimu-mqtt.service as systemd reads it: it verifies (systemd-analyze verify), its
# exposure (systemd-analyze security --offline) stays low although it has the network,
# the network is IPv4/IPv6 and AF_UNIX only, no capabilities, and it restarts on failure
# after gfimud. UNIT: BUILD/systemd/gfimu-mqtt.service as CMake configured it.
#   usage: tests/systemd/check_mqtt_unit.sh UNIT
set -euo pipefail
unit=${1:?usage: check_mqtt_unit.sh UNIT}
fail() { echo "check_mqtt_unit: FAIL: $*"; exit 1; }
[ -f "$unit" ] || fail "$unit: no such file (configure the build with GFIMU_MQTT=ON)"
if grep -n '@[A-Za-z_]*@' "$unit"; then fail "$unit: placeholders left unconfigured"; fi
command -v systemd-analyze >/dev/null || fail "systemd-analyze not found (Debian package systemd; scripts/setup-deps.sh daemon)"
key() { sed -n "s/^$1=//p" "$unit" | tail -1; }
exec_start=$(key ExecStart)
case ${exec_start%% *} in /*/gfimu-mqtt) ;; *) fail "ExecStart='$exec_start', want an absolute path to gfimu-mqtt" ;; esac
[ "$(key RestrictAddressFamilies)" = "AF_UNIX AF_INET AF_INET6" ] ||
  fail "RestrictAddressFamilies='$(key RestrictAddressFamilies)', want AF_UNIX AF_INET AF_INET6"
grep -q '^CapabilityBoundingSet=$' "$unit" || fail "CapabilityBoundingSet= is not empty"
[ "$(key Restart)" = on-failure ] || fail "Restart=$(key Restart), want on-failure"
[ "$(key DynamicUser)" = yes ] && [ "$(key SupplementaryGroups)" = gfimu ] || fail "DynamicUser=yes in group gfimu"
grep -q '^After=.*gfimud.service' "$unit" && grep -q '^Wants=.*gfimud.service' "$unit" || fail "not After=/Wants= gfimud"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
root=$work/root
mkdir -p "$root/etc/systemd/system"
cp "$unit" "$root/etc/systemd/system/gfimu-mqtt.service"
e=$(systemd-analyze security --offline=true --root="$root" gfimu-mqtt.service 2>&1 |
  sed -n 's/.*Overall exposure level for gfimu-mqtt.service: \([0-9.]*\).*/\1/p')
awk -v v="$e" 'BEGIN { exit !(v != "" && v + 0 <= 2.0) }' || fail "exposure of gfimu-mqtt.service is '$e', want <= 2.0"
echo "check_mqtt_unit: exposure $e (<= 2.0), AF_UNIX AF_INET AF_INET6 only, no capabilities ok"
# verify: the unit's syntax (an unknown key is only a warning there, so any output fails);
# ExecStart's binary need not exist here (a build-tree unit).
out=$(systemd-analyze verify --man=no "$unit" 2>&1 | grep -v -e 'is not executable' -e 'No such file' \
  -e 'gfimud.service' -e 'network-online.target' || true)
[ -z "$out" ] || fail "systemd-analyze verify: $out"
echo "check_mqtt_unit: systemd-analyze verify ok"
