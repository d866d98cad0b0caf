#!/usr/bin/env bash
# Soak test (not in CI): gfimud replays a log at full speed (speed 0, loop) until it has
# estimated SAMPLES samples with WATCHERS clients watching; reports the daemon's RSS at the
# start and at the end, the samples the estimator dropped and the clients dropped for not
# reading. Exit status 1 if the RSS grew by more than 1 MiB or anything was dropped.
#   usage: scripts/dev/soak.sh [BUILD] [SAMPLES] [WATCHERS] [WATCH_RATE_HZ]
#          (defaults: build 10000000 32 10; the rate decimates on the log's clock)
set -euo pipefail
cd "$(dirname "$0")/../.."
BUILD=${1:-build}
SAMPLES=${2:-10000000}
WATCHERS=${3:-32}
RATE=${4:-10}
exec python3 - "$BUILD" "$SAMPLES" "$WATCHERS" "$RATE" <<'PY'
import json, os, selectors, socket, subprocess, sys, tempfile, time
build, samples, watchers, rate = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
work = tempfile.mkdtemp(prefix="gfimu-soak-")
sim = os.path.join(build, "src", "gfimu-sim")
gfimud = os.path.join(build, "src", "daemon", "gfimud")
subprocess.run([sim, "--config", "config/paper-unit.yaml", "--out", work + "/soak", "--motion", "table",
                "--seconds", "60", "--rate", "1000", "--seed", "3"], check=True, stdout=subprocess.DEVNULL)
sock = work + "/soak.sock"
cfg = work + "/soak.yaml"
with open(cfg, "w") as f:
    f.write(open("config/paper-unit.yaml").read())
    f.write("backend:\n  type: replay\n  file: %s/soak.csv\n  speed: 0\n  loop: true\n" % work)
    f.write("socket:\n  path: %s\n  max_clients: 128\n" % sock)
log = open(work + "/gfimud.log", "w")
d = subprocess.Popen([gfimud, "--config", cfg, "--log-level", "warn"], stdout=log, stderr=subprocess.STDOUT)
def rss_kib():
    for l in open("/proc/%d/status" % d.pid):
        if l.startswith("VmRSS:"):
            return int(l.split()[1])
def conn():
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.connect(sock)
    return s
def status():
    s = conn()
    s.sendall(b'{"class":"STATUS"}\n')
    buf = b""
    while True:
        buf += s.recv(65536)
        for line in buf.split(b"\n")[:-1]:
            m = json.loads(line)
            if m["class"] == "STATUS":
                s.close()
                return m
for _ in range(200):
    if os.path.exists(sock):
        break
    time.sleep(0.05)
sel = selectors.DefaultSelector()
ws = []
for i in range(watchers):
    s = conn()
    s.sendall(json.dumps({"class": "WATCH", "rate": rate}).encode() + b"\n")
    s.setblocking(False)
    sel.register(s, selectors.EVENT_READ)
    ws.append(s)
received = 0
def pump(seconds):
    global received
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        for key, _ in sel.select(0.1):
            try:
                data = key.fileobj.recv(1 << 20)
            except BlockingIOError:
                continue
            if not data:
                sel.unregister(key.fileobj)
                continue
            received += data.count(b"\n")
t0 = time.monotonic()
# Start figures after a warm-up of a tenth of the run (first pages of the state ring,
# client buffers and malloc arenas touched), so that the end - start difference is growth.
while status()["samples"] < samples // 10:
    pump(0.5)
rss0, st0 = rss_kib(), status()
print("soak: start  samples %d  RSS %.2f MiB" % (st0["samples"], rss0 / 1024), flush=True)
last = time.monotonic()
while True:
    pump(1.0)
    st = status()
    if time.monotonic() - last > 30:
        print("soak: %d samples, RSS %.2f MiB" % (st["samples"], rss_kib() / 1024), flush=True)
        last = time.monotonic()
    if st["samples"] >= samples:
        break
rss1, st1 = rss_kib(), status()
wall = time.monotonic() - t0
d.terminate()
d.wait(10)
cs = st1["client_stats"]
print("soak: end    samples %d  RSS %.2f MiB (growth %+d KiB)" % (st1["samples"], rss1 / 1024, rss1 - rss0))
print("soak: %.0f s wall, %.0f samples/s; estimator dropped %d; clients %d, overflowed (not reading) %d, "
      "messages dropped %d, states skipped %d; watcher lines received %d"
      % (wall, st1["samples"] / wall, st1["dropped"], st1["clients"], cs["overflowed"], cs["messages_dropped"],
         cs["states_skipped"], received))
ok = rss1 - rss0 <= 1024 and st1["dropped"] == 0 and cs["overflowed"] == 0
print("soak: %s" % ("PASS" if ok else "FAIL"))
sys.exit(0 if ok else 1)
PY
