#!/bin/bash
# Guest side of scripts/system-test.sh, started by gfimu-system-test.service under systemd
# (PID 1): installs the payload's .debs with dpkg, then checks gfimud under the shipped
# unit. Prints "SYSTEST <check> PASS|FAIL <secs>s [detail]" per check and
# "SYSTEST-DONE <count>" on the console; the unit powers the guest off afterwards.
#   usage: run.sh PAYLOAD_DIR
set -uo pipefail
P=$1
# shellcheck source=/dev/null
. "$P/params"
export LANG=C LC_ALL=C PATH=/usr/sbin:/usr/bin:/sbin:/bin
W=/run/gfimu-system-test
mkdir -p "$W"
chmod 0755 "$W"
CFG=/etc/gfimu/gfimu.yaml
SOCK=/run/gfimu/gfimu.sock
echo "SYSTEST-BOOT $(cut -d' ' -f1 /proc/uptime)s kernel $(uname -r), $(systemctl --version | head -n1)"

# ---------------------------------------------------------------- helpers
# (pipefail: never end a pipeline with grep -q or head, whose early exit fails the writer)
REASON=
fail() { echo "  $CHECK: $*"; REASON=$*; return 1; }
note() { echo "  $CHECK: $*"; }
prop() { systemctl show -p "$1" --value gfimud.service; }
# jfield NAME JSON: the first value of "NAME": (a number, a string without quotes, or true/false)
jfield() { grep -o "\"$1\":[^,}]*" <<< "$2" | sed -n '1s/^[^:]*://p' | tr -d '"'; }
# wait_for SECS COMMAND...: poll every 0.5 s until COMMAND succeeds
wait_for() {
  local end=$(( $(date +%s) + $1 ))
  shift
  until "$@"; do
    [ "$(date +%s)" -lt "$end" ] || return 1
    sleep 0.5
  done
}
is_active() { [ "$(prop ActiveState)" = active ] && [ "$(prop SubState)" = running ]; }
as_alice() { runuser -u alice -- timeout 30 gfimuctl "$@"; }
cursor() { journalctl -q -n 0 --show-cursor | sed -n 's/^-- cursor: //p'; }
journal_since() { journalctl -q --no-pager -o cat --after-cursor="$1" -u gfimud.service; }
status_json() { timeout 20 gfimuctl status; }

npass=0 nfail=0 ncheck=0
run_check() {
  local name=$1 fn=$2 t0 t1 secs
  if [ -n "$FILTER" ] && [ "$name" != install ] && ! grep -q -E "$FILTER" <<< "$name"; then return 0; fi
  ncheck=$((ncheck + 1))
  CHECK=$name REASON=
  echo "SYSTEST-BEGIN $name"
  t0=$(cut -d' ' -f1 /proc/uptime)
  if [ "$INSTALLED" = 0 ] && [ "$name" != install ]; then
    REASON="not run: the packages did not install"
    false
  else
    "$fn"
  fi
  local rc=$?
  t1=$(cut -d' ' -f1 /proc/uptime)
  secs=$(awk "BEGIN { printf \"%.1f\", $t1 - $t0 }")
  if [ $rc -eq 0 ]; then
    npass=$((npass + 1))
    echo "SYSTEST $name PASS ${secs}s${DETAIL:+ $DETAIL}"
  else
    nfail=$((nfail + 1))
    echo "SYSTEST $name FAIL ${secs}s ${REASON:-exit status $rc}"
  fi
  DETAIL=
}
DETAIL=
INSTALLED=0

