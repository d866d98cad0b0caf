#!/usr/bin/env bash
# The performance benchmarks, one table each, and the targets they are held to:
#   1. gfimu-bench (Google Benchmark): BM_UkfStep and BM_UkfStepGfimu against
#      BM_UkfStepBaseline (the straightforward UKF) in the same run, BM_UkfStepN for
#      N = 12/15/24/48, BM_UkfStepDelays (the Estimator step with every sensor delay 0,
#      and with skewed sensors aligned), BM_Calibrate, BM_LogParse; medians of REPS
#      repetitions.
#   2. gfimu-replay as a whole process over a 10-minute 1 kHz 12-sensor log, against
#      cat (reading the file) and dd (writing a file of the output's size with fsync), and
#      with its output on tmpfs (no disk).
#   3. The floor under socket delivery (BM_FormatState, BM_SocketFanout: the system calls
#      of handing one STATE to 1, 4, 16 socket watchers on one thread), then
#      gfimud at 1 kHz replay (speed 1.0, real time) with W full-rate C++ watchers
#      (gfimu-latency): sample -> client latency p50/p99 from the STATE's rx_mono,
#      estimation-thread CPU (/proc/PID/task/TID of "gfimu-estimate"), RSS, and the
#      daemon's STATUS counters (samples dropped, states skipped, clients overflowed).
#      Once with socket watchers (WATCH) and once with shared-memory watchers (SHM);
#      BENCH_WATCH="socket" or "shm" picks one. The shm watchers share the client
#      thread's one wake-up; BENCH_SHM_WAKE=2 gives each its own (gfimu-latency --shm 2).
# The last table holds each figure against its target (docs/performance.md):
#   BM_UkfStepBaseline / BM_UkfStep >= 4x, BM_UkfStepBaseline / BM_UkfStepGfimu >= 3x,
#   BM_UkfStepDelays/1 / BM_UkfStepDelays/0 <= 1.10, BM_Calibrate <= 5 ms; socket watchers' p99 <= 2x BM_SocketFanout/W of the same run
#   (the system calls alone; W = 1, 4 or 16), shared-memory watchers' p99 <= 100 us.
#   Exit status 0 whatever the verdicts: wall-clock figures on a shared machine are noisy.
#   usage: scripts/bench.sh [BUILD_DIR] [SECONDS] [WATCHERS] [REPS]
#          (defaults: build-perf 10 16 5; BUILD_DIR is a Release build of everything)
#   BENCH_PARTS="ukf replay daemon" selects the parts. BENCH_RT=P runs gfimud with
#   realtime.priority P (SCHED_FIFO estimation thread); BENCH_CLIENT_RT=P runs the
#   client under chrt -f P. BENCH_CPUS lists the daemon placements to measure, each a
#   table: "any" (no pinning) or a CPU number N (realtime.cpu: N, the sample path on
#   CPU N; docs/performance.md "CPU placement"). Default: "any" and the last CPU.
#   BENCH_CLIENT_CPU=N runs the client under taskset -c N; by default it runs on the
#   daemon's CPU when the daemon is pinned, and anywhere when it is not (BENCH_CLIENT_CPU=any).
#   Leaves nothing behind.
# The figures are wall-clock on whatever else the machine is doing: repeat on a quiet one.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BUILD=$(cd "${1:-$ROOT/build-perf}" && pwd)
SECS=${2:-10}
WATCHERS=${3:-16}
REPS=${4:-5}
PARTS=${BENCH_PARTS:-ukf replay daemon}
W=$(mktemp -d)
DPID=
trap '[ -n "$DPID" ] && kill $DPID 2>/dev/null; wait 2>/dev/null; rm -rf "$W"' EXIT
has() { [[ " $PARTS " == *" $1 "* ]]; }
# A built program by name, wherever its CMake folder puts it under BUILD (the newest, should
# an older build have left a copy elsewhere).
bin() {
  local f
  f=$(find "$BUILD" -name "$1" -type f -perm -u+x -printf '%T@ %p\n' | sort -nr | head -1 | cut -d' ' -f2-)
  [ -n "$f" ] || { echo "bench.sh: $1 not found under $BUILD (build it first)" >&2; exit 1; }
  echo "$f"
}
# The verdicts, printed as the last table: one "| target | measured | PASS/FAIL |" row each.
export BENCH_TARGETS="$W/targets"
: > "$BENCH_TARGETS"
verdict() {  # LABEL MEASURED OK(0 or 1)
  echo "| $1 | $2 | $([ "$3" = 1 ] && echo PASS || echo FAIL) |" >> "$BENCH_TARGETS"
}

