#!/usr/bin/env python3
"""ctest web.dashboard: gfimu-web against a real gfimud, seen by headless Chromium.

usage: test_web.py --bin DIR --tools DIR --plan UNIT.yaml --log LOG.csv --web PROGRAM

gfimud replays LOG in real time (tests/daemon/e2e.py starts it); gfimu-web serves it on
a free loopback port. Checked over HTTP: the page, its assets, 404, the Host check, the
refusal of a non-loopback --listen, /events' first state. Then Chromium (--headless=new,
driven over --remote-debugging-pipe with the standard library) loads the page: its
event count and latest w change as the replay runs, each chart's canvas holds pixels of
the three series' colours in a 1200x900 screenshot (decoded here with zlib), the page
says "daemon not reachable" when gfimud stops and recovers when it starts again.
Chromium missing is a failure: scripts/setup-deps.sh (job test) installs it.
"""

import argparse
import base64
import fcntl
import http.client
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
import urllib.request

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                "..", "daemon"))
import e2e  # noqa: E402  (the daemon tests' start-up code)
from e2e import Fail, check  # noqa: E402
from pngcheck import decode_png  # noqa: E402

SIZE = (1200, 900)
COLOURS = ((0xd6, 0x27, 0x28), (0x2c, 0xa0, 0x2c), (0x1f, 0x77, 0xb4))  # app.js x, y, z
CHARTS = ("chart-w", "chart-dw", "chart-a")
T0 = time.monotonic()


def step(text):
    print("web.dashboard: %5.1f s: %s" % (time.monotonic() - T0, text), flush=True)


def wait_for(what, cond, timeout, pause=0.1):
    """Polls cond() until it returns something true; Fail naming what at timeout."""
    deadline = time.monotonic() + timeout
    while True:
        v = cond()
        if v:
            return v
        if time.monotonic() > deadline:
            raise Fail("%s: not within %g s" % (what, timeout))
        time.sleep(pause)


def colour_counts(png, rect):
    """Pixels of each series colour (within 40 per channel) in rect (x, y, w, h), and
    the pixels that differ from the region's commonest colour."""
    w, h, ch, rows = png
    x0, y0 = max(0, int(rect[0])), max(0, int(rect[1]))
    x1, y1 = min(w, int(rect[0] + rect[2])), min(h, int(rect[1] + rect[3]))
    counts = [0, 0, 0]
    hist = {}
    for y in range(y0, y1):
        row = rows[y]
        for x in range(x0, x1):
            px = tuple(row[x * ch:x * ch + 3])
            hist[px] = hist.get(px, 0) + 1
            for k, c in enumerate(COLOURS):
                if abs(px[0] - c[0]) <= 40 and abs(px[1] - c[1]) <= 40 and abs(px[2] - c[2]) <= 40:
                    counts[k] += 1
    background = max(hist.values()) if hist else 0
    return counts, (x1 - x0) * (y1 - y0) - background