# ---------------------------------------------------------------- checks
# The .debs with dpkg under the running systemd (their maintainer scripts run sysusers,
# tmpfiles and daemon-reload); policy-rc.d keeps them from starting gfimud with the
# packaged config. Then the replay setup: the sample log where the packaged config's
# backend.file points, loop: true; a user in the gfimu group (alice) and one outside (bob).
check_install() {
  local pkgs=() f p st
  for f in "$P"/debs/*.deb; do pkgs+=("$(dpkg-deb -f "$f" Package)"); done
  printf '#!/bin/sh\nexit 101\n' > /usr/sbin/policy-rc.d
  chmod 0755 /usr/sbin/policy-rc.d
  dpkg -i "$P"/debs/*.deb > "$W/dpkg.log" 2>&1
  local rc=$?
  rm -f /usr/sbin/policy-rc.d
  [ $rc -eq 0 ] || { sed 's/^/  dpkg: /' "$W/dpkg.log" | tail -n 30; fail "dpkg -i exit status $rc"; return 1; }
  for p in "${pkgs[@]}"; do
    st=$(dpkg-query -W -f='${Status}' "$p" 2>&1)
    [ "$st" = "install ok installed" ] || { fail "package $p: $st"; return 1; }
  done
  for f in /usr/bin/gfimud /usr/bin/gfimuctl "$CFG"; do
    [ -e "$f" ] || { fail "$f not installed"; return 1; }
  done
  systemctl cat gfimud.service > /dev/null 2>&1 || { fail "systemd does not know gfimud.service"; return 1; }
  systemctl cat gfimud.socket > /dev/null 2>&1 || { fail "systemd does not know gfimud.socket"; return 1; }
  getent passwd gfimu > /dev/null || { fail "no gfimu user (sysusers)"; return 1; }
  for g in gfimu spi gpio; do getent group "$g" > /dev/null || { fail "no group $g (sysusers)"; return 1; }; done
  cp "$CFG" "$W/packaged.yaml"
  grep -q '^calibration:' "$CFG" && { fail "$CFG already has a calibration block"; return 1; }
  local log
  log=$(sed -n '/^backend:/,/^[a-z]/s/^  file: *\([^ #]*\).*/\1/p' "$CFG" | sed -n 1p)
  [ -n "$log" ] || { fail "$CFG: no backend.file"; return 1; }
  if [ -e "$log" ]; then
    note "backend.file $log is shipped"
  else
    mkdir -p "$(dirname "$log")"
    cp "$P/data/sample-table.csv" "$log"
    chmod 0644 "$log"
    note "backend.file $log: tests/data/sample-table.csv copied there"
  fi
  sed 's/^\(  loop:\) *false/\1 true/' "$W/packaged.yaml" > "$W/replay.yaml"
  grep -q '^  loop: true' "$W/replay.yaml" || { fail "could not set backend.loop in $CFG"; return 1; }
  cp "$W/replay.yaml" "$CFG"
  id alice > /dev/null 2>&1 || useradd -M -s /bin/sh -G gfimu alice
  id bob > /dev/null 2>&1 || useradd -M -s /bin/sh bob
  INSTALLED=1
  # is-enabled exits 1 for a disabled unit, which is how the packages install them.
  DETAIL="${pkgs[*]}; enabled: gfimud $(systemctl is-enabled gfimud.service 2>&1), gfimud.socket $(systemctl is-enabled gfimud.socket 2>&1)"
  return 0
}

# systemctl start returns once READY=1 came (Type=notify); the socket from gfimud.socket.
check_start_notify() {
  timeout 60 systemctl start gfimud.service || { fail "systemctl start gfimud: exit status $?"; journalctl -u gfimud -n 20 --no-pager; return 1; }
  [ "$(prop Type)" = notify ] || { fail "Type=$(prop Type), want notify"; return 1; }
  is_active || { fail "after start: $(prop ActiveState)/$(prop SubState)"; return 1; }
  [ "$(systemctl is-active gfimud.socket)" = active ] || { fail "gfimud.socket is $(systemctl is-active gfimud.socket)"; return 1; }
  local s
  s=$(status_json) || { fail "gfimuctl status failed"; return 1; }
  [ "$(jfield ready "$s")" = true ] || { fail "STATUS ready is '$(jfield ready "$s")'"; return 1; }
  [ "$(jfield backend "$s")" = replay ] || { fail "STATUS backend is '$(jfield backend "$s")'"; return 1; }
  DETAIL="MainPID $(prop MainPID), StatusText '$(prop StatusText)', WatchdogUSec $(prop WatchdogUSec)"
}

