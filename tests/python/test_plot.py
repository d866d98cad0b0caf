#!/usr/bin/env python3
"""ctest python.plot: gfimu-plot from an estimate CSV and live from a real gfimud.

usage: test_plot.py --bin DIR --tools DIR --plan UNIT.yaml --log LOG.csv --plot PROGRAM
                    --release VERSION

gfimu-replay turns LOG into an estimate CSV; gfimu-plot renders it with --image and
--dump-axes, and the PNG (a valid one of the size asked, written by rename: no temporary
file left) and what its axes hold are checked against the CSV: every row plotted, the
series' extremes equal to the CSV's (w and dw in degrees), within the panels' y-limits,
the x-limits the CSV's t, the flagged rows counted per span. Then gfimud replays LOG and
gfimu-plot --socket renders after N states. The errors name the file or socket and
exit 1 (2 for usage). matplotlib missing is a failure: scripts/setup-deps.sh installs
python3-matplotlib.
"""

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                "..", "daemon"))
import e2e  # noqa: E402  (the daemon tests' start-up code)
from e2e import Fail, check  # noqa: E402
from pngcheck import read_png  # noqa: E402

T0 = time.monotonic()
DEG = 180.0 / math.pi
# gfimu-plot's spans and their flag bits (python/gfimu/plot.py SPANS).
SPANS = {"initialising": 1, "low rate (sign ambiguous)": 128, "sensor fault": 32,
         "diverged / reset": 64 | 2, "invalid / time fault / stale": 16 | 8 | 512}


def step(text):
    print("python.plot: %5.1f s: %s" % (time.monotonic() - T0, text), flush=True)


def close(a, b, tol=1e-9):
    return abs(a - b) <= tol * max(1.0, abs(a), abs(b))


def plot(args, *argv):
    return subprocess.run([args.python, args.plot] + list(argv), stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True, timeout=120)


def check_png(path, size):
    with open(path, "rb") as f:
        w, h, _, _ = read_png(f.read())
    check((w, h) == size, "%s is %dx%d, want %dx%d" % (path, w, h, size[0], size[1]))
    folder = os.path.dirname(path)
    left = [n for n in os.listdir(folder) if n.endswith(".tmp")]
    check(not left, "temporary files left beside %s: %s" % (path, left))


def panel(dump, name):
    return next(p for p in dump["panels"] if p["name"] == name)


def check_axes(dump, cols, rows, what):
    """The dumped axes carry cols (CSV columns, SI): n rows a series, extremes."""
    check(dump["rows"] == rows, "%s: %d rows plotted, want %d" % (what, dump["rows"], rows))
    for name, scale in (("w", DEG), ("dw", DEG), ("a", 1.0), ("sign", 1.0)):
        p = panel(dump, name)
        lo, hi = sorted(p["ylim"])
        for c in "xyz":
            col = cols[("p_sign_w" + c) if name == "sign" else name + c]
            s = p["series"][c]
            check(s["n"] == rows, "%s: panel %s %s has %d points, want %d" % (what, name, c, s["n"], rows))
            want = (min(col) * scale, max(col) * scale)
            check(close(s["min"], want[0]) and close(s["max"], want[1]),
                  "%s: panel %s %s spans %r..%r, the data %r..%r" % (what, name, c, s["min"], s["max"], *want))
            check(lo <= want[0] and want[1] <= hi,
                  "%s: panel %s y-limits %r do not hold %s's %r..%r" % (what, name, p["ylim"], c, *want))
    for name in ("w", "dw"):
        check("\u00b0/s" in panel(dump, name)["ylabel"], "panel %s: label %r not in degrees" % (
            name, panel(dump, name)["ylabel"]))
    check("m/s" in panel(dump, "a")["ylabel"], "panel a: label %r" % panel(dump, "a")["ylabel"])
    xlim = panel(dump, "w")["xlim"]
    check(close(xlim[0], cols["t"][0]) and close(xlim[1], cols["t"][-1]),
          "%s: x-limits %r, the data's t %r..%r" % (what, xlim, cols["t"][0], cols["t"][-1]))