# -------------------------------------------------------------------- Chromium (CDP)
class Browser:
    """Headless Chromium over --remote-debugging-pipe (fd 3: commands, fd 4: replies;
    JSON messages ended by NUL), attached to its one page."""

    def __init__(self, exe, profile, log):
        to_chrome = os.pipe()
        from_chrome = os.pipe()
        # Out of the way of 3 and 4, which bash sets up for Chromium (dash takes one digit).
        cmd_r = fcntl.fcntl(to_chrome[0], fcntl.F_DUPFD, 100)
        rep_w = fcntl.fcntl(from_chrome[1], fcntl.F_DUPFD, 100)
        os.close(to_chrome[0])
        os.close(from_chrome[1])
        args = [exe, "--headless=new", "--no-sandbox", "--disable-gpu", "--user-data-dir=" + profile,
                "--remote-debugging-pipe", "--window-size=%d,%d" % SIZE, "--hide-scrollbars",
                "--no-first-run", "--no-default-browser-check", "--disable-extensions",
                "--disable-background-networking", "--disable-sync", "--mute-audio",
                "--disable-dev-shm-usage", "about:blank"]
        redirect = 'exec "$0" "$@" 3<&%d 4>&%d %d<&- %d>&-' % (cmd_r, rep_w, cmd_r, rep_w)
        self.p = subprocess.Popen(["bash", "-c", redirect] + args, pass_fds=(cmd_r, rep_w),
                                  stdout=log, stderr=subprocess.STDOUT)
        e2e.PROCS.append(self.p)
        os.close(cmd_r)
        os.close(rep_w)
        self.w = to_chrome[1]
        self.r = from_chrome[0]
        self.buf = b""
        self.next_id = 0
        self.sid = None
        pages = [t for t in self.call("Target.getTargets", timeout=60)["targetInfos"] if t["type"] == "page"]
        check(pages, "Chromium has no page target")
        self.sid = self.call("Target.attachToTarget", {"targetId": pages[0]["targetId"], "flatten": True})["sessionId"]
        self.call("Emulation.setDeviceMetricsOverride",
                  {"width": SIZE[0], "height": SIZE[1], "deviceScaleFactor": 1, "mobile": False})

    def call(self, method, params=None, timeout=20.0):
        self.next_id += 1
        msg = {"id": self.next_id, "method": method, "params": params or {}}
        if self.sid is not None and not method.startswith(("Target.", "Browser.")):
            msg["sessionId"] = self.sid
        os.write(self.w, json.dumps(msg).encode() + b"\0")
        deadline = time.monotonic() + timeout
        while True:
            while b"\0" in self.buf:
                line, self.buf = self.buf.split(b"\0", 1)
                reply = json.loads(line)
                if reply.get("id") == self.next_id:
                    check("error" not in reply, "Chromium %s: %r" % (method, reply.get("error")))
                    return reply["result"]
            check(self.p.poll() is None, "Chromium exited (%s) during %s" % (self.p.returncode, method))
            left = deadline - time.monotonic()
            check(left > 0, "Chromium did not answer %s within %g s" % (method, timeout))
            import select
            if select.select([self.r], [], [], min(left, 0.5))[0]:
                chunk = os.read(self.r, 1 << 20)
                check(chunk, "Chromium closed its debugging pipe during %s" % method)
                self.buf += chunk

    def evaluate(self, expr):
        r = self.call("Runtime.evaluate", {"expression": expr, "returnByValue": True})
        check("exceptionDetails" not in r, "page script %r: %r" % (expr, r.get("exceptionDetails")))
        return r["result"].get("value")

    def close(self):
        try:
            self.call("Browser.close", timeout=5)
        except Fail:
            pass
        try:
            self.p.wait(10)
        except subprocess.TimeoutExpired:
            self.p.kill()
            self.p.wait()
        os.close(self.w)
        os.close(self.r)


# null until the page has loaded (Page.navigate returns before).
PAGE = """(() => { if (!document.getElementById('n-events')) return null; return JSON.stringify({
  n: +document.getElementById('n-events').textContent,
  w: document.getElementById('w-latest').dataset.w || null,
  daemon: document.getElementById('daemon').textContent,
  ok: document.getElementById('daemon').className === 'ok',
  status: document.getElementById('status').textContent,
  charts: %s.map((id) => { const r = document.getElementById(id).getBoundingClientRect();
                           return [r.x, r.y, r.width, r.height]; })}); })()""" % json.dumps(CHARTS)


def page(browser):
    """What the page shows (PAGE), or {"n": 0, ...} before it has loaded."""
    v = browser.evaluate(PAGE)
    return json.loads(v) if v else {"n": 0, "w": None, "daemon": "", "ok": False, "status": "", "charts": []}


def wait_page(browser, what, pred, timeout):
    """What the page shows, once pred(it) holds; Fail naming what (and the page) at timeout."""
    last = {}

    def cond():
        last["v"] = page(browser)
        return last["v"] if pred(last["v"]) else None
    try:
        return wait_for(what, cond, timeout)
    except Fail as e:
        shown = {k: last.get("v", {}).get(k) for k in ("n", "w", "daemon")}
        raise Fail("%s; the page shows %r" % (e, shown)) from None