# The programs each part runs (an assignment, so that set -e stops on a missing one).
if has ukf || has daemon; then BENCH=$(bin gfimu-bench); fi
if has replay || has daemon; then SIM=$(bin gfimu-sim); fi
if has replay; then REPLAY=$(bin gfimu-replay); fi
if has daemon; then GFIMUD=$(bin gfimud) GFIMUCTL=$(bin gfimuctl) LATENCY=$(bin gfimu-latency); fi

echo "machine: $(nproc) CPUs, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'), load $(cut -d' ' -f1-3 /proc/loadavg)"

# The medians of REPS repetitions of the gfimu-bench benchmarks matching $1, printed by
# the Python code $2, which finds them in `rows` (name -> Google Benchmark's JSON record),
# has us(row) for a row's median in microseconds, goal(label, measured, ok) for a row of
# the targets table, and the further arguments of bench_table in sys.argv[1:].
bench_table() {
  "$BENCH" --benchmark_filter="$1" \
    --benchmark_repetitions="$REPS" --benchmark_report_aggregates_only=true --benchmark_format=json 2>/dev/null |
    python3 -c 'import json, os, sys
runs = json.load(sys.stdin)["benchmarks"]
# With REPS 1 Google Benchmark reports the one run and no aggregates.
rows = {b["run_name"]: b for b in runs if b.get("aggregate_name", "median") == "median"}
def us(r):
    return r["real_time"] * {"ns": 1e-3, "us": 1.0, "ms": 1e3, "s": 1e6}[r["time_unit"]]
def goal(label, measured, ok):
    with open(os.environ["BENCH_TARGETS"], "a") as f:
        f.write("| %s | %s | %s |\n" % (label, measured, "PASS" if ok else "FAIL"))
'"$2" "${@:3}"
}

if has ukf; then
  echo
  echo "## gfimu-bench (median of $REPS repetitions)"
  bench_table 'BM_UkfStep|BM_Calibrate|BM_LogParse' '
base = us(rows["BM_UkfStepBaseline"])
print("| benchmark | median | vs straightforward UKF |")
print("|---|---|---|")
for name, r in rows.items():
    t, u = r["real_time"], r["time_unit"]
    ratio = "%.2fx faster" % (base / us(r)) if name.startswith("BM_UkfStep") and name != "BM_UkfStepBaseline" else ""
    extra = " (%.2f M rows/s)" % (r["items_per_second"] / 1e6) if "items_per_second" in r else ""
    print("| %s | %.3g %s%s | %s |" % (name, t, u, extra, ratio))
for name, need in (("BM_UkfStep", 4.0), ("BM_UkfStepGfimu", 3.0)):
    x = base / us(rows[name])
    goal("BM_UkfStepBaseline / %s >= %gx" % (name, need), "%.2fx" % x, x >= need)
x = us(rows["BM_UkfStepDelays/1"]) / us(rows["BM_UkfStepDelays/0"])
print()
print("Estimator step with skewed sensors aligned (BM_UkfStepDelays/1) / with every delay 0 (/0): %.3fx" % x)
goal("BM_UkfStepDelays/1 / BM_UkfStepDelays/0 <= 1.10", "%.3fx" % x, x <= 1.10)
ms = us(rows["BM_Calibrate"]) / 1e3
goal("BM_Calibrate <= 5 ms", "%.2f ms" % ms, ms <= 5.0)
'
fi

if has replay; then
  echo
  echo "## gfimu-replay, 10 min at 1 kHz, 12 sensors (median of $REPS runs)"
  "$SIM" --config "$ROOT/config/paper-unit.yaml" --out "$W/ten" --motion table \
    --seconds 600 --rate 1000 >/dev/null 2>&1
  python3 - "$REPLAY" "$ROOT" "$W" "$REPS" <<'PY'
import os, re, statistics, subprocess, sys, time
replay_bin, root, w, reps = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
log = w + "/ten.csv"
def wall(cmd):
    t0 = time.monotonic(); r = subprocess.run(cmd, capture_output=True, text=True, check=True)
    return time.monotonic() - t0, r.stderr