check_group_access() {
  local st out n seqs
  st=$(stat -c '%a %U %G' "$SOCK" 2>&1)
  [ "$st" = "660 gfimu gfimu" ] || { fail "$SOCK: '$st', want '660 gfimu gfimu'"; return 1; }
  out=$(as_alice get) || { fail "alice: gfimuctl get: exit status $?: $out"; return 1; }
  grep -q '"class":"STATE"' <<< "$out" || { fail "alice: get printed '$out'"; return 1; }
  out=$(as_alice watch -n 5) || { fail "alice: gfimuctl watch -n 5: exit status $?"; return 1; }
  n=$(grep -c '"class":"STATE"' <<< "$out")
  [ "$n" = 5 ] || { fail "alice: watch -n 5 gave $n states"; return 1; }
  seqs=$(grep -o '"seq":[0-9]*' <<< "$out" | cut -d: -f2 | tr '\n' ' ')
  awk -v s="$seqs" 'BEGIN { n = split(s, a, " "); for (i = 2; i <= n; i++) if (a[i] + 0 <= a[i - 1] + 0) exit 1 }' ||
    { fail "alice: watch seq not increasing: $seqs"; return 1; }
  out=$(as_alice status) || { fail "alice: gfimuctl status: exit status $?"; return 1; }
  grep -q '"class":"STATUS"' <<< "$out" || { fail "alice: status printed '${out:0:200}'"; return 1; }
  local cmd
  for cmd in get "watch -n 1" status; do
    # shellcheck disable=SC2086
    if out=$(runuser -u bob -- timeout 30 gfimuctl $cmd 2>&1); then
      fail "bob (not in gfimu) was served by gfimuctl $cmd: ${out:0:200}"; return 1
    fi
    grep -q -i 'permission denied' <<< "$out" || { fail "bob: gfimuctl $cmd refused without EACCES: $out"; return 1; }
  done
  note "bob: $out"
  DETAIL="alice: get, watch seq $seqs, status; bob refused (EACCES)"
}

# A calibration block (tests/data/sample-unit.yaml) added to the config, systemctl reload:
# STATUS generation +1, source calibration, a new hash; CONFIG the new offsets; same PID.
check_reload() {
  local s pid gen hash src want got
  s=$(status_json) || { fail "gfimuctl status failed"; return 1; }
  gen=$(jfield generation "$s") hash=$(jfield hash "$s") src=$(jfield source "$s")
  [ "$src" = geometry ] || { fail "before reload: calibration source '$src', want geometry"; return 1; }
  pid=$(prop MainPID)
  awk '/^calibration:/ { f = 1; print; next } f && /^[^ #]/ { f = 0 } f' "$P/data/sample-unit.yaml" > "$W/calibration.yaml"
  grep -q '^  offset:' "$W/calibration.yaml" || { fail "no calibration block in sample-unit.yaml"; return 1; }
  cat "$W/replay.yaml" "$W/calibration.yaml" > "$CFG"
  timeout 30 systemctl reload gfimud.service || { fail "systemctl reload: exit status $?"; return 1; }
  reloaded() { s=$(status_json) && [ "$(jfield generation "$s")" = $((gen + 1)) ]; }
  wait_for 30 reloaded || { fail "generation still $(jfield generation "$s") 30 s after the reload: $(grep -o '"calibration":{[^}]*}' <<< "$s")"; return 1; }
  [ "$(jfield source "$s")" = calibration ] || { fail "after reload: source '$(jfield source "$s")'"; return 1; }
  [ "$(jfield hash "$s")" != "$hash" ] || { fail "after reload: hash unchanged ($hash)"; return 1; }
  [ "$(jfield reload_errors "$s")" = 0 ] || { fail "reload_errors $(jfield reload_errors "$s")"; return 1; }
  grep -q '"not_applied":\[\]' <<< "$s" || { fail "not_applied: $(grep -o '"not_applied":[^]]*]' <<< "$s")"; return 1; }
  [ "$(prop MainPID)" = "$pid" ] || { fail "MainPID changed from $pid to $(prop MainPID): restarted, not reloaded"; return 1; }
  # CONFIG shows sensor S1's offset as the file has it.
  want=$(sed -n 's/^  offset: *\[\([^,]*\),.*/\1/p' "$W/calibration.yaml")
  got=$(timeout 20 gfimuctl config | grep -o '"offset":[^,}]*' | sed -n '1s/^[^:]*://p')
  awk -v a="$want" -v b="$got" 'BEGIN { d = a - b; if (d < 0) d = -d; exit !(b != "" && d <= 1e-12 * (1 + (a < 0 ? -a : a))) }' ||
    { fail "CONFIG offset of S1 '$got', the file has $want"; return 1; }
  DETAIL="generation $gen -> $((gen + 1)), hash $hash -> $(jfield hash "$s"), S1 offset $got, MainPID $pid kept"
}

