#!/usr/bin/env bash
# Latency benchmark of gfimud: sample-to-client latency (p50, p99, max) at 1 kHz replay
# (speed 1.0, real time) with 16 full-rate watchers, CPU time per sample and the
# daemon's RSS. Latency is CLOCK_MONOTONIC at the client's recv() minus the STATE's
# rx_mono (when the backend delivered the sample), same host; the client is Python, so
# its own parsing time is part of the figure. "published in the daemon" is pub_mono -
# rx_mono: queue hand-over plus the UKF step.
#   usage: scripts/bench-daemon.sh [BUILD_DIR] [SECONDS] [WATCHERS]
# Needs python3 (standard library only). Leaves nothing behind.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BUILD=${1:-$ROOT/build-daemon}
SECS=${2:-10}
WATCHERS=${3:-16}
W=$(mktemp -d)
DPID=
trap '[ -n "$DPID" ] && kill $DPID 2>/dev/null; wait 2>/dev/null; rm -rf "$W"' EXIT

"$BUILD/src/gfimu-sim" --config "$ROOT/config/paper-unit.yaml" --out "$W/b" --motion table \
  --seconds $((SECS + 10)) --rate 1000 >/dev/null
cp "$ROOT/config/paper-unit.yaml" "$W/b.yaml"
printf 'backend:\n  type: replay\n  file: %s\n  speed: 1.0\nsocket:\n  path: %s\nlog_level: warn\n' \
  "$W/b.csv" "$W/b.sock" >> "$W/b.yaml"
"$BUILD/src/daemon/gfimud" --config "$W/b.yaml" & DPID=$!
for _ in $(seq 100); do [ -S "$W/b.sock" ] && break; sleep 0.05; done

python3 - "$W/b.sock" "$DPID" "$SECS" "$WATCHERS" <<'PY'
import json, os, selectors, socket, sys, time
path, pid, secs, nwatch = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
tick = os.sysconf("SC_CLK_TCK")

def cpu():  # utime + stime of the daemon, s
    f = open("/proc/%d/stat" % pid).read().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / tick

def rss_kib():
    for l in open("/proc/%d/status" % pid):
        if l.startswith("VmRSS:"):
            return int(l.split()[1])

def status():
    s = socket.socket(socket.AF_UNIX); s.connect(path); f = s.makefile()
    f.readline(); s.sendall(b'{"class":"STATUS"}\n')
    while True:
        m = json.loads(f.readline())
        if m["class"] == "STATUS":
            s.close(); return m

sel = selectors.DefaultSelector()
bufs = {}
for _ in range(nwatch):
    s = socket.socket(socket.AF_UNIX); s.connect(path); s.setblocking(False)
    s.sendall(b'{"class":"WATCH","enable":true}\n')
    sel.register(s, selectors.EVENT_READ); bufs[s] = b""
lat = []; inner = []; seqs = {}
def pump(end):
  while time.monotonic() < end:
    for key, _ in sel.select(0.1):
        s = key.fileobj
        data = s.recv(1 << 20)
        now = time.monotonic()
        bufs[s] += data
        *lines, bufs[s] = bufs[s].split(b"\n")
        for l in lines:
            m = json.loads(l)
            if m["class"] == "STATE":
                lat.append(now - m["rx_mono"])
                inner.append(m["pub_mono"] - m["rx_mono"])
                seqs.setdefault(id(s), []).append(m["seq"])
pump(time.monotonic() + 1.0)  # warm-up: filter settled, watchers streaming
lat.clear(); inner.clear(); seqs.clear()
st0, c0, w0 = status(), cpu(), time.monotonic()
pump(w0 + secs)
st1, c1, w1 = status(), cpu(), time.monotonic()
samples = st1["samples"] - st0["samples"]
lat.sort(); inner.sort()
q = lambda p, v=lat: v[min(len(v) - 1, int(p * len(v)))] * 1e6
missing = sum((v[-1] - v[0] + 1) - len(v) for v in seqs.values())
print("gfimud benchmark: 1 kHz replay (speed 1.0), %d full-rate watchers, %.0f s, %d CPUs" % (nwatch, secs, os.cpu_count()))
print("| metric | value |")
print("|---|---|")
print("| samples processed | %d (%.0f /s) |" % (samples, samples / (w1 - w0)))
print("| STATE messages received | %d (missing in sequence: %d) |" % (len(lat), missing))
print("| latency sample -> client p50 | %.0f us |" % q(0.50))
print("| latency sample -> client p99 | %.0f us |" % q(0.99))
print("| latency sample -> client max | %.0f us |" % (lat[-1] * 1e6))
print("| sample -> published in the daemon p50 / p99 | %.0f / %.0f us |" % (q(0.5, inner), q(0.99, inner)))
print("| daemon CPU per sample (all threads, %d watchers) | %.1f us |" % (nwatch, (c1 - c0) / samples * 1e6))
print("| daemon CPU load | %.1f %% of one core |" % ((c1 - c0) / (w1 - w0) * 100))
print("| daemon RSS | %.1f MiB |" % (rss_kib() / 1024))
print("| dropped / skipped / overflowed | %d / %d / %d |" % (st1["dropped"], st1["client_stats"]["states_skipped"], st1["client_stats"]["overflowed"]))
PY
kill -TERM $DPID; wait $DPID; DPID=