cat = statistics.median(wall(["sh", "-c", "cat %s > /dev/null" % log])[0] for _ in range(reps))
def replay(config, out):
    """Median wall time and CPU per sample (parse + format, estimation) of REPS runs."""
    runs = []
    for _ in range(reps):
        # A new output each run: replacing an existing 300 MB file adds the filesystem's
        # freeing of its blocks (about 0.1 s here) to the rename, which is not the replay's work.
        if os.path.exists(out):
            os.remove(out)
        runs.append(wall([replay_bin, "--config", config, "--input", log, "--output", out]))
    cpu = [re.search(r"CPU ([\d.]+) s parse \+ format, ([\d.]+) s estimation", r[1]).groups() for r in runs]
    return (statistics.median(r[0] for r in runs), statistics.median(float(c[0]) for c in cpu),
            statistics.median(float(c[1]) for c in cpu))
n = 600000
unit = root + "/config/paper-unit.yaml"
t, io, est = replay(unit, w + "/est.csv")
out_mb = os.path.getsize(w + "/est.csv") / 1e6
# The floor of the output side: writing a file of the output's size to the same file
# system with fsync (dd), and the replay with its output on tmpfs, where nothing goes to disk.
def dd():
    if os.path.exists(w + "/copy"):
        os.remove(w + "/copy")
    return wall(["dd", "if=" + w + "/est.csv", "of=" + w + "/copy", "bs=1M", "conv=fsync"])[0]
write = statistics.median(dd() for _ in range(reps))
os.remove(w + "/copy")
tmpfs = None
if os.path.isdir("/dev/shm") and os.statvfs("/dev/shm").f_bavail * os.statvfs("/dev/shm").f_frsize > 3 * out_mb * 1e6:
    shm = "/dev/shm/gfimu-bench-%d.csv" % os.getpid()
    tmpfs = replay(unit, shm)[0]
    os.remove(shm)
# The paper's 9-state filter (filter.model: paper), whose step costs less than the default's.
with open(unit) as f, open(w + "/paper.yaml", "w") as g:
    g.write(f.read() + "filter:\n  model: paper\n")
tp, iop, estp = replay(w + "/paper.yaml", w + "/est.csv")
print("| step | wall | samples/s |")
print("|---|---|---|")
print("| cat log > /dev/null (%.0f MB, page cache) | %.3f s | %.2f M |" % (os.path.getsize(log) / 1e6, cat, n / cat / 1e6))
print("| dd of the output (%.0f MB) to the same file system, fsync | %.3f s | %.2f M |" % (out_mb, write, n / write / 1e6))
print("| gfimu-replay, whole process (CSV in, new CSV out, fsync) | %.3f s | %.2f M |" % (t, n / t / 1e6))
print("| of which CPU: parse + format thread | %.3f s | %.2f us/sample |" % (io, io / n * 1e6))
print("| of which CPU: estimation thread | %.3f s | %.2f us/sample |" % (est, est / n * 1e6))
if tmpfs is not None:
    print("| gfimu-replay, output on tmpfs (/dev/shm) | %.3f s | %.2f M |" % (tmpfs, n / tmpfs / 1e6))
print("| gfimu-replay, filter.model: paper (9 states), whole process | %.3f s | %.2f M |" % (tp, n / tp / 1e6))
print("| of which CPU: parse + format / estimation thread | %.2f / %.2f us/sample | |" % (iop / n * 1e6, estp / n * 1e6))
PY
fi

if has daemon; then
  echo
  echo "## The floor under socket delivery: system calls alone, one thread, no wake-up (median of $REPS)"
  bench_table 'BM_FormatState|BM_SocketFanout' '
print("| step | median | per watcher |")
print("|---|---|---|")
for name, r in rows.items():
    t = us(r)
    if name == "BM_FormatState":
        print("| format one STATE line (%d bytes) | %.2f us | |" % (r["bytes"], t))
    else:
        w = int(name.split("/")[1])
        print("| %d x send(), epoll_wait(), %d x recv() | %.1f us | %.2f us |" % (w, w, t, t / w))