# SIGSTOP: no WATCHDOG=1 for WatchdogSec=5s, systemd aborts and restarts it.
check_watchdog() {
  local pid n0 c t0 t1 newpid
  pid=$(prop MainPID) n0=$(prop NRestarts) c=$(cursor)
  [ "$pid" -gt 0 ] || { fail "no MainPID"; return 1; }
  t0=$(date +%s.%N)
  kill -STOP "$pid"
  restarted() { newpid=$(prop MainPID); [ "$newpid" != "$pid" ] && [ "$newpid" != 0 ] && [ "$(prop NRestarts)" -gt "$n0" ] && is_active; }
  wait_for 60 restarted || { fail "60 s after SIGSTOP: MainPID $(prop MainPID), NRestarts $(prop NRestarts), $(prop ActiveState)/$(prop SubState)"; return 1; }
  t1=$(date +%s.%N)
  # systemd's verdict on the stopped process, as journalctl -u gfimud shows it
  grep -q "Failed with result 'watchdog'" <<< "$(journal_since "$c")" ||
    { fail "no \"Failed with result 'watchdog'\" in the journal"; journal_since "$c" | tail -n 20; return 1; }
  DETAIL="MainPID $pid -> $newpid, NRestarts $n0 -> $(prop NRestarts), $(awk "BEGIN { printf \"%.1f\", $t1 - $t0 }") s"
}

# The hardening in force: seccomp, no new privileges, no capabilities; socket.group makes
# gfimud chown its socket, which works outside the unit (control: the socket gets group
# spi) and is refused with EPERM under it (@privileged is filtered), visible in the journal.
check_syscall_filter() {
  local pid st c ctl dpid grp
  pid=$(prop MainPID)
  st=$(grep -E '^(Seccomp|NoNewPrivs|CapEff|CapBnd):' "/proc/$pid/status" | tr -s '\t ' ' ' | tr '\n' ' ')
  grep -q 'Seccomp: 2' <<< "$st" && grep -q 'NoNewPrivs: 1' <<< "$st" &&
    grep -q 'CapEff: 0000000000000000' <<< "$st" && grep -q 'CapBnd: 0000000000000000' <<< "$st" ||
    { fail "gfimud $pid: $st"; return 1; }
  # control: the same chown outside the unit, as gfimu (a member of spi)
  ctl=$W/ctl
  mkdir -p "$ctl" && chown gfimu:gfimu "$ctl"
  sed -e "s#^  path: /run/gfimu/gfimu.sock#  path: $ctl/g.sock#" -e 's/^  group: ""/  group: spi/' "$W/replay.yaml" > "$W/ctl.yaml"
  grep -q '^  group: spi' "$W/ctl.yaml" || { fail "could not set socket.group"; return 1; }
  runuser -u gfimu -- gfimud --config "$W/ctl.yaml" > "$W/ctl.log" 2>&1 &
  dpid=$!
  wait_for 30 test -S "$ctl/g.sock"
  grp=$(stat -c %G "$ctl/g.sock" 2>&1)
  kill -TERM "$dpid" 2>/dev/null
  wait "$dpid"
  [ "$grp" = spi ] || { fail "control outside the unit: socket group '$grp', want spi"; cat "$W/ctl.log"; return 1; }
  # under the unit, without socket activation
  c=$(cursor)
  systemctl stop gfimud.service gfimud.socket
  systemctl mask --runtime gfimud.socket > /dev/null 2>&1
  sed 's/^  group: ""/  group: spi/' "$W/replay.yaml" > "$CFG"
  systemctl start --no-block gfimud.service
  refused() { grep -q "chown.*Operation not permitted" <<< "$(journal_since "$c")"; }
  wait_for 30 refused
  local ok=$?
  local line
  line=$(grep -m1 'chown' <<< "$(journal_since "$c")")
  systemctl stop gfimud.service
  systemctl unmask --runtime gfimud.socket > /dev/null 2>&1
  cp "$W/replay.yaml" "$CFG"
  timeout 60 systemctl start gfimud.socket gfimud.service || { fail "restart with the replay config failed"; return 1; }
  [ $ok -eq 0 ] || { fail "no EPERM chown in the journal: $(journal_since "$c" | tail -n 5 | tr '\n' '|')"; return 1; }
  DETAIL="$st; outside the unit the socket got group spi; under it: $line"
}