# ---------------------------------------------------------------------------- checks
def start_web(args, sock, listen="127.0.0.1:0", extra=()):
    err = open(os.path.join(e2e.WORK, "gfimu-web.log"), "w")
    p = subprocess.Popen([args.python, args.web, "--listen", listen, "--socket", sock, "--rate", "20"] + list(extra),
                         stdout=err, stderr=subprocess.STDOUT)
    e2e.PROCS.append(p)

    def url():
        check(p.poll() is None, "gfimu-web exited with %s: %s" % (p.returncode, open(err.name).read()))
        for line in open(err.name):
            if "serving http://" in line:
                return line.split("serving ", 1)[1].split()[0].rstrip("/")
        return None
    return p, wait_for("gfimu-web prints the address it serves", url, 30)


def http_checks(base):
    with urllib.request.urlopen(base + "/", timeout=10) as r:
        html = r.read().decode()
        check(r.status == 200 and r.headers["Content-Type"].startswith("text/html"), "GET /: %s" % r.status)
        check("script-src 'self'" in r.headers["Content-Security-Policy"], "GET /: no CSP")
    for name in ("chart-w", "chart-dw", "chart-a", "n-events", "w-latest", "status", "app.js", "style.css"):
        check(name in html, "the page lacks %s" % name)
    check("http://" not in html and "https://" not in html, "the page loads something from elsewhere")
    for path, kind in (("/app.js", "text/javascript"), ("/style.css", "text/css")):
        with urllib.request.urlopen(base + path, timeout=10) as r:
            body = r.read().decode()
            check(r.headers["Content-Type"].startswith(kind), "%s: %s" % (path, r.headers["Content-Type"]))
            check("http://" not in body and "https://" not in body, "%s loads something from elsewhere" % path)
    host, port = base[len("http://"):].rsplit(":", 1)
    for path, hdr, want in (("/nothing-here", None, 404), ("/", "evil.example:%s" % port, 403)):
        c = http.client.HTTPConnection(host, int(port), timeout=10)
        c.putrequest("GET", path, skip_host=hdr is not None)
        if hdr:
            c.putheader("Host", hdr)
        c.endheaders()
        r = c.getresponse()
        check(r.status == want, "GET %s (Host %s): %s, want %d" % (path, hdr, r.status, want))
        c.close()
    # /events: the primed hello and daemon events, then states of finite numbers.
    with urllib.request.urlopen(base + "/events", timeout=10) as r:
        check(r.headers["Content-Type"] == "text/event-stream", "/events: %s" % r.headers["Content-Type"])
        seen, states, event = set(), [], None
        deadline = time.monotonic() + 15
        while len(states) < 3:
            check(time.monotonic() < deadline, "/events: 3 states not within 15 s (seen %s)" % sorted(seen))
            line = r.readline().decode().rstrip("\n")
            if line.startswith("event: "):
                event = line[7:]
                seen.add(event)
            elif line.startswith("data: ") and event == "state":
                states.append(json.loads(line[6:]))
    check({"hello", "daemon", "state"} <= seen, "/events sent %s" % sorted(seen))
    for s in states:
        for k in ("w", "dw", "a", "w_std", "dw_std", "a_std", "sign_conf"):
            check(len(s[k]) == 3 and all(math.isfinite(v) for v in s[k]), "state %s: %r" % (k, s[k]))
        check(isinstance(s["flags"], list), "state flags %r" % s["flags"])
    # rate 20 on the samples' clock: one state per 0.05 s.
    dt = [b["t"] - a["t"] for a, b in zip(states, states[1:])]
    check(all(abs(d - 0.05) < 0.0045 for d in dt), "states of /events are %r s apart, want 0.05" % dt)


def refusals(args):
    for listen, want in (("0.0.0.0:0", "--allow-remote"), ("127.0.0.1:http-ish", "is not a number"),
                         ("nohost", "HOST:PORT")):
        r = e2e.run([args.python, args.web, "--listen", listen])
        check(r.returncode == 2 and want in r.stderr,
              "gfimu-web --listen %s: exit %s, stderr %r (want 2 and %r)" % (listen, r.returncode, r.stderr, want))
    r = e2e.run([args.python, args.web, "--listen", "0.0.0.0:0"])
    check("no authentication" in r.stderr, "the refusal does not say why: %r" % r.stderr)
    r = e2e.run([args.python, args.web, "--help"])
    check(r.returncode == 0 and "--allow-remote" in r.stdout and "authentication" in r.stdout, "--help")