def test_csv(args, work):
    est = os.path.join(work, "est.csv")
    r = e2e.run([e2e.tool("gfimu-replay"), "--config", args.plan, "--input", args.log, "--output", est, "--quiet"])
    check(r.returncode == 0, "gfimu-replay: " + r.stderr)
    import gfimu  # PYTHONPATH: the source tree's python/
    table = gfimu.read_estimates(est)
    png, dump = os.path.join(work, "est.png"), os.path.join(work, "est.json")
    with open(png, "wb") as f:
        f.write(b"an older file, replaced whole")
    t = time.monotonic()
    r = plot(args, est, "--image", png, "--dump-axes", dump, "--size", "1000x700")
    check(r.returncode == 0 and not r.stderr, "gfimu-plot CSV: exit %d: %s" % (r.returncode, r.stderr))
    step("gfimu-plot %s --image: %.1f s" % (os.path.basename(est), time.monotonic() - t))
    check_png(png, (1000, 700))
    with open(dump) as f:
        d = json.load(f)
    check(d["image"] == {"width": 1000, "height": 700}, "dumped image size %r" % d["image"])
    check_axes(d, table.columns, len(table), "CSV")
    flags = table["flags"]
    want = {name: sum(1 for f in flags if f & bits) for name, bits in SPANS.items()}
    want = {k: v for k, v in want.items() if v}
    check(want and d["spans"] == want, "flagged rows per span %r, the CSV's %r" % (d["spans"], want))
    step("CSV: %d rows, the axes hold them, spans %r" % (len(table), d["spans"]))

    # Every span's flags: the same estimates with flags set on chosen rows.
    marked = os.path.join(work, "flagged.csv")
    pattern = {range(100, 200): 128, range(300, 310): 32, range(400, 405): 64,
               range(500, 503): 16, range(600, 601): 8, range(700, 720): 128 | 32}
    with open(est) as f, open(marked, "w") as g:
        header = f.readline()
        g.write(header)
        col = header.strip().split(",").index("flags")
        for i, line in enumerate(f):
            v = line.rstrip("\n").split(",")
            v[col] = str(next((bits for rows, bits in pattern.items() if i in rows), 0))
            g.write(",".join(v) + "\n")
    r = plot(args, marked, "--image", png, "--dump-axes", dump)
    check(r.returncode == 0, "gfimu-plot flagged.csv: %s" % r.stderr)
    check_png(png, (1200, 900))
    with open(dump) as f:
        spans = json.load(f)["spans"]
    want = {"low rate (sign ambiguous)": 120, "sensor fault": 30, "diverged / reset": 5,
            "invalid / time fault / stale": 4}
    check(spans == want, "flagged.csv: spans %r, want %r" % (spans, want))
    return est


def test_errors(args, work, est):
    absent = os.path.join(work, "absent.csv")
    header = os.path.join(work, "header-only.csv")
    with open(est) as f, open(header, "w") as g:
        g.write(f.readline())
    out = os.path.join(work, "e.png")
    cases = [
        ((absent, "--image", out), 1, "gfimu-plot: %s: cannot open: No such file or directory" % absent),
        ((args.log, "--image", out), 1, "%s: no column 'ax': not an estimate CSV" % args.log),
        ((header, "--image", out), 1, "%s: no rows after the header" % header),
        ((est, "--image", os.path.join(work, "no-dir", "x.png")), 1,
         "cannot write %s: No such file or directory" % os.path.join(work, "no-dir", "x.png")),
        (("--socket", os.path.join(work, "none.sock"), "--image", out, "--count", "5"), 1,
         "cannot connect to %s: No such file or directory (is gfimud running?)" % os.path.join(work, "none.sock")),
        ((est, "--socket", "x.sock"), 2, "not both"),
        ((est, "--size", "12x"), 2, "WIDTHxHEIGHT"),
        ((est, "--dump-axes", "x.json"), 2, "--dump-axes needs --image"),
    ]
    for argv, rc, text in cases:
        r = plot(args, *argv)
        check(r.returncode == rc and text in r.stderr,
              "gfimu-plot %s: exit %d, stderr %r; want %d and %r" % (" ".join(argv), r.returncode, r.stderr, rc, text))
    check(not os.path.exists(out), "a failed gfimu-plot left %s" % out)
    r = plot(args, "--version")
    check(r.returncode == 0 and r.stdout.strip() == "gfimu-plot (gfimu) %s" % args.release,
          "--version: %r, want the project's %s" % (r.stdout, args.release))
    r = plot(args, "--help")
    check(r.returncode == 0 and "--image" in r.stdout and "--socket" in r.stdout, "--help: %r" % r.stdout[:200])
    step("errors name the file or socket; --version %s" % args.release)