# The SPI backend under the shipped unit on the kernel tier's emulated ADXL355 (spidev)
# with data-ready edges on gpio-sim, as alice; the watched states equal gfimu-replay's rows
# of the daemon's recording.
check_spi() {
  [ "$MODULES_OK" = 1 ] || { fail "not run: no SPI modules for $ARCH"; return 1; }
  local m gs chip devname bus c n cs dev g toggler rows
  modprobe configfs 2>/dev/null
  mountpoint -q /sys/kernel/config || mount -t configfs configfs /sys/kernel/config
  for m in gpio-sim gfimu_spi_adxl355; do
    insmod "$P/modules/$m.ko" || { fail "insmod $m.ko failed"; return 1; }
  done
  gs=/sys/kernel/config/gpio-sim/gfimu
  mkdir -p "$gs/bank0" && echo 32 > "$gs/bank0/num_lines" && echo gfimu-sim > "$gs/bank0/label" &&
    echo 1 > "$gs/live" || { fail "gpio-sim configfs setup failed"; return 1; }
  chip=$(cat "$gs/bank0/chip_name") devname=$(cat "$gs/dev_name")
  bus=
  for c in /sys/class/spi_master/spi*; do
    [ "$(basename "$(readlink -f "$c/device")")" = gfimu_spi_adxl355 ] && bus=${c##*/spi}
  done
  [ -n "$bus" ] || { fail "no gfimu_spi_adxl355 SPI controller"; return 1; }
  udevadm settle -t 30
  for cs in 0 1 2 3; do
    dev=/dev/spidev$bus.$cs
    wait_for 10 test -c "$dev" || { fail "no $dev"; return 1; }
    g=$(stat -c %G "$dev")
    if [ "$g" != spi ]; then
      # What udevd said when it read the rules (e.g. a group unknown then), and whether a
      # reload with the groups present fixes it.
      local said
      said=$(journalctl -b -q --no-pager -o cat -u systemd-udevd.service | grep -F 60-gfimu.rules | tr '\n' '|')
      udevadm control --reload
      udevadm trigger --action=add --subsystem-match=spidev --subsystem-match=gpio
      udevadm settle -t 30
      fail "$dev group '$g', want spi (60-gfimu.rules; udevd: ${said:-nothing}; after udevadm control --reload and trigger: $(stat -c %G "$dev"))"
      return 1
    fi
  done
  g=$(stat -c %G "/dev/$chip")
  [ "$g" = gpio ] || { fail "/dev/$chip group '$g', want gpio (60-gfimu.rules)"; return 1; }
  local ex=/etc/gfimu/spi-4x-adxl355.yaml
  [ -f "$ex" ] || ex=$P/config/spi-4x-adxl355.yaml
  rm -f /var/lib/gfimu/spi-rec.csv
  sed -e "s#chip: /dev/gpiochip0#chip: /dev/$chip#" -e "s#/dev/spidev0\.#/dev/spidev$bus.#" \
    -e 's/^  group: gfimu$//' -e 's/rate: 1000 /rate: 250 /' "$ex" > "$W/spi.yaml"
  printf 'recording:\n  path: /var/lib/gfimu/spi-rec.csv\n' >> "$W/spi.yaml"
  cp "$W/spi.yaml" "$CFG"
  local pull=/sys/devices/platform/$devname/$chip/sim_gpio17/pull
  [ -w "$pull" ] || { fail "no gpio-sim line 17 ($pull)"; return 1; }
  ( while :; do echo pull-up > "$pull"; echo pull-down > "$pull"; sleep 0.004; done ) &
  toggler=$!
  local ok=1 s
  if timeout 60 systemctl restart gfimud.service && is_active; then
    if as_alice watch -n 200 --csv > "$W/spi-watch.csv"; then
      s=$(status_json)
      ok=0
    else
      REASON="alice: gfimuctl watch -n 200 --csv failed"
    fi
  else
    REASON="systemctl restart with the SPI config: $(prop ActiveState)/$(prop SubState)"
  fi
  systemctl stop gfimud.service
  kill "$toggler"
  wait "$toggler" 2>/dev/null
  cp "$W/replay.yaml" "$CFG"
  timeout 60 systemctl start gfimud.service || note "restart with the replay config failed"
  [ $ok -eq 0 ] || { journalctl -u gfimud -n 15 --no-pager; fail "$REASON"; return 1; }
  [ "$(jfield backend "$s")" = spi:adxl355 ] || { fail "STATUS backend '$(jfield backend "$s")'"; return 1; }
  local counters
  counters=$(grep -o '"backend_counters":{[^}]*}' <<< "$s")
  [ "$(jfield epochs "$counters")" -gt 0 ] || { fail "no epochs: $counters"; return 1; }
  [ "$(jfield bus_errors "$counters")" = 0 ] || { fail "bus errors: $counters"; return 1; }
  # A host too busy to run the toggling loop for backend.timeout shows here; not a fault.
  [ "$(jfield drdy_timeouts "$counters")" = 0 ] || note "data-ready timeouts: $counters"
  rows=$(($(wc -l < "$W/spi-watch.csv") - 1))
  [ "$rows" = 200 ] || { fail "watched $rows states, want 200"; return 1; }
  [ -s /var/lib/gfimu/spi-rec.csv ] || { fail "no recording at /var/lib/gfimu/spi-rec.csv"; return 1; }
  command -v gfimu-replay > /dev/null || { fail "gfimu-replay is not installed by the packages"; return 1; }
  gfimu-replay --quiet --config "$W/spi.yaml" --input /var/lib/gfimu/spi-rec.csv --output "$W/spi-est.csv" ||
    { fail "gfimu-replay of the recording failed"; return 1; }
  # watch columns t,seq,a..dw; replay columns t,a..dw: the same t, the same 9 values.
  local cmp
  cmp=$(awk -F, 'NR == FNR { if (FNR > 1) est[$1] = $0; next }
    FNR == 1 { next }
    { n++; if (!($1 in est)) { missing++; next }
      split(est[$1], e, ",")
      for (i = 2; i <= 10; i++) { d = $(i + 1) - e[i]; if (d < 0) d = -d; s = (e[i] < 0 ? -e[i] : e[i]); if (d > 1e-9 * (1 + s)) bad++ }
      matched++ }
    END { printf "%d watched, %d matched, %d missing, %d values differ", n, matched, missing, bad
          exit !(n == 200 && matched == 200 && bad == 0) }' "$W/spi-est.csv" "$W/spi-watch.csv")
  [ $? -eq 0 ] || { fail "watched states and gfimu-replay of the recording disagree: $cmp"; return 1; }
  DETAIL="/dev/spidev$bus.0-3 (group spi), /dev/$chip line 17 (group gpio); $cmp; $counters"
}

# gfimud's own lines (not only systemd's about the unit) in journalctl -u gfimud.
check_journal() {
  local all own want
  all=$(journalctl -q --no-pager -o cat -u gfimud.service)
  own=$(journalctl -q --no-pager -o cat _SYSTEMD_UNIT=gfimud.service _COMM=gfimud)
  [ -n "$own" ] || { fail "no journal entries from the gfimud process"; return 1; }
  for want in 'socket: /run/gfimu/gfimu.sock (systemd socket activation)' 'backend delivering; ready' \
              'SIGHUP: calibration reloaded'; do
    grep -q -F "$want" <<< "$all" || { fail "journalctl -u gfimud lacks '$want'"; return 1; }
    grep -q -F "$want" <<< "$own" || { fail "'$want' is not from the gfimud process"; return 1; }
  done
  DETAIL="$(wc -l <<< "$own") lines from gfimud, e.g. '$(grep -m1 -F 'calibration:' <<< "$own")'"
}

# gfimu-web.service (gfimu-tools) under systemd: a transient user in the gfimu group,
# loopback only; its page and one state of its event stream over HTTP.
check_web() {
  timeout 60 systemctl start gfimu-web.service || { fail "systemctl start gfimu-web: exit status $?"; journalctl -u gfimu-web -n 20 --no-pager; return 1; }
  page() {
    python3 - <<'PY'
import sys, time, urllib.request
for _ in range(100):
    try:
        html = urllib.request.urlopen("http://127.0.0.1:8080/", timeout=5).read().decode()
        break
    except OSError:
        time.sleep(0.2)
else:
    sys.exit("no page on 127.0.0.1:8080")
if "<canvas" not in html:
    sys.exit("the page has no canvas")
with urllib.request.urlopen("http://127.0.0.1:8080/events", timeout=20) as r:
    for line in r:
        if line.startswith(b"event: state"):
            data = r.readline().decode()
            if '"w":' in data:
                print("page %d bytes, state %s" % (len(html), data[6:80].strip()))
                sys.exit(0)
sys.exit("no state event")
PY
  }
  local out
  out=$(page 2>&1) || { fail "$out"; journalctl -u gfimu-web -n 20 --no-pager; return 1; }
  local uid
  uid=$(ps -o uid= -p "$(systemctl show -p MainPID --value gfimu-web.service)" | tr -d ' ')
  [ -n "$uid" ] && [ "$uid" != 0 ] || { fail "gfimu-web runs as uid '$uid'"; return 1; }
  timeout 60 systemctl stop gfimu-web.service
  DETAIL="uid $uid (DynamicUser), $out"
}

# gfimu-mqtt.service (gfimu-mqtt) under systemd, publishing to the image's mosquitto on
# localhost with the shipped config's mqtt: section (unit: the host name).
check_mqtt() {
  systemctl start mosquitto.service || { fail "mosquitto does not start"; return 1; }
  local unit topic msg st
  unit=$(hostname)
  topic="gfimu/$unit"
  timeout 60 systemctl start gfimu-mqtt.service || { fail "systemctl start gfimu-mqtt: exit status $?"; journalctl -u gfimu-mqtt -n 20 --no-pager; return 1; }
  msg=$(timeout 30 mosquitto_sub -h localhost -t "$topic/state" -C 1 -W 25 2>&1) ||
    { journalctl -u gfimu-mqtt -n 20 --no-pager; fail "no message on $topic/state: $msg"; return 1; }
  grep -q '"class":"STATE"' <<< "$msg" || { fail "$topic/state: $msg"; return 1; }
  st=$(timeout 30 mosquitto_sub -h localhost -t "$topic/status" -C 1 -W 25 2>&1) || { fail "no retained status: $st"; return 1; }
  grep -q '"class":"STATUS"' <<< "$st" || { fail "$topic/status: ${st:0:200}"; return 1; }
  timeout 60 systemctl stop gfimu-mqtt.service
  st=$(timeout 30 mosquitto_sub -h localhost -t "$topic/status" -C 1 -W 25 2>&1)
  [ "$st" = offline ] || { fail "after stop, $topic/status is '${st:0:200}'"; return 1; }
  DETAIL="$topic/state ${msg:0:60}..., status retained, offline after stop"
}

# SIGTERM from systemctl stop: exit status 0, result success.
check_stop() {
  is_active || { fail "not running before stop: $(prop ActiveState)/$(prop SubState)"; return 1; }
  timeout 60 systemctl stop gfimud.service || { fail "systemctl stop: exit status $?"; return 1; }
  [ "$(prop Result)" = success ] && [ "$(prop ExecMainStatus)" = 0 ] ||
    { fail "after stop: Result $(prop Result), ExecMainStatus $(prop ExecMainStatus)"; return 1; }
  DETAIL="Result success, ExecMainStatus 0"
}

run_check install check_install
run_check start-notify check_start_notify
run_check group-access check_group_access
run_check reload check_reload
run_check watchdog check_watchdog
run_check syscall-filter check_syscall_filter
if [ "$MODULES_OK" = 1 ]; then
  run_check spi-adxl355 check_spi
else
  echo "SYSTEST-NOTE spi-adxl355 LEFT OUT on $ARCH: no out-of-tree SPI/gpio-sim modules for this kernel"
fi
run_check journal check_journal
run_check web check_web
run_check mqtt check_mqtt
run_check stop check_stop

journalctl -b --no-pager -o short-monotonic -u gfimud.service | tail -n 80 | sed 's/^/SJOURNAL /'
echo "SYSTEST-DONE $ncheck ($npass passed, $nfail failed)"