def chart_check(browser, shot):
    view = page(browser)
    data = base64.b64decode(browser.call("Page.captureScreenshot", {"format": "png"}, timeout=60)["data"])
    with open(shot, "wb") as f:
        f.write(data)
    t = time.monotonic()
    png = decode_png(data)
    check(png[:2] == SIZE, "screenshot is %dx%d, want %dx%d" % (png[0], png[1], SIZE[0], SIZE[1]))
    for name, rect in zip(CHARTS, view["charts"]):
        check(rect[2] > 300 and rect[3] > 100 and rect[1] + rect[3] <= SIZE[1],
              "%s at %r: not on the 1200x900 screen" % (name, rect))
        counts, other = colour_counts(png, rect)
        check(min(counts) >= 40,
              "%s: pixels of the x, y, z colours %r, want >= 40 each (empty chart?)" % (name, counts))
        check(other > 500, "%s: %d pixels not the background" % (name, other))
        step("%s: %s px of x/y/z, %d not background" % (name, counts, other))
    step("screenshot decoded in %.1f s" % (time.monotonic() - t))


def main():
    ap = argparse.ArgumentParser()
    for a in ("--bin", "--tools", "--plan", "--log", "--web"):
        ap.add_argument(a, required=True)
    ap.add_argument("--python", default=sys.executable)
    args = ap.parse_args()
    e2e.ARGS = args
    e2e.WORK = tempfile.mkdtemp(prefix="gfimu-web-")
    shot = os.path.join(e2e.WORK, "dashboard.png")
    browser = None
    try:
        exe = shutil.which("chromium")
        check(exe is not None,
              "chromium not found: scripts/setup-deps.sh test (or daemon) installs it (Debian package chromium)")
        refusals(args)
        step("gfimu-web refuses a non-loopback --listen and bad addresses")
        cfg, sock = e2e.write_config("web", os.path.abspath(args.log), speed=1.0, loop=True)
        daemon = e2e.Daemon(cfg, sock)
        _, base = start_web(args, sock)
        http_checks(base)
        step("%s: page, assets, 404, Host check, /events states 0.05 s apart" % base)

        log = open(os.path.join(e2e.WORK, "chromium.log"), "w")
        browser = Browser(exe, os.path.join(e2e.WORK, "profile"), log)
        browser.call("Page.navigate", {"url": base + "/"})
        first = wait_page(browser, "the page shows a state", lambda v: v["n"] >= 1 and v["w"], 30)
        later = wait_page(browser, "the page's event count passes 40 and its w changes",
                          lambda v: v["n"] >= first["n"] + 40 and v["w"] != first["w"], 60)
        check(later["ok"] and "gfimud at" in later["daemon"], "daemon line %r" % later["daemon"])
        check("replay" in later["status"] and "running" in later["status"], "STATUS table: %r" % later["status"][:300])
        step("page: %d events, w %s -> %s, STATUS shown" % (later["n"], first["w"], later["w"]))
        chart_check(browser, shot)

        daemon.stop()
        daemon.log.close()
        gone = wait_page(browser, "the page says the daemon is not reachable",
                         lambda v: not v["ok"] and "daemon not reachable" in v["daemon"], 20)
        step("gfimud stopped: %r" % gone["daemon"][:120])
        daemon = e2e.Daemon(cfg, sock)
        back = wait_page(browser, "the page recovers when gfimud is back",
                         lambda v: v["ok"] and v["n"] >= gone["n"] + 20, 40)
        step("gfimud restarted: %d events, %r" % (back["n"], back["daemon"]))
        daemon.stop()
        daemon.log.close()
        shutil.copy(shot, "web-dashboard.png")
        print("web.dashboard: ok (the screenshot: %s)" % os.path.abspath("web-dashboard.png"))
        return 0
    except (Fail, EOFError, OSError) as e:
        print("FAIL web.dashboard: %s: %s" % (type(e).__name__, e))
        if os.path.exists(shot):
            shutil.copy(shot, "web-dashboard-failed.png")
            print("the screenshot: %s" % os.path.abspath("web-dashboard-failed.png"))
        e2e.print_logs()
        return 1
    finally:
        if browser is not None and browser.p.poll() is None:
            browser.close()
        e2e.stop_procs(grace=5)
        shutil.rmtree(e2e.WORK, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