def test_live(args, work, est):
    cfg, sock = e2e.write_config("plot", os.path.abspath(args.log), speed=1.0)
    d = e2e.Daemon(cfg, sock)
    try:
        png, dump = os.path.join(work, "live.png"), os.path.join(work, "live.json")
        t = time.monotonic()
        r = plot(args, "--socket", sock, "--image", png, "--dump-axes", dump, "--count", "60", "--rate", "50")
        check(r.returncode == 0, "gfimu-plot --socket: exit %d: %s" % (r.returncode, r.stderr))
        step("gfimu-plot --socket --count 60: %.1f s" % (time.monotonic() - t))
        check_rolling(sock, d)
    finally:
        d.stop()
        d.log.close()
    check_png(png, (1200, 900))
    with open(dump) as f:
        live = json.load(f)
    check(live["rows"] == 60 and live["source"] == sock, "live: %d rows from %r" % (live["rows"], live["source"]))
    # The states are gfimu-replay's rows of their t (the same log, the same estimator),
    # one per 0.02 s: the plotted extremes lie within the CSV's over the plotted span.
    import gfimu
    table = gfimu.read_estimates(est)
    lo_t, hi_t = panel(live, "w")["xlim"]
    # The first state is whichever sample came next, then one per 0.02 s bucket.
    check(58 * 0.02 - 0.005 < hi_t - lo_t < 59 * 0.02 + 0.005,
          "live: 60 states at 50 Hz span %r s, want 1.16..1.18" % (hi_t - lo_t))
    rows = [i for i, t in enumerate(table["t"]) if lo_t - 1e-9 <= t <= hi_t + 1e-9]
    for name, scale in (("w", DEG), ("dw", DEG), ("a", 1.0)):
        p = panel(live, name)
        for c in "xyz":
            col = [table[name + c][i] * scale for i in rows]
            s = p["series"][c]
            check(s["n"] == 60, "live: panel %s %s has %d points" % (name, c, s["n"]))
            check(min(col) - 1e-9 <= s["min"] <= s["max"] <= max(col) + 1e-9,
                  "live: panel %s %s spans %r..%r, the log's estimates %r..%r"
                  % (name, c, s["min"], s["max"], min(col), max(col)))
            lo, hi = sorted(p["ylim"])
            check(lo <= s["min"] and s["max"] <= hi, "live: panel %s y-limits %r" % (name, p["ylim"]))
    step("live: 60 states, t %.2f..%.2f s, within gfimu-replay's estimates" % (lo_t, hi_t))


def check_rolling(sock, daemon):
    """The live window's feed (gfimu.plot.LiveFeed, behind the animation): it keeps the
    last --window s of states, and says so when gfimud goes away."""
    import gfimu.plot
    feed = gfimu.plot.LiveFeed(sock, 50, 0.5)
    feed.start()
    deadline = time.monotonic() + 20
    while True:
        trace, note = feed.snapshot()
        if note is None and len(trace) and trace["t"][-1] - trace["t"][0] >= 0.45:
            break
        check(time.monotonic() < deadline, "LiveFeed: no 0.5 s window within 20 s (%d states, %r)"
              % (len(trace), note))
        time.sleep(0.05)
    time.sleep(1.0)  # another 50 states: the oldest must go
    trace, note = feed.snapshot()
    span = trace["t"][-1] - trace["t"][0]
    check(note is None and span <= 0.5 and len(trace) <= 26,
          "LiveFeed --window 0.5: %d states over %.3f s (%r)" % (len(trace), span, note))
    daemon.stop()
    while True:
        _, note = feed.snapshot()
        if note and note.startswith("daemon not reachable: "):
            break
        check(time.monotonic() < deadline + 10, "LiveFeed: gfimud stopped, note %r" % note)
        time.sleep(0.05)
    step("live window: %d states over %.3f s; gfimud stopped: %r" % (len(trace), span, note[:80]))


def main():
    ap = argparse.ArgumentParser()
    for a in ("--bin", "--tools", "--plan", "--log", "--plot", "--release"):
        ap.add_argument(a, required=True)
    ap.add_argument("--python", default=sys.executable)
    args = ap.parse_args()
    e2e.ARGS = args
    e2e.WORK = tempfile.mkdtemp(prefix="gfimu-plot-")
    try:
        r = subprocess.run([args.python, "-c", "import matplotlib"], stderr=subprocess.PIPE, text=True)
        check(r.returncode == 0, "matplotlib not found for %s: scripts/setup-deps.sh test (or daemon) installs "
              "python3-matplotlib (%s)" % (args.python, r.stderr.strip().splitlines()[-1:]))
        est = test_csv(args, e2e.WORK)
        test_errors(args, e2e.WORK, est)
        test_live(args, e2e.WORK, est)
        print("python.plot: ok")
        return 0
    except (Fail, EOFError, OSError) as e:
        print("FAIL python.plot: %s: %s" % (type(e).__name__, e))
        e2e.print_logs()
        return 1
    finally:
        e2e.stop_procs()
        shutil.rmtree(e2e.WORK, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