# The floor for the watcher count of the gfimud runs below, for their socket target.
floor = rows.get("BM_SocketFanout/" + sys.argv[1])
with open(sys.argv[2], "w") as f:
    f.write("%.1f\n" % us(floor) if floor else "")
' "$WATCHERS" "$W/floor"
  "$SIM" --config "$ROOT/config/paper-unit.yaml" --out "$W/b" --motion table \
    --seconds $((SECS + 10)) --rate 1000 >/dev/null 2>&1
  for place in ${BENCH_CPUS:-any $(($(nproc) - 1))}; do
  for mode in ${BENCH_WATCH:-socket shm}; do
    echo
    echo "## gfimud, 1 kHz replay, $WATCHERS $mode watchers, realtime.cpu ${place/any/-1 (not pinned)}"; echo
    cp "$ROOT/config/paper-unit.yaml" "$W/b.yaml"
    printf 'backend:\n  type: replay\n  file: %s\n  speed: 1.0\nsocket:\n  path: %s\nlog_level: error\nrealtime:\n' \
      "$W/b.csv" "$W/b.sock" >> "$W/b.yaml"
    printf '  priority: %d\n' "${BENCH_RT:-0}" >> "$W/b.yaml"
    [ "$place" = any ] || printf '  cpu: %d\n' "$place" >> "$W/b.yaml"
    rm -f "$W/b.sock"
    "$GFIMUD" --config "$W/b.yaml" & DPID=$!
    for _ in $(seq 100); do [ -S "$W/b.sock" ] && break; sleep 0.05; done
    CLIENT=()
    # The client runs where the sample path runs (a wake-up across CPUs costs 40-60 us in a
    # virtualised guest, docs/performance.md), unless BENCH_CLIENT_CPU says otherwise
    # ("any": wherever the scheduler puts it).
    ccpu=${BENCH_CLIENT_CPU:-$place}
    if [ "$ccpu" != any ]; then CLIENT+=(taskset -c "$ccpu"); fi
    if [ "${BENCH_CLIENT_RT:-0}" -gt 0 ]; then CLIENT+=(chrt -f "$BENCH_CLIENT_RT"); fi
    echo "realtime.priority ${BENCH_RT:-0} (estimation thread)${CLIENT:+, client under ${CLIENT[*]}}"
    "${CLIENT[@]}" "$LATENCY" --socket "$W/b.sock" --pid "$DPID" --watchers "$WATCHERS" \
      --seconds "$SECS" --shm "$([ "$mode" = shm ] && echo "${BENCH_SHM_WAKE:-1}" || echo 0)" | tee "$W/latency"
    "$GFIMUCTL" --socket "$W/b.sock" status | python3 -c 'import json, sys
m = json.load(sys.stdin); c = m["client_stats"]
print("| samples dropped / states skipped / clients overflowed (STATUS) | %d / %d / %d |"
      % (m["dropped"], c["states_skipped"], c["overflowed"]))'
    kill -TERM $DPID; wait $DPID || true; DPID=
    p99=$(awk -F'|' '/latency sample -> client p99/ { print $3 + 0 }' "$W/latency")
    where="$WATCHERS watchers, realtime.cpu ${place/any/-1}"
    if [ "$mode" = shm ]; then
      verdict "shared-memory watchers' p99 <= 100 us ($where)" "$p99 us" \
        "$(awk -v p="$p99" 'BEGIN { print (p <= 100) }')"
    elif [ -s "$W/floor" ]; then
      floor=$(cat "$W/floor")
      verdict "socket watchers' p99 <= 2x BM_SocketFanout/$WATCHERS of this run ($where)" \
        "$p99 us / $floor us = $(awk -v p="$p99" -v f="$floor" 'BEGIN { printf "%.2f", p / f }')x" \
        "$(awk -v p="$p99" -v f="$floor" 'BEGIN { print (p <= 2 * f) }')"
    else
      verdict "socket watchers' p99 against BM_SocketFanout/$WATCHERS ($where)" \
        "$p99 us; no floor for $WATCHERS watchers (BM_SocketFanout has 1, 4, 16)" 0
    fi
  done
  done
fi

if [ -s "$BENCH_TARGETS" ]; then
  echo
  echo "## Targets"
  echo "| target | measured | verdict |"
  echo "|---|---|---|"
  cat "$BENCH_TARGETS"
fi
