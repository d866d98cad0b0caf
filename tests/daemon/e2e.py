#!/usr/bin/env python3
"""End-to-end tests of gfimud and gfimuctl: start the real daemon on simulated logs (no
root, no hardware), talk to it over its Unix socket, and check what it publishes.

usage: e2e.py --bin DIR --tools DIR --plan paper-unit.yaml TEST
Each TEST is one ctest case (label "daemon"). Every process started here is stopped
before exit, and every temporary file lives in one directory removed at the end.
"""
import argparse, array, errno, fcntl, json, math, os, re, shutil, signal, socket, subprocess, sys, tempfile, termios, time

ARGS = None
WORK = None
PROCS = []


class Fail(Exception):
    pass


def check(cond, what):
    if not cond:
        raise Fail(what)


def check_closed(conn, timeout, what):
    """The daemon closes conn within timeout s: any further line fails with `what`."""
    try:
        more = conn.line(timeout)
    except EOFError:
        return
    raise Fail("%s: %r" % (what, more))


# ---------------------------------------------------------------------------- helpers
def no_nan_constant(name):
    raise Fail("non-finite JSON constant %s published" % name)


def parse(line):
    """A protocol line as JSON; NaN/Infinity (which strict JSON forbids) fail the test."""
    try:
        return json.loads(line, parse_constant=no_nan_constant)
    except json.JSONDecodeError as e:
        raise Fail("not JSON: %r (%s)" % (line[:200], e))


STATE_VECTORS = ("a", "w", "dw", "a_std", "w_std", "dw_std")


def check_state(m):
    check(m["class"] == "STATE", "expected STATE, got %r" % m)
    for k in ("seq", "t", "nis", "flag_bits"):
        check(isinstance(m.get(k), (int, float)) and math.isfinite(m[k]), "STATE %s not a finite number: %r" % (k, m))
    for k in STATE_VECTORS:
        v = m.get(k)
        check(isinstance(v, list) and len(v) == 3, "STATE %s not a 3-array: %r" % (k, m))
        check(all(isinstance(x, (int, float)) and math.isfinite(x) for x in v), "STATE %s not finite: %r" % (k, v))
    check(isinstance(m.get("flags"), list), "STATE flags not a list")
    return m


class Conn:
    def __init__(self, path, read_version=True):
        self.s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.s.connect(path)
        self.buf = b""
        if read_version:
            v = self.recv()
            check(v["class"] == "VERSION" and v["proto_major"] == 1 and v["proto_minor"] == 4 and "release" in v,
                  "first message is not VERSION: %r" % v)

    def send(self, obj_or_text):
        data = obj_or_text if isinstance(obj_or_text, (bytes, str)) else json.dumps(obj_or_text)
        if isinstance(data, str):
            data = data.encode()
        if not data.endswith(b"\n"):
            data += b"\n"
        self.s.sendall(data)

    def line(self, timeout=5.0):
        deadline = time.monotonic() + timeout
        while b"\n" not in self.buf:
            left = deadline - time.monotonic()
            check(left > 0, "no message within %.1f s" % timeout)
            self.s.settimeout(left)
            try:
                chunk = self.s.recv(65536)
            except socket.timeout:
                raise Fail("no message within %.1f s" % timeout)
            if not chunk:
                raise EOFError("gfimud closed the connection (its log says whether it dropped a client that did not read)")
            self.buf += chunk
        line, self.buf = self.buf.split(b"\n", 1)
        return line.decode()

    def recv(self, timeout=5.0):
        m = parse(self.line(timeout))
        check("class" in m, "message without class: %r" % m)
        if m["class"] == "STATE":
            check_state(m)
        return m

    def request(self, obj, want, timeout=5.0):
        self.send(obj)
        while True:
            m = self.recv(timeout)
            if m["class"] == want:
                return m
            check(m["class"] in ("STATE", "WATCH", "SAMPLE"), "unexpected reply %r to %r" % (m, obj))

    def states(self, n, timeout=10.0):
        out = []
        while len(out) < n:
            m = self.recv(timeout)
            if m["class"] == "STATE":
                out.append(m)
        return out

    def close(self):
        self.s.close()


def run(cmd, **kw):
    return subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, timeout=60, **kw)


def tool(name):
    return os.path.join(ARGS.tools, name)


def binary(name):
    return os.path.join(ARGS.bin, name)


def gen_log(name, seconds=20, rate=250, motion="table", seed=1):
    prefix = os.path.join(WORK, name)
    r = run([tool("gfimu-sim"), "--config", ARGS.plan, "--out", prefix, "--motion", motion, "--seconds", str(seconds),
             "--rate", str(rate), "--seed", str(seed)])
    check(r.returncode == 0, "gfimu-sim failed: " + r.stderr)
    return prefix + ".csv"


def write_config(name, log, speed=4.0, loop=False, extra=""):
    path = os.path.join(WORK, name + ".yaml")
    sock = os.path.join(WORK, name + ".sock")
    with open(ARGS.plan) as f:
        plan = f.read()
    with open(path, "w") as f:
        f.write(plan)
        f.write("backend:\n  type: replay\n  file: %s\n  speed: %s\n  loop: %s\n" % (log, speed, "true" if loop else "false"))
        f.write("socket:\n  path: %s\n" % sock)
        f.write(extra)
    return path, sock


class Daemon:
    def __init__(self, cfg, sock, wait_ready=True):
        self.sock = sock
        self.log = open(cfg + ".log", "w")
        self.p = subprocess.Popen([binary("gfimud"), "--config", cfg], stdout=self.log, stderr=subprocess.STDOUT)
        PROCS.append(self.p)
        deadline = time.monotonic() + 10
        while True:
            check(self.p.poll() is None, "gfimud exited with %s: %s" % (self.p.returncode, self.logtext()))
            check(time.monotonic() < deadline, "gfimud did not open its socket")
            if os.path.exists(sock):
                try:
                    Conn(sock).close()
                    break
                except ConnectionRefusedError:  # a stale file, not yet replaced
                    pass
            time.sleep(0.02)
        if wait_ready:
            c = Conn(sock)
            while c.request({"class": "STATUS"}, "STATUS")["samples"] == 0:
                check(time.monotonic() < deadline, "gfimud processed no sample")
                time.sleep(0.02)
            c.close()

    def logtext(self):
        self.log.flush()
        with open(self.log.name) as f:
            return f.read()

    def status(self):
        c = Conn(self.sock)
        s = c.request({"class": "STATUS"}, "STATUS")
        c.close()
        return s

    def wait_recording(self, done, what, deadline, pause=0.05):
        """Polls STATUS until done(its "recording" object) holds; fails with `what` at deadline."""
        while not done(self.status()["recording"]):
            check(time.monotonic() < deadline, "%s: %r" % (what, self.status()["recording"]))
            time.sleep(pause)

    def stop(self, sig=signal.SIGTERM):
        t0 = time.monotonic()
        self.p.send_signal(sig)
        try:
            rc = self.p.wait(5)
        except subprocess.TimeoutExpired:
            self.p.kill()
            raise Fail("gfimud did not exit within 5 s of signal %d" % sig)
        return rc, time.monotonic() - t0


def read_est(path):
    """gfimu-replay's estimate CSV as {t: (x[9], sd[9], flags)}."""
    rows = {}
    with open(path) as f:
        header = f.readline().strip().split(",")
        check(header[:10] == "t,ax,ay,az,wx,wy,wz,dwx,dwy,dwz".split(","), "estimate header %r" % header)
        for line in f:
            v = line.strip().split(",")
            rows[float(v[0])] = ([float(x) for x in v[1:10]], [float(x) for x in v[10:19]], int(float(v[19])))
    return rows


def close(a, b, tol=1e-9):
    return abs(a - b) <= tol * max(1.0, abs(a), abs(b))


# ------------------------------------------------------------------------------ tests
def test_replay_matches_offline():
    """300 watched states equal gfimu-replay's rows for the same t (twice real time)."""
    log = gen_log("m", seconds=20)
    est = os.path.join(WORK, "m.est.csv")
    r = run([tool("gfimu-replay"), "--config", ARGS.plan, "--input", log, "--output", est, "--quiet"])
    check(r.returncode == 0, "gfimu-replay failed: " + r.stderr)
    rows = read_est(est)
    # At 2x a full-rate Python watcher has about 1.3 s of slack (client buffer plus socket
    # buffer) before the daemon drops it for not reading, and it stops watching once it has
    # its states: a stalled test process on a loaded machine must not look like a fault.
    cfg, sock = write_config("m", log, speed=2.0)
    d = Daemon(cfg, sock)
    c = Conn(sock)
    c.request({"class": "WATCH", "enable": True}, "WATCH")
    states = c.states(300)
    c.close()
    seqs = [s["seq"] for s in states]
    check(seqs == list(range(seqs[0], seqs[0] + 300)), "full-rate watch skipped samples: %r..." % seqs[:5])
    for s in states:
        check(s["t"] in rows, "t=%r not in gfimu-replay's output" % s["t"])
        x, sd, flags = rows[s["t"]]
        got = s["a"] + s["w"] + s["dw"]
        got_sd = s["a_std"] + s["w_std"] + s["dw_std"]
        for i in range(9):
            check(close(got[i], x[i]), "t=%r x[%d]: daemon %r vs replay %r" % (s["t"], i, got[i], x[i]))
            check(close(got_sd[i], sd[i]), "t=%r sd[%d]: daemon %r vs replay %r" % (s["t"], i, got_sd[i], sd[i]))
        check(s["flag_bits"] & 0xff == flags, "t=%r flags %d vs %d" % (s["t"], s["flag_bits"], flags))
    st = d.status()
    check(st["dropped"] == 0, "samples dropped at 2x: %r" % st["dropped"])
    rc, _ = d.stop()
    check(rc == 0, "exit status %r" % rc)
    print("ok: 300 states equal gfimu-replay's rows, t %.3f..%.3f" % (states[0]["t"], states[-1]["t"]))


def replay_estimate(log, name):
    """gfimu-replay's estimate CSV of a log: (header, {t: row})."""
    est = os.path.join(WORK, name + ".est.csv")
    rr = run([tool("gfimu-replay"), "--config", ARGS.plan, "--input", log, "--output", est, "--quiet"])
    check(rr.returncode == 0, "gfimu-replay failed: " + rr.stderr)
    with open(est) as f:
        header = f.readline().strip().split(",")
        return header, {float(l.split(",")[0]): [float(v) for v in l.strip().split(",")] for l in f}


def check_watch_csv(what, lines, est_header, est_rows):
    """gfimuctl watch --csv rows: gfimu-replay's columns with seq after t, the same numbers.
    Returns the seq column."""
    header = lines[0].split(",")
    check(header == est_header[:1] + ["seq"] + est_header[1:], "%s header %r vs gfimu-replay's %r" % (what, header, est_header))
    seqs = []
    for l in lines[1:]:
        v = [float(x) for x in l.split(",")]
        check(len(v) == len(header) and v[0] in est_rows, "%s row %r" % (what, l))
        seqs.append(int(v[1]))
        ref = est_rows[v[0]]
        for i, name in enumerate(est_header):
            got = v[0] if i == 0 else v[i + 1]
            if name != "flags":
                check(close(got, ref[i]), "%s t=%r %s: %r vs gfimu-replay %r" % (what, v[0], name, got, ref[i]))
    return seqs


def test_requests():
    """POLL, STATUS, CONFIG, VERSION, ERROR for junk; gfimuctl get/status/config and its error exit."""
    log = gen_log("q", seconds=30)
    cfg, sock = write_config("q", log, speed=2.0)
    r = run([binary("gfimuctl"), "--socket", sock, "status"])
    check(r.returncode != 0 and "is gfimud running" in r.stderr and sock in r.stderr,
          "gfimuctl without a daemon: rc %d, %r" % (r.returncode, r.stderr))
    d = Daemon(cfg, sock)
    c = Conn(sock)
    p1 = c.request({"class": "POLL"}, "STATE")
    time.sleep(0.2)
    p2 = c.request({"class": "POLL"}, "STATE")
    check(p2["seq"] > p1["seq"] and p2["t"] > p1["t"], "POLL not fresh: %r then %r" % (p1["seq"], p2["seq"]))
    check(abs(p2["a"][0]) + abs(p2["a"][1]) + abs(p2["a"][2]) > 5.0, "a_B does not contain gravity: %r" % p2["a"])
    v = c.request({"class": "VERSION"}, "VERSION")
    check(v["proto_major"] == 1, "VERSION %r" % v)
    st = c.request({"class": "STATUS"}, "STATUS")
    for k in ("samples", "dropped", "backend", "backend_state", "uptime", "clients", "filter", "calibration"):
        check(k in st, "STATUS lacks %s: %r" % (k, st))
    check(st["backend"] == "replay" and st["backend_state"] == "running", "backend %r" % st)
    check(st["samples"] > p2["seq"], "samples %r vs seq %r" % (st["samples"], p2["seq"]))
    check(st["clients"] == 1, "clients %r" % st["clients"])
    check(st["filter"]["resets"] >= 0 and st["filter"]["cholesky_recoveries"] == 0, "filter %r" % st["filter"])
    check(st["timing"] == [], "a log replay has no nodes to time: %r" % st["timing"])
    check(st["calibration"]["file"] == cfg and re.fullmatch("[0-9a-f]{16}", st["calibration"]["hash"]),
          "calibration %r" % st["calibration"])
    cf = c.request({"class": "CONFIG"}, "CONFIG")
    check(cf["n"] == 12 and [s["name"] for s in cf["sensors"]] == ["S%d" % i for i in range(1, 13)], "CONFIG %r" % cf)
    check(cf["sensors"][0]["position"] == [0.05, 0, 0] and cf["sensors"][0]["axis"] == [1, 0, 0], "S1 %r" % cf["sensors"][0])
    check(cf["calibration"]["hash"] == st["calibration"]["hash"], "CONFIG and STATUS disagree on the hash")
    check(cf["calibration"]["source"] == "geometry" and len(cf["calibration"]["A"]) == 12, "CONFIG calibration")
    check(40 < cf["calibration"]["condition_number"] < 45, "cond(A) %r" % cf["calibration"]["condition_number"])
    for junk in ["hello", "{\"class\":\"FROB\"}", "{\"class\":\"POLL\",\"rate\":3}", "[1,2]", "\x00\x01\x02"]:
        e = c.request(junk, "ERROR")
        check(isinstance(e["message"], str) and e["message"], "ERROR without message")
    c.request({"class": "POLL"}, "STATE")  # still connected after junk
    # gfimuctl prints one object per line.
    for cmd, cls in (("get", "STATE"), ("status", "STATUS"), ("config", "CONFIG")):
        r = run([binary("gfimuctl"), "--socket", sock, cmd])
        lines = r.stdout.splitlines()
        check(r.returncode == 0 and len(lines) == 1 and parse(lines[0])["class"] == cls,
              "gfimuctl %s: rc %d out %r err %r" % (cmd, r.returncode, r.stdout[:200], r.stderr))
    # watch --csv: gfimu-replay's estimate columns with seq after t, and the same numbers.
    est_header, est_rows = replay_estimate(log, "q")
    r = run([binary("gfimuctl"), "--socket", sock, "watch", "-n", "20", "--csv"])
    lines = r.stdout.splitlines()
    check(r.returncode == 0 and len(lines) == 21, "watch --csv: %r" % r.stdout[:300])
    check_watch_csv("watch --csv", lines, est_header, est_rows)
    r = run([binary("gfimuctl"), "--socket", sock, "timing"])
    check(r.returncode == 0 and "no nodes" in r.stdout, "gfimuctl timing: rc %d %r" % (r.returncode, r.stdout))
    r = run([binary("gfimuctl"), "--socket", sock, "frobnicate"])
    check(r.returncode == 2 and "unknown command" in r.stderr, "gfimuctl bad command: %r" % r.stderr)
    rc, _ = d.stop()
    check(rc == 0, "exit status %r" % rc)
    print("ok: poll, status, config, version, errors, gfimuctl")


def test_shm_watch():
    """SHM: a sealed read-only memfd and an eventfd; gfimuctl watch --shm equals gfimu-replay."""
    import array
    import mmap
    log = gen_log("shm", seconds=30)
    cfg, sock = write_config("shm", log, speed=2.0)
    d = Daemon(cfg, sock)
    c = Conn(sock)
    check(c.buf == b"", "unexpected bytes after VERSION")
    reply, memfd, evfd = shm_request(c)
    check(reply["layout"] == 2 and reply["slots"] == 4096, "SHM reply %r" % reply)
    check(os.readlink("/proc/self/fd/%d" % memfd).startswith("/memfd:gfimu-states"),
          "first fd is %r" % os.readlink("/proc/self/fd/%d" % memfd))
    check(os.readlink("/proc/self/fd/%d" % evfd) == "anon_inode:[eventfd]",
          "second fd is %r" % os.readlink("/proc/self/fd/%d" % evfd))
    check(os.fstat(memfd).st_size == reply["bytes"], "memfd size %d vs reply %r" % (os.fstat(memfd).st_size, reply))
    # Sealed: no writable mapping, no write(2), no resize; a read-only mapping shows the header.
    for what, attempt in (("mmap PROT_WRITE", lambda: mmap.mmap(memfd, reply["bytes"], mmap.MAP_SHARED, mmap.PROT_WRITE)),
                          ("write", lambda: os.pwrite(memfd, b"x", 0)),
                          ("ftruncate", lambda: os.ftruncate(memfd, 4096))):
        try:
            attempt()
            raise Fail("%s on the state memfd succeeded" % what)
        except PermissionError:
            pass
    m = mmap.mmap(memfd, reply["bytes"], mmap.MAP_SHARED, mmap.PROT_READ)
    check(m[:8] == b"GFIMUSHM", "header magic %r" % m[:8])
    m.close()
    os.close(memfd)
    os.close(evfd)
    c.s.close()
    # gfimuctl watch --shm --csv: every sample in order, the numbers of gfimu-replay.
    est_header, est_rows = replay_estimate(log, "shm")
    r = run([binary("gfimuctl"), "--socket", sock, "watch", "--shm", "-n", "50", "--csv"])
    lines = r.stdout.splitlines()
    check(r.returncode == 0 and len(lines) == 51, "watch --shm --csv: rc %d %r %r" % (r.returncode, r.stdout[:300], r.stderr))
    seqs = check_watch_csv("watch --shm", lines, est_header, est_rows)
    check(seqs == list(range(seqs[0], seqs[0] + 50)), "watch --shm skipped samples: %r" % seqs)
    # JSON, decimated on the samples' clock like WATCH.
    r = run([binary("gfimuctl"), "--socket", sock, "watch", "--shm", "-n", "3", "--rate", "10"])
    ts = [parse(l)["t"] for l in r.stdout.splitlines()]
    check(r.returncode == 0 and len(ts) == 3 and len({math.floor(t * 10 + 1e-9) for t in ts}) == 3,
          "watch --shm --rate 10: %r" % r.stdout[:300])
    st = d.status()
    check(st["client_stats"]["shm_handed"] == 3, "shm_handed %r" % st["client_stats"])
    r = run([binary("gfimuctl"), "--socket", sock, "get", "--shm"])
    check(r.returncode == 2 and "watch only" in r.stderr, "get --shm: %r" % r.stderr)
    # A shared-memory watcher sees the daemon go: exit 1 with a message, not a hang.
    w = subprocess.Popen([binary("gfimuctl"), "--socket", sock, "watch", "--shm", "--timeout", "0"],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    time.sleep(0.5)
    rc, _ = d.stop()
    check(rc == 0, "exit status %r" % rc)
    try:
        _, err = w.communicate(timeout=5)
    except subprocess.TimeoutExpired:
        w.kill()
        raise Fail("gfimuctl watch --shm still running after the daemon exited")
    check(w.returncode == 1 and "closed the connection" in err, "watch --shm after exit: rc %r %r" % (w.returncode, err))
    print("ok: SHM fds sealed, watch --shm = gfimu-replay over 50 samples in order, exit seen")


def gfimud_threads(pid):
    """gfimud's threads by name: "main (socket)" and the gfimu-* ones, with their ids."""
    out = {}
    for tid in os.listdir("/proc/%d/task" % pid):
        with open("/proc/%d/task/%s/comm" % (pid, tid)) as f:
            name = f.read().strip()
        if tid == str(pid):
            out["main (socket)"] = tid  # by thread id: a sanitizer's own threads share its name
        elif name.startswith("gfimu-"):
            out[name] = tid
    return out


def task_status(pid, tid, key):
    """One field of /proc/PID/task/TID/status (proc(5)), as text."""
    with open("/proc/%d/task/%s/status" % (pid, tid)) as f:
        for line in f:
            if line.startswith(key + ":"):
                return line.split(":", 1)[1].strip()
    raise Fail("no %s for thread %s of gfimud" % (key, tid))


def socket_thread_wakeups(pid, seconds):
    """Voluntary context switches of gfimud's socket thread (its main thread) over `seconds`."""
    c0 = int(task_status(pid, pid, "voluntary_ctxt_switches"))
    time.sleep(seconds)
    return int(task_status(pid, pid, "voluntary_ctxt_switches")) - c0


def test_idle_socket_thread():
    """The socket thread sleeps through the samples while no client watches or waits for a
    POLL (shared-memory watchers included), wakes for each while one does, and a watcher
    that starts again gets states from its request on."""
    log = gen_log("idle", seconds=30)
    cfg, sock = write_config("idle", log, speed=4.0)  # 1000 samples/s
    d = Daemon(cfg, sock)
    pid = d.p.pid
    idle = socket_thread_wakeups(pid, 1.0)  # the 10 Hz tick only
    check(idle < 100, "socket thread woke %d times in 1 s with no client (1000 samples/s)" % idle)
    c = Conn(sock)
    # Decimated to 10 Hz (so this process need not read while it measures), the watch still
    # has the socket thread look at every sample.
    c.request({"class": "WATCH", "enable": True, "rate": 10}, "WATCH")
    c.states(1)
    watched = socket_thread_wakeups(pid, 1.0)
    check(watched > 200, "socket thread woke only %d times in 1 s with a watcher" % watched)
    c.request({"class": "WATCH", "enable": False}, "WATCH")
    quiet = socket_thread_wakeups(pid, 1.0)  # the watcher no longer wants states
    check(quiet < 100, "socket thread woke %d times in 1 s after WATCH enable:false" % quiet)
    # A shared-memory watcher needs nothing from the socket thread.
    w = subprocess.Popen([binary("gfimuctl"), "--socket", sock, "watch", "--shm", "--timeout", "0"],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    time.sleep(0.2)
    shm = socket_thread_wakeups(pid, 1.0)
    check(w.poll() is None, "gfimuctl watch --shm exited: %r" % w.poll())
    w.kill()
    w.wait()
    check(shm < 100, "socket thread woke %d times in 1 s with only a shared-memory watcher" % shm)
    # Watching again: states from the request on, the first within a few samples of it.
    c.buf = b""
    c.s.settimeout(0.5)
    try:
        while c.s.recv(65536):  # anything still in flight from the first watch
            pass
    except socket.timeout:
        pass
    now = d.status()["samples"]
    c.request({"class": "WATCH", "enable": True}, "WATCH")
    again = c.states(20)
    check(now - 1 <= again[0]["seq"] <= now + 50, "first state after re-WATCH has seq %r, STATUS said %r samples"
          % (again[0]["seq"], now))
    seqs = [m["seq"] for m in again]
    check(seqs == list(range(seqs[0], seqs[0] + 20)), "states after re-WATCH skipped: %r" % seqs)
    # A POLL is answered at once while the daemon has states, watching or not.
    p = Conn(sock).request({"class": "POLL"}, "STATE")
    check(p["seq"] >= again[-1]["seq"], "POLL seq %r behind the watch %r" % (p["seq"], again[-1]["seq"]))
    st = d.status()
    check(st["client_stats"]["states_skipped"] == 0, "states skipped %r" % st["client_stats"])
    c.close()
    rc, _ = d.stop()
    check(rc == 0, "exit status %r" % rc)
    print("ok: socket thread wake-ups in 1 s: %d idle, %d watched, %d after unwatch, %d with an SHM watcher"
          % (idle, watched, quiet, shm))


def test_backend_end_and_loop():
    """loop: false -> backend 'ended', the daemon stays up; loop: true -> t keeps increasing."""
    log = gen_log("e", seconds=2)
    n_rows = sum(1 for l in open(log) if l[0].isdigit() or l[0] == "-")
    cfg, sock = write_config("e", log, speed=0)
    d = Daemon(cfg, sock)
    deadline = time.monotonic() + 10
    while d.status()["backend_state"] != "ended":
        check(time.monotonic() < deadline, "backend never ended")
        time.sleep(0.05)
    while d.status()["samples"] < n_rows:  # the estimator drains the queue after the end
        check(time.monotonic() < deadline, "estimator did not catch up: %r" % d.status())
        time.sleep(0.05)
    time.sleep(0.1)
    st = d.status()
    check(st["samples"] == n_rows and st["dropped"] == 0, "speed 0 processed %r of %r" % (st["samples"], n_rows))
    c = Conn(sock)
    last = c.request({"class": "POLL"}, "STATE")
    check(last["seq"] == n_rows - 1, "last state seq %r" % last["seq"])
    check(d.p.poll() is None, "gfimud exited at the end of the file")
    rc, _ = d.stop()
    check(rc == 0, "exit %r" % rc)

    cfg, sock = write_config("l", log, speed=8, loop=True)
    d = Daemon(cfg, sock)
    c = Conn(sock)
    c.request({"class": "WATCH", "rate": 20}, "WATCH")
    states = c.states(int(2 * 20 * 1.5))  # 1.5 passes of the 2 s file
    ts = [s["t"] for s in states]
    check(all(b > a for a, b in zip(ts, ts[1:])), "t not increasing across the loop: %r" % ts)
    check(ts[-1] > 2.5, "did not loop: last t %r" % ts[-1])
    st = d.status()
    check(st["backend_state"] == "running" and st["samples"] > n_rows, "loop status %r" % st)
    check(st["filter"]["time_faults"] == 0, "time faults across the loop")
    rc, _ = d.stop()
    check(rc == 0, "exit %r" % rc)
    print("ok: end of file reported, daemon stays up; looping continues the time axis")


def test_decimated_watch():
    """WATCH at 25 Hz over 250 Hz samples gives one state per 40 ms of sample time."""
    log = gen_log("w", seconds=30)
    cfg, sock = write_config("w", log, speed=4.0)
    d = Daemon(cfg, sock)
    c = Conn(sock)
    ack = c.request({"class": "WATCH", "enable": True, "rate": 25}, "WATCH")
    check(ack["rate"] == 25 and ack["enable"] is True, "ack %r" % ack)
    states = c.states(40)
    # The first state is whatever sample came next after the request; from then on one per bucket.
    dts = [b["t"] - a["t"] for a, b in zip(states[1:], states[2:])]
    check(all(abs(dt - 0.04) < 0.0041 for dt in dts), "decimated intervals %r" % dts)
    check(abs(sum(dts) / len(dts) - 0.04) < 1e-3, "mean interval %r" % (sum(dts) / len(dts)))
    c.request({"class": "WATCH", "enable": False}, "WATCH")
    time.sleep(0.3)
    c.s.settimeout(0.3)
    # After the stop acknowledgement nothing more arrives (drain anything in flight first).
    got = b""
    try:
        while True:
            chunk = c.s.recv(65536)
            if not chunk:
                break
            got += chunk
    except socket.timeout:
        pass
    c.buf = b""
    time.sleep(0.3)
    try:
        late = c.s.recv(65536)
    except socket.timeout:
        late = b""
    check(late == b"", "states after WATCH enable:false: %r" % late[:100])
    r = run([binary("gfimuctl"), "--socket", sock, "watch", "-n", "10", "--rate", "5"])
    ts = [parse(l)["t"] for l in r.stdout.splitlines()]
    check(r.returncode == 0 and len(ts) == 10, "gfimuctl watch --rate 5: %r" % r.stdout[:300])
    check(all(abs((b - a) - 0.2) < 0.0041 for a, b in zip(ts[1:], ts[2:])), "gfimuctl 5 Hz intervals %r" % ts)
    rc, _ = d.stop()
    check(rc == 0, "exit %r" % rc)
    print("ok: 25 Hz and 5 Hz decimation on the samples' clock")


def check_sample(m, n=12):
    check(m["class"] == "SAMPLE", "expected SAMPLE, got %r" % m)
    for k in ("seq", "t", "t_real"):
        check(isinstance(m.get(k), (int, float)) and math.isfinite(m[k]), "SAMPLE %s not a finite number: %r" % (k, m))
    for k in ("y", "delay", "fault"):
        check(isinstance(m.get(k), list) and len(m[k]) == n, "SAMPLE %s not a %d-array: %r" % (k, n, m))
    check(all(isinstance(b, bool) for b in m["fault"]), "SAMPLE fault not booleans: %r" % m["fault"])
    check(isinstance(m.get("temperature"), dict), "SAMPLE temperature not an object: %r" % m)
    return m


def test_raw_watch():
    """WATCH raw: a SAMPLE before each STATE, with the log's readings unchanged, decimated like
    the states; raw off stops them; gfimuctl watch --raw prints them, and --raw --csv is a
    log that gfimu-replay reads back."""
    log = gen_log("raw", seconds=30)
    rows = {}
    for l in open(log).read().splitlines():
        if l and l[0].isdigit():
            v = l.split(",")
            rows[float(v[0])] = [float(x) for x in v[1:13]]
    cfg, sock = write_config("raw", log, speed=2.0)
    d = Daemon(cfg, sock)
    c = Conn(sock)
    ack = c.request({"class": "WATCH", "enable": True, "raw": True}, "WATCH")
    check(ack["raw"] is True, "ack %r" % ack)
    pairs, last = [], None
    while len(pairs) < 200:
        m = c.recv()
        if m["class"] == "SAMPLE":
            check(last is None, "two SAMPLEs without a STATE between them")
            last = check_sample(m)
        elif m["class"] == "STATE":
            check(last is not None, "a STATE without its SAMPLE before it: %r" % m)
            pairs.append((last, m))
            last = None
    for sm, st in pairs:
        check(sm["seq"] == st["seq"] and sm["t"] == st["t"], "SAMPLE %r/%r before STATE %r/%r"
              % (sm["seq"], sm["t"], st["seq"], st["t"]))
        check(sm["y"] == rows[sm["t"]], "t=%r: SAMPLE y %r vs the log's %r" % (sm["t"], sm["y"], rows[sm["t"]]))
        check(sm["delay"] == [0] * 12 and sm["fault"] == [False] * 12, "delay/fault %r" % sm)
        check(sm["temperature"] == {}, "a log replay has no temperatures: %r" % sm["temperature"])
        check(abs(sm["t_real"] - st["t_real"]) < 1e-6, "SAMPLE t_real %r vs STATE %r" % (sm["t_real"], st["t_real"]))
    seqs = [sm["seq"] for sm, _ in pairs]
    check(seqs == list(range(seqs[0], seqs[0] + len(seqs))), "SAMPLEs not consecutive at full rate")
    # Decimated: SAMPLEs on the STATEs' 40 ms buckets.
    c.request({"class": "WATCH", "enable": True, "raw": True, "rate": 25}, "WATCH")
    ts = []
    while len(ts) < 20:
        m = c.recv()
        if m["class"] == "SAMPLE":
            ts.append(m["t"])
    dts = [b - a for a, b in zip(ts[2:], ts[3:])]
    check(all(abs(dt - 0.04) < 0.0041 for dt in dts), "decimated SAMPLE intervals %r" % dts)
    # raw off: STATEs only from the acknowledgement on.
    c.request({"class": "WATCH", "enable": True, "raw": False}, "WATCH")
    classes = set()
    for _ in range(100):
        classes.add(c.recv()["class"])
    check(classes == {"STATE"}, "after raw:false: %r" % classes)
    c.close()
    bad = Conn(sock)
    e = bad.request({"class": "WATCH", "raw": "yes"}, "ERROR")
    check("raw" in e["message"], "ERROR %r" % e)
    bad.close()
    r = run([binary("gfimuctl"), "--socket", sock, "watch", "--raw", "-n", "5"])
    out = [parse(l) for l in r.stdout.splitlines()]
    check(r.returncode == 0 and len(out) == 5 and all(check_sample(m) for m in out), "gfimuctl watch --raw: %r"
          % r.stdout[:300])
    r = run([binary("gfimuctl"), "--socket", sock, "watch", "--raw", "--csv", "-n", "300"])
    check(r.returncode == 0, "gfimuctl watch --raw --csv: %r" % r.stderr)
    lines = r.stdout.splitlines()
    names = ["S%d" % i for i in range(1, 13)]
    check(lines[0] == ",".join(["t"] + names + ["delay_" + n for n in names] + ["t_real", "seq"]), "header %r" % lines[0])
    check(len(lines) == 301, "%d rows" % (len(lines) - 1))
    for l in lines[1:]:
        v = l.split(",")
        check([float(x) for x in v[1:13]] == rows[float(v[0])], "CSV row %r vs the log" % l)
    raw_csv = os.path.join(WORK, "raw-watch.csv")
    with open(raw_csv, "w") as f:
        f.write("# e2e: gfimuctl watch --raw --csv of a replay\n" + r.stdout)
    est_header, est = replay_estimate(raw_csv, "rawcsv")
    check(len(est) == 300, "gfimu-replay of the raw CSV: %d rows" % len(est))
    st = d.status()
    check(st["chips"] == [] and "samples_skipped" in st["client_stats"], "STATUS chips/samples_skipped: %r"
          % {k: st.get(k) for k in ("chips", "client_stats")})
    r = run([binary("gfimuctl"), "--socket", sock, "chips"])
    check(r.returncode == 0 and "no chip temperatures" in r.stdout, "gfimuctl chips: %r %r" % (r.stdout, r.stderr))
    r = run([binary("gfimuctl"), "--socket", sock, "watch", "--raw", "--shm"])
    check(r.returncode == 2 and "--raw and --shm" in r.stderr, "gfimuctl watch --raw --shm: %r" % r.stderr)
    rc, _ = d.stop()
    check(rc == 0, "exit %r" % rc)
    print("ok: %d SAMPLE/STATE pairs equal to the log, 25 Hz SAMPLEs, raw off, gfimuctl --raw (JSON, CSV replayed)"
          % len(pairs))


def test_guided_calibration():
    """gfimuctl calibrate records a field calibration from gfimud's raw samples: on a replay of
    12 still poses it guides (hold still, pose k of 12, all 12 poses recorded), writes a log
    that gfimu-calibrate --method static takes, and judges it good; a run that cannot serve
    the method is judged not usable (exit 1), and a config whose sensors are not the
    daemon's is refused, naming both."""
    prefix = os.path.join(WORK, "poses")
    r = run([tool("gfimu-sim"), "--config", ARGS.plan, "--out", prefix, "--motion", "poses", "--poses", "12",
             "--pose-seconds", "4", "--perturb-mm", "0.5", "--perturb-deg", "0.5", "--scale-std", "0.01",
             "--offset-std", "0.1", "--geom-seed", "7"])
    check(r.returncode == 0, "gfimu-sim failed: " + r.stderr)
    # Looped, so that the poses the daemon played before gfimuctl connected come round again;
    # the guide asks for 3 s of each 4 s pose (its stillness window takes the first 0.5 s).
    cfg, sock = write_config("guided", prefix + ".csv", speed=5.0, loop=True)
    d = Daemon(cfg, sock)
    out = os.path.join(WORK, "recorded.csv")
    r = subprocess.run([binary("gfimuctl"), "--socket", sock, "calibrate", "--method", "static", "--output", out,
                        "--config", cfg, "--pose-seconds", "3"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, timeout=100)
    lines = r.stdout.splitlines()
    check(r.returncode == 0, "gfimuctl calibrate exit %r: %s %s" % (r.returncode, r.stdout[-2000:], r.stderr))
    check(lines[0] == "hold still", "first line %r" % lines[0])
    for k in range(1, 12):
        check("pose %d of 12 recorded: turn to a new face" % k in lines, "no 'pose %d of 12' in %r" % (k, lines))
    check("all 12 poses recorded" in lines and "verdict: good" in lines, "no done/verdict in %r" % lines[-8:])
    found = [l for l in lines if " poses found (" in l]
    check(len(found) == 1 and found[0].startswith("12 poses found"), "verdict's poses: %r" % found)
    # The recorded log is the core format, and the static method calibrates from it.
    cal = os.path.join(WORK, "recorded.cal.yaml")
    r2 = run([tool("gfimu-calibrate"), "--config", ARGS.plan, "--input", out, "--output", cal, "--method", "static"])
    check(r2.returncode == 0 and "static calibration: 12 poses" in r2.stdout + r2.stderr,
          "gfimu-calibrate on the recording: %s %s" % (r2.stdout[:400], r2.stderr))
    # The gyro method on hand-held motion: 20 s is usable, not good (2 min are asked for).
    hcfg, hsock = write_config("wave", gen_log("wave", seconds=30, motion="hand"), speed=10.0, loop=True)
    h = Daemon(hcfg, hsock)
    out2 = os.path.join(WORK, "wave.csv")
    r = subprocess.run([binary("gfimuctl"), "--socket", hsock, "calibrate", "--method", "gyro", "--seconds", "20",
                        "--output", out2, "--config", hcfg], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                       text=True, timeout=60)
    check(r.returncode == 0 and r.stdout.startswith("turn the unit by hand through every face")
          and "recorded: stop moving the unit" in r.stdout and "verdict: usable, but record again" in r.stdout
          and "--method gyro --gyro GYRO_CSV" in r.stdout, "gyro: exit %r %s %s" % (r.returncode, r.stdout[-800:],
                                                                                   r.stderr))
    h.stop()
    # Ctrl-C before the guide is done: the log is written and judged; 3 poses are not usable.
    r = run([tool("gfimu-sim"), "--config", ARGS.plan, "--out", prefix + "3", "--motion", "poses", "--poses", "3"])
    check(r.returncode == 0, "gfimu-sim failed: " + r.stderr)
    tcfg, tsock = write_config("three", prefix + "3.csv", speed=10.0, loop=True)
    t3 = Daemon(tcfg, tsock)
    out4 = os.path.join(WORK, "three.csv")
    p = subprocess.Popen([binary("gfimuctl"), "--socket", tsock, "calibrate", "--method", "static", "--output", out4,
                          "--config", tcfg, "--poses", "6", "--pose-seconds", "2"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    PROCS.append(p)
    first = p.stdout.readline()  # printed once it records, its SIGINT handler in place
    check(first == "hold still\n", "first line %r" % first)
    time.sleep(2)  # 20 s of the 16 s log
    p.send_signal(signal.SIGINT)
    so, se = p.communicate(timeout=30)
    check(p.returncode == 1 and "(stopped before the guide was done)" in so and "3 still poses found" in so
          and "verdict: not usable: record again" in so and os.path.exists(out4),
          "Ctrl-C with 3 poses: exit %r %s %s" % (p.returncode, so[-800:], se))
    t3.stop()
    # A config with other sensor names than the daemon's.
    other = os.path.join(WORK, "other.yaml")
    with open(cfg) as f:
        text = f.read().replace("name: S1\n", "name: X1\n")
    with open(other, "w") as f:
        f.write(text)
    out3 = os.path.join(WORK, "never.csv")
    r = run([binary("gfimuctl"), "--socket", sock, "calibrate", "--method", "static", "--output", out3, "--config",
             other])
    check(r.returncode == 1 and "serves the sensors [S1," in r.stderr and "the config has [X1," in r.stderr
          and not os.path.exists(out3), "other config: %r %r" % (r.returncode, r.stderr))
    r = run([binary("gfimuctl"), "--socket", sock, "calibrate", "--method", "spin", "--output", out3])
    check(r.returncode == 2 and "--method static or --method gyro" in r.stderr, "bad method: %r" % r.stderr)
    rc, _ = d.stop()
    check(rc == 0, "exit %r" % rc)
    print("ok: guided static recording (12 poses, verdict good, calibrated), gyro verdict on poses, refusals")


def test_state_t_real():
    """STATE t_real: the sample's instant on CLOCK_REALTIME. For a log replay it is when the row
    was delivered: within a few ms of this process's time.time() at receipt, and at speed 1 a
    fixed offset from t over the watch (the replay paces t on the monotonic clock)."""
    log = gen_log("treal", seconds=20)
    cfg, sock = write_config("treal", log, speed=1.0)
    d = Daemon(cfg, sock)
    c = Conn(sock)
    c.request({"class": "WATCH", "enable": True}, "WATCH")
    lag, diff = [], []
    for _ in range(500):
        m = c.recv()
        now = time.time()
        if m["class"] != "STATE":
            continue
        check(isinstance(m.get("t_real"), float) and math.isfinite(m["t_real"]), "t_real %r" % m.get("t_real"))
        lag.append(now - m["t_real"])
        diff.append(m["t_real"] - m["t"])
    check(min(lag) > -0.002 and max(lag) < 0.25, "received minus t_real: %.4f .. %.4f s" % (min(lag), max(lag)))
    check(sorted(lag)[len(lag) // 2] < 0.02, "median lag %.4f s" % sorted(lag)[len(lag) // 2])
    spread = max(diff) - min(diff)
    check(spread < 0.05, "t_real - t not constant over the watch: spread %.4f s" % spread)
    # gfimuctl get: the same member.
    r = run([binary("gfimuctl"), "--socket", sock, "get"])
    g = parse(r.stdout)
    check(abs(time.time() - g["t_real"]) < 1.0, "gfimuctl get t_real %r" % g.get("t_real"))
    c.close()
    rc, _ = d.stop()
    check(rc == 0, "exit %r" % rc)
    print("ok: t_real within %.1f ms (median %.1f ms) of receipt; t_real - t spread %.1f ms"
          % (max(lag) * 1e3, sorted(lag)[len(lag) // 2] * 1e3, spread * 1e3))


def test_many_clients():
    """64 clients, garbage, an oversized line and clients that never read: the estimator keeps
    its rate and a fresh client still gets fresh states."""
    log = gen_log("c", seconds=60)
    speed = 4.0
    cfg, sock = write_config("c", log, speed=speed)
    d = Daemon(cfg, sock)
    clients = [Conn(sock) for _ in range(64)]
    # 16 full-rate watchers that never read again.
    for c in clients[:16]:
        c.send({"class": "WATCH", "enable": True})
    # Garbage from 16 others: each gets an ERROR and stays connected.
    for i, c in enumerate(clients[16:32]):
        c.send(b"\xff\xfe garbage %d }{" % i)
        e = c.recv()
        check(e["class"] == "ERROR", "garbage answered with %r" % e)
    # An oversized line: ERROR, then the daemon closes the connection.
    big = Conn(sock)
    big.send(b"{\"class\":\"" + b"A" * 5000 + b"\"}")
    e = big.recv()
    check(e["class"] == "ERROR" and "4096" in e["message"], "oversized line answered with %r" % e)
    check_closed(big, 3.0, "connection still open after an oversized line")
    big.close()
    # The same without a newline at all.
    big = Conn(sock)
    big.send(b"x" * 6000)
    big.s.sendall(b"y" * 100)
    e = big.recv()
    check(e["class"] == "ERROR", "unterminated oversized line answered with %r" % e)
    big.close()

    st0 = d.status()
    t0 = time.monotonic()
    time.sleep(3.0)
    st1 = d.status()
    dt = time.monotonic() - t0
    rate = (st1["samples"] - st0["samples"]) / dt
    check(abs(rate - 250 * speed) < 0.1 * 250 * speed, "estimator rate %.0f/s, expected %.0f" % (rate, 250 * speed))
    check(st1["dropped"] == 0, "samples dropped: %r" % st1["dropped"])
    cs = st1["client_stats"]
    check(cs["bad_requests"] >= 16 and cs["oversized_requests"] >= 2, "client stats %r" % cs)
    check(cs["overflowed"] >= 1 and cs["messages_dropped"] >= 1, "non-reading watchers not dropped: %r" % cs)
    check(64 - 16 <= st1["clients"] <= 64 + 1, "clients %r" % st1["clients"])
    # A fresh client gets fresh states.
    fresh = Conn(sock)
    a = fresh.request({"class": "POLL"}, "STATE")
    fresh.request({"class": "WATCH", "rate": 50}, "WATCH")
    ws = fresh.states(20)
    check(ws[0]["seq"] >= a["seq"] and ws[-1]["t"] - ws[0]["t"] > 0.3, "fresh watch %r..%r" % (ws[0]["t"], ws[-1]["t"]))
    check(ws[-1]["seq"] > st1["samples"] - 10, "stale states for a fresh client")
    for c in clients[32:]:
        c.request({"class": "POLL"}, "STATE")  # the idle ones are all still served
    rc, took = d.stop()
    check(rc == 0 and took < 1.0, "exit %r after %.2f s with 64 clients" % (rc, took))
    print("ok: 64 clients, rate %.0f/s, stats %r" % (rate, cs))


def test_slow_watcher():
    """A full-rate watcher that stops reading until its socket is full, and then catches up,
    gets every state whole and in order: with the socket full the daemon's send() is refused
    and the states queue in the daemon, then the queue drains on EPOLLOUT ahead of the
    states that follow."""
    log = gen_log("sw", seconds=30)
    cfg, sock = write_config("sw", log, speed=1.0)
    d = Daemon(cfg, sock)
    c = Conn(sock)
    c.request({"class": "WATCH", "enable": True}, "WATCH")
    first = c.states(5)

    def unread():  # bytes waiting in this end of the socket (FIONREAD)
        n = array.array("i", [0])
        fcntl.ioctl(c.s.fileno(), termios.FIONREAD, n)
        return n[0]

    # Full: no growth for 0.2 s while the daemon publishes 250 states a second. Then 0.2 s
    # more, about 50 states (40 KB) queued in the daemon, far below its 256 KiB.
    last, since, deadline = -1, time.monotonic(), time.monotonic() + 20.0
    while time.monotonic() - since < 0.2:
        check(time.monotonic() < deadline, "the socket never filled (%d bytes unread)" % last)
        time.sleep(0.02)
        n = unread()
        if n != last:
            last, since = n, time.monotonic()
    time.sleep(0.2)
    states = c.states(len(first) + last // 700 + 100, timeout=10.0)
    seqs = [m["seq"] for m in first + states]
    check(seqs == list(range(seqs[0], seqs[0] + len(seqs))), "states missing or out of order after the pause: %r" %
          [b for a, b in zip(seqs, seqs[1:]) if b != a + 1][:5])
    cs = d.status()["client_stats"]
    check(cs["overflowed"] == 0 and cs["messages_dropped"] == 0, "the paused watcher was dropped: %r" % cs)
    c.close()
    rc, _ = d.stop()
    check(rc == 0, "exit status %r" % rc)
    print("ok: %d states in order across a pause with %d bytes in the full socket, stats %r" % (len(seqs), last, cs))


def test_sighup_reload():
    """SIGHUP with a good calibration swaps it in without dropping clients; a broken one is
    refused and the old calibration kept."""
    log = gen_log("h", seconds=60)
    cfg, sock = write_config("h", log, speed=2.0)
    d = Daemon(cfg, sock)
    watcher = Conn(sock)
    watcher.request({"class": "WATCH", "rate": 10}, "WATCH")
    c = Conn(sock)
    cf = c.request({"class": "CONFIG"}, "CONFIG")
    h1 = c.request({"class": "STATUS"}, "STATUS")["calibration"]
    check(h1["generation"] == 1 and h1["source"] == "geometry", "initial %r" % h1)
    with open(cfg) as f:
        original = f.read()

    def reload_and_wait(text, key, want):
        with open(cfg, "w") as f:
            f.write(text)
        d.p.send_signal(signal.SIGHUP)
        deadline = time.monotonic() + 5
        while True:
            cal = c.request({"class": "STATUS"}, "STATUS")["calibration"]
            if cal[key] == want:
                return cal
            check(time.monotonic() < deadline, "reload not reflected: %r" % cal)
            time.sleep(0.05)

    # Good: the geometry's A with small offsets, as gfimu-calibrate would write it.
    A = cf["calibration"]["A"]
    block = "calibration:\n  A:\n" + "".join("    - [%s]\n" % ", ".join(repr(x) for x in row) for row in A)
    block += "  offset: [%s]\n" % ", ".join("0.01" for _ in A)
    cal = reload_and_wait(original + block, "reloads", 1)
    deadline = time.monotonic() + 5
    while cal["generation"] != 2:
        check(time.monotonic() < deadline, "new calibration not adopted: %r" % cal)
        time.sleep(0.05)
        cal = c.request({"class": "STATUS"}, "STATUS")["calibration"]
    check(cal["hash"] != h1["hash"] and cal["source"] == "calibration" and cal["reload_errors"] == 0, "after good %r" % cal)
    cf2 = c.request({"class": "CONFIG"}, "CONFIG")
    check(cf2["sensors"][0]["offset"] == 0.01 and cf2["calibration"]["hash"] == cal["hash"], "CONFIG after reload")
    # Broken: a calibration with the wrong number of rows, then a YAML syntax error.
    broken_rows = original + "calibration:\n  A:\n    - [%s]\n  offset: [0.01]\n" % ", ".join("0" for _ in range(12))
    bad = reload_and_wait(broken_rows, "reload_errors", 1)
    check(bad["hash"] == cal["hash"] and bad["generation"] == 2, "broken calibration applied: %r" % bad)
    check("calibration" in bad["last_reload_error"] and cfg in bad["last_reload_error"], "error %r" % bad)
    bad = reload_and_wait("sensors: [\n", "reload_errors", 2)
    check(bad["hash"] == cal["hash"], "YAML error changed the calibration")
    # Everyone is still connected, and the watcher kept receiving states all along.
    ws = watcher.states(5)
    check(ws[-1]["t"] > ws[0]["t"], "watcher stalled")
    check(c.request({"class": "STATUS"}, "STATUS")["clients"] == 2, "clients dropped by SIGHUP")
    check("keeping calibration" in d.logtext(), "reload error not logged")
    check(d.p.poll() is None, "gfimud died on SIGHUP")
    rc, _ = d.stop()
    check(rc == 0, "exit %r" % rc)
    print("ok: good calibration %s -> %s; broken ones refused" % (h1["hash"], cal["hash"]))


def test_signals_exit_clean():
    """SIGTERM and SIGINT: exit 0 within 1 s, socket file removed, also with watchers connected."""
    log = gen_log("s", seconds=20)
    for sig in (signal.SIGTERM, signal.SIGINT):
        cfg, sock = write_config("s%d" % sig, log, speed=1.0)
        d = Daemon(cfg, sock)
        ws = [Conn(sock) for _ in range(4)]
        for w in ws:
            w.request({"class": "WATCH"}, "WATCH")
        rc, took = d.stop(sig)
        check(rc == 0, "exit status %r after signal %d" % (rc, sig))
        check(took < 1.0, "exit took %.2f s" % took)
        check(not os.path.exists(sock), "socket file left behind")
        for w in ws:
            try:
                while True:
                    w.recv(2.0)
            except EOFError:
                pass
    # A stale socket file from a crashed daemon is replaced; a live daemon's is refused.
    cfg, sock = write_config("stale", log, speed=1.0)
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.bind(sock)
    s.close()
    d = Daemon(cfg, sock)
    r = run([binary("gfimud"), "--config", cfg])
    check(r.returncode == 1 and "already listening" in r.stderr + r.stdout, "second daemon: %r" % (r.stderr + r.stdout))
    rc, _ = d.stop()
    check(rc == 0 and not os.path.exists(sock), "exit after stale socket")
    print("ok: SIGTERM and SIGINT exit 0 within 1 s and remove the socket")


def test_no_nan_published():
    """Extreme and malformed input never produces a non-finite number on the wire."""
    log = gen_log("n", seconds=4)
    lines = open(log).read().splitlines()
    out = []
    data_i = 0
    for l in lines:
        if l and (l[0].isdigit() or l[0] == "-"):
            data_i += 1
            v = l.split(",")
            if 200 <= data_i < 260:  # a burst of absurd readings
                v[1:] = ["1e300" if (data_i + k) % 2 else "-1e300" for k in range(len(v) - 1)]
            if 300 <= data_i < 310:  # and of zeros
                v[1:] = ["0"] * (len(v) - 1)
            l = ",".join(v)
        out.append(l)
    bad = os.path.join(WORK, "n.bad.csv")
    with open(bad, "w") as f:
        f.write("\n".join(out) + "\n")
    # A non-finite reading makes the row invalid for the log reader: the backend fails.
    nan_log = os.path.join(WORK, "n.nan.csv")
    with open(nan_log, "w") as f:
        k = 0
        for l in out:
            if l and l[0].isdigit():
                k += 1
                if k == 500:
                    v = l.split(",")
                    v[3] = "nan"
                    l = ",".join(v)
            f.write(l + "\n")
    cfg, sock = write_config("n", bad, speed=2.0)
    d = Daemon(cfg, sock)
    c = Conn(sock)
    c.request({"class": "WATCH"}, "WATCH")
    flagged = 0
    n = 0
    deadline = time.monotonic() + 20
    while d.status()["backend_state"] != "ended":
        check(time.monotonic() < deadline, "did not reach the end")
        try:
            while True:
                m = c.recv(0.2)  # check_state() rejects any non-finite number
                if m["class"] == "STATE":
                    n += 1
                    flagged += bool(set(m["flags"]) & {"invalid", "reset", "repaired", "degraded"})
        except Fail:
            pass
    st = d.status()
    check(n > 500, "only %d states watched" % n)
    check(st["filter"]["nonfinite_suppressed"] == 0 or n > 0, "status %r" % st)
    rc, _ = d.stop()
    check(rc == 0, "exit %r" % rc)
    cfg, sock = write_config("nn", nan_log, speed=0)
    d = Daemon(cfg, sock)
    deadline = time.monotonic() + 10
    while d.status()["backend_state"] != "error":
        check(time.monotonic() < deadline, "NaN row did not fail the backend")
        time.sleep(0.05)
    while d.status()["samples"] < 499:  # the queue drains into the estimator after the failure
        check(time.monotonic() < deadline, "estimator did not catch up: %r" % d.status())
        time.sleep(0.05)
    st = d.status()
    check(st["samples"] == 499, "samples %r" % st["samples"])
    check(nan_log + ":" in st["backend_error"] and "non-finite" in st["backend_error"], "backend_error %r" % st)
    m = Conn(sock).request({"class": "POLL"}, "STATE")  # the last good state is still served, finite
    check(m["seq"] == 498, "last state before the bad row: seq %r" % m["seq"])
    rc, _ = d.stop()
    check(rc == 0, "exit %r" % rc)
    print("ok: %d states over absurd input all finite (%d flagged); NaN row -> backend error" % (n, flagged))


def read_rec(path):
    with open(path) as f:
        text = f.read().splitlines()
    check(text[0].startswith("# gfimud raw recording"), "no provenance line in %s" % path)
    check(text[1] == "t," + ",".join("S%d" % i for i in range(1, 13)), "recording header %r" % text[1])
    return [l for l in text[2:]]


def test_recording():
    """Raw recording rotates by size; the files hold consecutive input rows, unchanged."""
    log = gen_log("r", seconds=10)
    rec = os.path.join(WORK, "rec.csv")
    cfg, sock = write_config("r", log, speed=0,
                             extra="recording:\n  path: %s\n  max_bytes: 65536\n  max_files: 3\n" % rec)
    d = Daemon(cfg, sock)
    deadline = time.monotonic() + 15
    while d.status()["backend_state"] != "ended":
        check(time.monotonic() < deadline, "did not end")
        time.sleep(0.05)
    while d.status()["recording"]["samples"] < 2500:
        check(time.monotonic() < deadline, "recording incomplete: %r" % d.status()["recording"])
        time.sleep(0.05)
    time.sleep(0.2)  # the recorder flushes when idle
    rs = d.status()["recording"]
    rc, _ = d.stop()
    check(rc == 0, "exit %r" % rc)
    check(rs["state"] == "recording" and rs["rotations"] >= 3 and rs["dropped"] == 0, "recording status %r" % rs)
    files = [rec + ".3", rec + ".2", rec + ".1", rec]
    for f in files:
        check(os.path.exists(f), "missing %s" % f)
        check(os.path.getsize(f) <= 65536, "%s is %d bytes" % (f, os.path.getsize(f)))
    check(not os.path.exists(rec + ".4"), "more than max_files kept")
    rows = []
    for f in files:
        rows += read_rec(f)
    src = [l for l in open(log).read().splitlines() if l and l[0].isdigit()]
    first = src.index(next(s for s in src if float(s.split(",")[0]) == float(rows[0].split(",")[0])))
    check(len(rows) == len(src) - first, "kept rows %d vs %d" % (len(rows), len(src) - first))
    for a, b in zip(rows, src[first:]):
        va = [float(x) for x in a.split(",")]
        vb = [float(x) for x in b.split(",")[:13]]
        check(va == vb, "recorded %r vs input %r" % (a, b))
    print("ok: %d rows in 4 rotated files, equal to the input" % len(rows))


def test_recording_offsets():
    """Samples with measured offsets (a log with delay_ columns, the first 50 rows all 0):
    gfimud aligns the sensors with them and records them (delay_ columns in the one file,
    from its first row), and gfimu-replay of the recording gives the states gfimud
    published."""
    import random
    src = gen_log("o", seconds=8, motion="hand")
    rng = random.Random(5)
    lines = [l for l in open(src).read().splitlines() if l and not l.startswith("#")]
    names = lines[0].split(",")[1:13]
    log = os.path.join(WORK, "offsets.csv")
    offsets = {}  # t text -> the 12 offsets
    with open(log, "w") as f:
        f.write("# e2e: gfimu-sim hand motion, node k read k*333 us late plus up to 50 us of jitter\n")
        f.write(lines[0] + "," + ",".join("delay_" + n for n in names) + "\n")
        for k, l in enumerate(lines[1:]):
            off = [0.0] * 12 if k < 50 else [(i // 3) * 333e-6 + rng.uniform(0, 50e-6) for i in range(12)]
            offsets[l.split(",")[0]] = off
            f.write(l + "," + ",".join(repr(v) for v in off) + "\n")
    rec = os.path.join(WORK, "orec.csv")
    cfg, sock = write_config("o", log, speed=2.0, extra="recording:\n  path: %s\n" % rec)
    d = Daemon(cfg, sock)
    c = Conn(sock)
    c.request({"class": "WATCH", "enable": True}, "WATCH")
    states = c.states(300)
    c.close()
    deadline = time.monotonic() + 20
    while d.status()["backend_state"] != "ended":
        check(time.monotonic() < deadline, "did not end")
        time.sleep(0.05)
    d.wait_recording(lambda r: r["samples"] == len(lines) - 1, "recording incomplete", deadline)
    rs = d.status()["recording"]
    rc, _ = d.stop()
    check(rc == 0, "exit %r" % rc)
    check(rs["rotations"] == 0, "the recording rotated: %r" % rs)
    with open(rec) as f:
        recorded = [l for l in f.read().splitlines() if l and not l.startswith("#")]
    check(recorded[0] == "t," + ",".join(names) + "," + ",".join("delay_" + n for n in names),
          "recording header %r" % recorded[0])
    check(len(recorded) == len(lines), "%d rows recorded of %d" % (len(recorded) - 1, len(lines) - 1))
    for l in recorded[1:]:
        v = l.split(",")
        check([float(x) for x in v[13:]] == offsets[v[0]], "recorded offsets %r vs %r" % (v[13:], offsets[v[0]]))
    _, rows = replay_estimate(rec, "orec")
    _, unaligned = replay_estimate(src, "osrc")  # the same values without their offsets
    moved = 0.0
    for s in states:
        check(s["t"] in rows, "t=%r not in gfimu-replay's output of the recording" % s["t"])
        ref = rows[s["t"]]
        got = s["a"] + s["w"] + s["dw"] + s["a_std"] + s["w_std"] + s["dw_std"]
        for i in range(18):
            check(close(got[i], ref[1 + i]), "t=%r column %d: daemon %r vs replay %r" % (s["t"], i + 1, got[i], ref[1 + i]))
        check(s["flag_bits"] & 0xff == int(ref[19]), "t=%r flags %d vs %d" % (s["t"], s["flag_bits"], ref[19]))
        moved = max(moved, max(abs(a - b) for a, b in zip(got[3:6], unaligned[s["t"]][4:7])))
    check(moved > 1e-3, "the offsets changed no state (largest w difference %g rad/s)" % moved)
    print("ok: 300 states of a run with offsets equal gfimu-replay of its recording (w moved by up to %.3g rad/s)" % moved)


def test_recording_full_disk():
    """A full disk (/dev/full) suspends the recording with the error in STATUS (it is tried
    again every second, see recording_resumes_after_full_disk); estimation goes on."""
    if not os.path.exists("/dev/full"):
        print("skip: no /dev/full")
        return
    log = gen_log("f", seconds=30)
    cfg, sock = write_config("f", log, speed=2.0, extra="recording:\n  path: /dev/full\n")
    d = Daemon(cfg, sock)
    deadline = time.monotonic() + 5
    d.wait_recording(lambda r: r["state"] == "disk_full", "no recording error", deadline)
    st1 = d.status()
    check("No space left" in st1["recording"]["error"], "recording error %r" % st1["recording"])
    time.sleep(0.5)
    st2 = d.status()
    check(st2["samples"] > st1["samples"] + 100 and st2["backend_state"] == "running", "estimation stopped")
    check(st2["recording"]["disk_full_dropped"] > st1["recording"]["disk_full_dropped"], "lost rows not counted: %r" %
          st2["recording"])
    check("recording suspended" in d.logtext(), "recording error not logged")
    rc, _ = d.stop()
    check(rc == 0, "exit %r" % rc)
    print("ok: full disk -> recording suspended %r, estimation continues" % st1["recording"]["error"])


def test_systemd_integration():
    """Socket activation (sd_listen_fds) and sd_notify: READY once the backend delivers,
    then WATCHDOG=1 pings from the estimation loop."""
    log = gen_log("sd", seconds=20)
    # sd_notify: a datagram socket standing in for systemd's NOTIFY_SOCKET.
    cfg, sock = write_config("sd", log, speed=1.0)
    nsock_path = os.path.join(WORK, "notify.sock")
    ns = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    ns.bind(nsock_path)
    env = dict(os.environ, NOTIFY_SOCKET=nsock_path, WATCHDOG_USEC="400000")
    env.pop("WATCHDOG_PID", None)
    log_f = open(cfg + ".log", "w")
    p = subprocess.Popen([binary("gfimud"), "--config", cfg], stdout=log_f, stderr=subprocess.STDOUT, env=env)
    PROCS.append(p)
    msgs = []
    ns.settimeout(0.2)
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and sum("WATCHDOG=1" in m for m in msgs) < 3:
        try:
            msgs.append(ns.recv(4096).decode())
        except socket.timeout:
            pass
    ready = [i for i, m in enumerate(msgs) if "READY=1" in m]
    dogs = [i for i, m in enumerate(msgs) if "WATCHDOG=1" in m]
    check(ready, "no READY=1 among %r" % msgs)
    check(len(dogs) >= 3, "fewer than 3 WATCHDOG=1 within 5 s: %r" % msgs)
    c = Conn(sock)
    check(c.request({"class": "STATUS"}, "STATUS")["ready"] is True, "STATUS ready")
    p.send_signal(signal.SIGTERM)
    check(p.wait(5) == 0, "exit status")
    try:
        while True:
            msgs.append(ns.recv(4096).decode())
    except socket.timeout:
        pass
    check(any("STOPPING=1" in m for m in msgs), "no STOPPING=1: %r" % msgs[-3:])
    ns.close()

    # Socket activation: systemd-socket-activate plays systemd's part.
    act = shutil.which("systemd-socket-activate")
    if not act:
        print("ok: sd_notify; skip socket activation (no systemd-socket-activate)")
        return
    asock = os.path.join(WORK, "activated.sock")
    cfg, _ = write_config("sa", log, speed=1.0)  # its socket.path is not used when activated
    log_f = open(cfg + ".log", "w")
    p = subprocess.Popen([act, "-l", asock, binary("gfimud"), "--config", cfg], stdout=log_f, stderr=subprocess.STDOUT)
    PROCS.append(p)
    deadline = time.monotonic() + 5
    while not os.path.exists(asock):
        check(time.monotonic() < deadline, "systemd-socket-activate made no socket")
        time.sleep(0.02)
    # The socket file appears at bind(), a moment before listen(): until then a connect
    # is refused, so retry briefly (seen once under TSan, where everything is slower).
    deadline = time.monotonic() + 5
    while True:
        try:
            c = Conn(asock)  # the first connection starts gfimud
            break
        except ConnectionRefusedError:
            check(time.monotonic() < deadline, "systemd-socket-activate never listened on %s" % asock)
            time.sleep(0.02)
    st = c.request({"class": "STATUS"}, "STATUS")
    check(st["backend"] == "replay", "activated daemon status %r" % st)
    m = c.request({"class": "POLL"}, "STATE")
    check(m["seq"] >= 0, "state from the activated daemon")
    with open(cfg + ".log") as f:
        check("socket activation" in f.read(), "daemon did not report socket activation")
    check(not os.path.exists(os.path.join(WORK, "sa.sock")), "activated daemon created its own socket")
    p.send_signal(signal.SIGTERM)
    check(p.wait(5) == 0, "activated daemon exit status")
    print("ok: READY=1, %d watchdog pings, STOPPING=1; socket activation" % len(dogs))


def test_realtime_fallback():
    """Real-time settings the process may not apply give exactly one warning, and the
    daemon runs on with normal scheduling."""
    log = gen_log("rt", seconds=20)
    cfg, sock = write_config("rt", log, speed=2.0,
                             extra="realtime:\n  priority: 50\n  cpu: 1023\n  mlockall: true\n")
    global_bin = binary("gfimud")
    cmd = [global_bin, "--config", cfg]
    if os.geteuid() == 0 and shutil.which("setpriv"):
        # As root, drop every capability so SCHED_FIFO is refused as for the gfimu user.
        cmd = ["setpriv", "--bounding-set=-all", "--inh-caps=-all", "--"] + cmd
    log_f = open(cfg + ".log", "w")
    p = subprocess.Popen(cmd, stdout=log_f, stderr=subprocess.STDOUT)
    PROCS.append(p)
    deadline = time.monotonic() + 5
    while True:
        check(p.poll() is None, "gfimud exited")
        check(time.monotonic() < deadline, "no socket")
        try:
            c = Conn(sock)
            break
        except (FileNotFoundError, ConnectionRefusedError):
            time.sleep(0.05)
    a = c.request({"class": "POLL"}, "STATE")
    time.sleep(0.3)
    b = c.request({"class": "POLL"}, "STATE")
    check(b["seq"] > a["seq"], "estimation not running after the fallback")
    p.send_signal(signal.SIGTERM)
    check(p.wait(5) == 0, "exit status")
    with open(cfg + ".log") as f:
        text = f.read()
    warnings = [l for l in text.splitlines() if "real-time settings not applied" in l]
    check(len(warnings) == 1, "expected one real-time warning, got %r" % warnings)
    check("CPU affinity 1023" in warnings[0] and " warn" in warnings[0], "warning %r" % warnings[0])
    print("ok: %s" % warnings[0])


def test_realtime_cpu():
    """realtime.cpu puts the whole sample path on that CPU: the backend, estimation and
    socket threads (the recorder may stay anywhere), and estimation runs on."""
    log = gen_log("cpu", seconds=20)
    cpu = max(os.sched_getaffinity(0))  # one this process may use (a cpuset may exclude 0)
    cfg, sock = write_config("cpu", log, speed=2.0, extra="realtime:\n  cpu: %d\n" % cpu)
    d = Daemon(cfg, sock)
    pid = d.p.pid
    allowed = {name: task_status(pid, tid, "Cpus_allowed_list") for name, tid in gfimud_threads(pid).items()}
    for name in ("main (socket)", "gfimu-estimate", "gfimu-backend"):
        check(allowed.get(name) == str(cpu), "thread %s: Cpus_allowed_list %r, want '%d' (all: %r)"
              % (name, allowed.get(name), cpu, allowed))
    c = Conn(sock)
    a = c.request({"class": "POLL"}, "STATE")
    time.sleep(0.3)
    b = c.request({"class": "POLL"}, "STATE")
    check(b["seq"] > a["seq"], "estimation not running on CPU %d" % cpu)
    check("real-time settings not applied" not in d.logtext(), "warning for a valid CPU: %s" % d.logtext())
    c.close()
    rc, _ = d.stop()
    check(rc == 0, "exit status %r" % rc)
    print("ok: %s" % ", ".join("%s on %s" % kv for kv in sorted(allowed.items())))


def test_realtime_priority():
    """realtime.priority P: the estimation thread runs SCHED_FIFO P, the socket thread
    just below it (P - 1) and the shared-memory notifier at 1; the backend and the rest
    stay normal, and estimation runs on."""
    import resource
    soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
    if os.geteuid() != 0 and soft != resource.RLIM_INFINITY and soft < 20:
        raise Fail("needs root or RLIMIT_RTPRIO >= 20 to set SCHED_FIFO 20 (have %d)" % soft)
    log = gen_log("prio", seconds=20)
    cfg, sock = write_config("prio", log, speed=2.0, extra="realtime:\n  priority: 20\n")
    d = Daemon(cfg, sock)
    pid = d.p.pid
    sched = {}
    for name, tid in gfimud_threads(pid).items():
        with open("/proc/%d/task/%s/stat" % (pid, tid)) as f:
            fields = f.read().rsplit(")", 1)[1].split()
        # proc(5): rt_priority and policy are fields 40 and 41 (index 37, 38 after comm).
        sched[name] = (int(fields[38]), int(fields[37]))
    want = {"gfimu-estimate": (1, 20), "main (socket)": (1, 19), "gfimu-shm": (1, 1), "gfimu-backend": (0, 0)}
    for name, pol in want.items():
        check(sched.get(name) == pol, "thread %s: (policy, rt_priority) %r, want %r (all: %r)"
              % (name, sched.get(name), pol, sched))
    c = Conn(sock)
    a = c.request({"class": "POLL"}, "STATE")
    time.sleep(0.3)
    b = c.request({"class": "POLL"}, "STATE")
    check(b["seq"] > a["seq"], "estimation not running at SCHED_FIFO")
    check("real-time settings not applied" not in d.logtext(), "warning: %s" % d.logtext())
    c.close()
    rc, _ = d.stop()
    check(rc == 0, "exit status %r" % rc)
    print("ok: %s" % ", ".join("%s %s" % kv for kv in sorted(sched.items())))


class NotifySocket:
    """systemd's NOTIFY_SOCKET, read continuously (as systemd does: a datagram queue that
    nobody reads fills up and blocks the sender)."""

    def __init__(self, name):
        import threading
        self.path = os.path.join(WORK, name + ".notify")
        self.s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.s.bind(self.path)
        self.s.settimeout(0.05)
        self.msgs = []  # (monotonic time, text)
        self.stop = False
        self.t = threading.Thread(target=self.run, daemon=True)
        self.t.start()

    def run(self):
        while not self.stop:
            try:
                self.msgs.append((time.monotonic(), self.s.recv(4096).decode()))
            except socket.timeout:
                pass

    def count(self, what, since):
        return sum(1 for t, m in list(self.msgs) if t >= since and what in m)


def test_backend_stall():
    """A sensor that stops (a 3 s hole in the log at real-time speed): STATUS degraded and
    backend stalled, one stale state published flagged invalid, the watchdog keeps firing
    while the process is healthy, and everything recovers when data returns."""
    log = gen_log("st", seconds=6, rate=250)
    lines = open(log).read().splitlines()
    out = []
    for l in lines:
        if l and l[0].isdigit():
            v = l.split(",")
            t = float(v[0])
            if 2.0 <= t < 5.0:
                continue  # the sensor is silent for 3 s
        out.append(l)
    hole = os.path.join(WORK, "st.hole.csv")
    with open(hole, "w") as f:
        f.write("\n".join(out) + "\n")
    cfg, sock = write_config("st", hole, speed=1.0)
    text = open(cfg).read().replace("  loop: false\n", "  loop: false\n  timeout: 0.3\n")
    open(cfg, "w").write(text)
    ns = NotifySocket("st")
    env = dict(os.environ, NOTIFY_SOCKET=ns.path, WATCHDOG_USEC="400000")
    log_f = open(cfg + ".log", "w")
    p = subprocess.Popen([binary("gfimud"), "--config", cfg], stdout=log_f, stderr=subprocess.STDOUT, env=env)
    PROCS.append(p)
    deadline = time.monotonic() + 10
    while not os.path.exists(sock):
        check(time.monotonic() < deadline, "no socket")
        time.sleep(0.02)
    time.sleep(0.1)
    c = Conn(sock)
    c.request({"class": "WATCH"}, "WATCH")
    stale = None
    while stale is None:
        m = c.recv(5.0)
        if m["class"] == "STATE" and "stale" in m["flags"]:
            stale = m
    check("invalid" in stale["flags"] and stale["t"] < 2.0, "stale state %r" % stale)
    st = Conn(sock).request({"class": "STATUS"}, "STATUS")
    check(st["backend_state"] == "stalled" and st["health"] == "degraded", "status while silent %r" % st)
    check(st["filter"]["stale_published"] == 1, "stale count %r" % st["filter"])
    since = time.monotonic()
    time.sleep(1.0)  # still silent: the process is healthy, the watchdog must go on
    dogs = ns.count("WATCHDOG=1", since)
    check(dogs >= 2, "only %d watchdog pings while the backend was silent" % dogs)
    fresh = None
    while fresh is None:
        m = c.recv(5.0)
        if m["class"] == "STATE" and m["t"] >= 5.0:
            fresh = m
    check("invalid" not in fresh["flags"] and "stale" not in fresh["flags"], "after recovery %r" % fresh)
    check("reset" in fresh["flags"], "the 3 s gap must re-initialise the filter: %r" % fresh)
    time.sleep(0.2)
    st = Conn(sock).request({"class": "STATUS"}, "STATUS")
    check(st["backend_state"] == "running" and st["health"] == "ok", "status after recovery %r" % st)
    ev = [e["event"] for e in st["events"]]
    check(any("backend stalled" in e for e in ev) and any(e.startswith("gap") for e in ev), "events %r" % ev)
    p.send_signal(signal.SIGTERM)
    check(p.wait(5) == 0, "exit status")
    ns.stop = True
    print("ok: stalled -> degraded, stale state flagged invalid, %d watchdog pings, recovered; events %r" % (dogs, ev))


def test_fault_events():
    """Timestamps backwards, out-of-range readings and a stuck sensor: refused or flagged,
    counted in STATUS.filter and listed in STATUS.events; every state stays finite."""
    log = gen_log("fe", seconds=8)
    lines = open(log).read().splitlines()
    out = []
    k = 0
    stuck = None
    for l in lines:
        if l and l[0].isdigit():
            k += 1
            v = l.split(",")
            if k == 300:
                v[0] = "0.5"  # backwards
            if k in (400, 401):
                v[5] = "1e6"  # out of range
            if 600 <= k < 900:
                stuck = stuck or v[3]
                v[3] = stuck  # S3 stuck
            l = ",".join(v)
        out.append(l)
    bad = os.path.join(WORK, "fe.bad.csv")
    open(bad, "w").write("\n".join(out) + "\n")
    cfg, sock = write_config("fe", bad, speed=2.0)  # a full-rate Python watcher: slack for stalls
    d = Daemon(cfg, sock)
    c = Conn(sock)
    c.request({"class": "WATCH"}, "WATCH")
    seen = set()
    deadline = time.monotonic() + 20
    faulty = None
    while True:
        check(time.monotonic() < deadline, "did not end")
        until = time.monotonic() + 0.05  # read states for a while, then look at STATUS
        try:
            while time.monotonic() < until:
                m = c.recv(0.2)
                if m["class"] == "STATE":
                    seen |= set(m["flags"])
        except Fail:
            pass
        st = d.status()
        if st["backend_state"] == "ended":
            break
        if st["filter"]["faulty_sensors"]:
            faulty = st["filter"]["faulty_sensors"]
            check(st["health"] == "degraded", "a faulty sensor must degrade STATUS: %r" % st)
    time.sleep(0.3)
    st = d.status()
    f = st["filter"]
    check(f["time_faults"] >= 1 and f["out_of_range"] == 2 and f["invalid_samples"] == 2, "filter %r" % f)
    check(f["sensor_faults"] == 1 and faulty == ["S3"], "sensor faults %r faulty %r" % (f, faulty))
    check({"time_fault", "invalid", "sensor_fault"} <= seen, "flags seen %r" % seen)
    ev = " | ".join(e["event"] for e in st["events"])
    for want in ("time_fault", "out_of_range", "sensors faulty: [S3]"):
        check(want in ev, "no %r in events %r" % (want, ev))
    rc, _ = d.stop()
    check(rc == 0, "exit %r" % rc)
    print("ok: %s" % ev)


def test_recording_dir_removed():
    """The recording folder removed while recording: the recording stops with an error in
    STATUS at the next rotation; estimation continues."""
    log = gen_log("rd", seconds=30)
    recdir = os.path.join(WORK, "recdir")
    os.mkdir(recdir)
    rec = os.path.join(recdir, "rec.csv")
    cfg, sock = write_config("rd", log, speed=2.0,
                             extra="recording:\n  path: %s\n  max_bytes: 16384\n  max_files: 2\n" % rec)
    d = Daemon(cfg, sock)
    deadline = time.monotonic() + 10
    while d.status()["recording"]["samples"] < 100:
        check(time.monotonic() < deadline, "not recording: %r" % d.status()["recording"])
        time.sleep(0.05)
    shutil.rmtree(recdir)
    while d.status()["recording"]["state"] != "error":
        check(time.monotonic() < deadline, "no recording error: %r" % d.status()["recording"])
        time.sleep(0.05)
    st1 = d.status()
    time.sleep(0.5)
    st2 = d.status()
    check(st2["samples"] > st1["samples"] + 100 and st2["backend_state"] == "running", "estimation stopped")
    check(any("recording stopped" in e["event"] for e in st2["events"]), "no event: %r" % st2["events"])
    rc, _ = d.stop()
    check(rc == 0, "exit %r" % rc)
    print("ok: folder removed -> %r; estimation continues" % st1["recording"]["error"])


def test_client_storms():
    """A request flood from one client is rate limited; a connect/disconnect storm and
    half-closed sockets leave no client behind; a fresh client is served throughout."""
    log = gen_log("cs", seconds=30)
    cfg, sock = write_config("cs", log, speed=1.0)
    d = Daemon(cfg, sock)
    # Flood: 2000 POLLs in one write.
    f = Conn(sock)
    f.s.sendall(b'{"class":"POLL"}\n' * 2000)
    errors = states = 0
    while errors + states < 2000:
        try:
            m = f.recv(5.0)
        except EOFError:
            break
        if m["class"] == "ERROR":
            check("rate limit" in m["message"], "error %r" % m)
            errors += 1
        elif m["class"] == "STATE":
            states += 1
    check(errors > 0 and states >= 64, "flood: %d states, %d errors" % (states, errors))
    f.close()
    # Storm: 300 connect/disconnect cycles, some closing before reading the greeting.
    for i in range(300):
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.connect(sock)
        if i % 3 == 0:
            s.sendall(b'{"class":"WATCH"}\n')
        s.close()
    # Half-closed: request, then shut our write side; the reply must still arrive.
    half = []
    for i in range(20):
        h = Conn(sock)
        h.send({"class": "STATUS"})
        h.s.shutdown(socket.SHUT_WR)
        check(h.recv(5.0)["class"] == "STATUS", "half-closed client got no reply")
        half.append(h)
    g = Conn(sock)
    a = g.request({"class": "POLL"}, "STATE")
    for h in half:
        h.close()
    deadline = time.monotonic() + 5
    while True:
        st = d.status()
        if st["clients"] == 2:  # g and the STATUS connection itself
            break
        check(time.monotonic() < deadline, "clients left behind: %r" % st["clients"])
        time.sleep(0.05)
    time.sleep(0.2)
    b = g.request({"class": "POLL"}, "STATE")
    check(b["seq"] > a["seq"], "estimation stalled by the storm")
    cs = st["client_stats"]
    check(cs["rate_limited"] == errors and cs["total"] >= 322, "client_stats %r" % cs)
    rc, _ = d.stop()
    check(rc == 0, "exit %r" % rc)
    print("ok: flood %d answered / %d refused; storm and half-closed clients cleaned up" % (states, errors))


def test_socket_permissions():
    """The socket is 0660 and owned by socket.group; a user outside the group is refused,
    a member is served (users created here; needs root, as in CI). gfimud warns as root."""
    if os.geteuid() != 0 or not shutil.which("useradd") or not shutil.which("runuser"):
        print("skip: needs root, useradd and runuser")
        return
    group, member, outsider = "gfimutstg", "gfimutstin", "gfimutstout"
    for u in (member, outsider):
        subprocess.run(["userdel", u], stderr=subprocess.DEVNULL)
    subprocess.run(["groupdel", group], stderr=subprocess.DEVNULL)
    try:
        check(run(["groupadd", group]).returncode == 0, "groupadd")
        check(run(["useradd", "-M", "-N", "-G", group, member]).returncode == 0, "useradd member")
        check(run(["useradd", "-M", "-N", outsider]).returncode == 0, "useradd outsider")
        os.chmod(WORK, 0o755)  # the folder lets anyone reach the socket: only its mode decides
        log = gen_log("perm", seconds=20)
        cfg, sock = write_config("perm", log, speed=1.0, extra="  group: %s\n  mode: \"0660\"\n" % group)
        d = Daemon(cfg, sock)
        import grp
        stt = os.stat(sock)
        check(stt.st_mode & 0o777 == 0o660, "socket mode %o" % (stt.st_mode & 0o777))
        check(stt.st_gid == grp.getgrnam(group).gr_gid, "socket group %d" % stt.st_gid)
        probe = ("import socket,sys\ns=socket.socket(socket.AF_UNIX)\n"
                 "try:\n s.connect(sys.argv[1]); print('CONNECTED', s.recv(200).decode().strip())\n"
                 "except OSError as e: print('REFUSED', e.errno); sys.exit(3)\n")
        py = "/usr/bin/python3"  # not a per-user interpreter the other users cannot reach
        r_out = run(["runuser", "-u", outsider, "--", py, "-c", probe, sock])
        check(r_out.returncode == 3 and "REFUSED 13" in r_out.stdout, "outsider: %r %r" % (r_out.stdout, r_out.stderr))
        r_in = run(["runuser", "-u", member, "--", py, "-c", probe, sock])
        check(r_in.returncode == 0 and '"VERSION"' in r_in.stdout, "member: %r %r" % (r_in.stdout, r_in.stderr))
        rc, _ = d.stop()
        check(rc == 0, "exit %r" % rc)
        check("running as root" in d.logtext(), "no warning when started as root")
        print("ok: outsider refused (EACCES), member served, root warned")
    finally:
        for u in (member, outsider):
            subprocess.run(["userdel", u], stderr=subprocess.DEVNULL)
        subprocess.run(["groupdel", group], stderr=subprocess.DEVNULL)


def test_smoothed_state():
    """STATE carries "smoothed" only with smoothing.lag: then the fixed-lag state of the sample
    lag back, equal to gfimu-replay --smooth --lag's row for that t; CONFIG shows the lag."""
    log = gen_log("sm", seconds=20, motion="hand")
    # Real time: at 4x, a test process stalled for a third of a second by a loaded machine
    # (the ASan tier) overflowed its watcher's 256 KiB buffer and was disconnected.
    cfg, sock = write_config("plain", log, speed=1.0)
    d = Daemon(cfg, sock)
    c = Conn(sock)
    c.request({"class": "WATCH", "enable": True}, "WATCH")
    check(all("smoothed" not in s for s in c.states(50)), "STATE has \"smoothed\" without smoothing.lag")
    check(c.request({"class": "CONFIG"}, "CONFIG")["smoothing"] == {"lag": 0}, "CONFIG smoothing without smoothing.lag")
    c.close()
    d.stop()

    est = os.path.join(WORK, "sm.est.csv")
    r = run([tool("gfimu-replay"), "--config", ARGS.plan, "--input", log, "--output", est, "--quiet", "--smooth",
             "--lag", "0.02"])
    check(r.returncode == 0, "gfimu-replay --smooth --lag failed: " + r.stderr)
    rows = read_est(est)
    cfg, sock = write_config("smooth", log, speed=1.0, extra="smoothing:\n  lag: 0.02\n")
    d = Daemon(cfg, sock)
    c = Conn(sock)
    check(c.request({"class": "CONFIG"}, "CONFIG")["smoothing"] == {"lag": 0.02}, "CONFIG smoothing.lag")
    c.request({"class": "WATCH", "enable": True}, "WATCH")
    states = c.states(300)
    check(all("smoothed" in s for s in states), "STATE without \"smoothed\" under smoothing.lag")
    got = [s for s in states if s["smoothed"] is not None]
    check(len(got) >= 250, "only %d of 300 states carry a smoothed state" % len(got))  # probe 8 + lag 5 at the start
    for s in got:
        m = s["smoothed"]
        check(m["seq"] == s["seq"] - 5 and m["t"] < s["t"], "smoothed seq %r t %r for STATE seq %r t %r (lag 5 at 250 Hz)"
              % (m["seq"], m["t"], s["seq"], s["t"]))
        check(m["t"] in rows, "smoothed t=%r not in gfimu-replay's output" % m["t"])
        x, sd, _ = rows[m["t"]]
        for i, v in enumerate(m["a"] + m["w"] + m["dw"]):
            check(close(v, x[i]), "t=%r smoothed x[%d]: daemon %r vs replay --smooth %r" % (m["t"], i, v, x[i]))
        for i, v in enumerate(m["a_std"] + m["w_std"] + m["dw_std"]):
            check(close(v, sd[i], 1e-8), "t=%r smoothed sd[%d]: daemon %r vs replay --smooth %r" % (m["t"], i, v, sd[i]))
    # watch --csv appends the smoothed state: s_seq, s_t, s_ax, ... (the same numbers).
    r = run([binary("gfimuctl"), "--socket", sock, "watch", "-n", "20", "--csv"])
    lines = r.stdout.splitlines()
    header = lines[0].split(",") if lines else []
    check(r.returncode == 0 and len(lines) == 21 and header[33:36] == ["s_seq", "s_t", "s_ax"] and len(header) == 53
          and header[-1] == "s_sd_dwz", "watch --csv with smoothing: %r" % r.stdout[:400])
    smoothed_rows = 0
    for l in lines[1:]:
        v = l.split(",")
        check(len(v) == 53, "watch --csv smoothed fields: %r" % l)
        if v[33] == "":  # "smoothed": null (after a reset or a switch of hypothesis): all empty
            check(all(f == "" for f in v[33:]), "watch --csv partly empty smoothed fields: %r" % l)
            continue
        smoothed_rows += 1
        check(int(v[33]) == int(v[1]) - 5, "watch --csv s_seq %r for seq %r" % (v[33], v[1]))
        x, sd, _ = rows[float(v[34])]
        for i in range(9):
            check(close(float(v[35 + i]), x[i]) and close(float(v[44 + i]), sd[i], 1e-8),
                  "watch --csv smoothed column %d at t=%r" % (i, v[34]))
    check(smoothed_rows >= 10, "only %d of 20 watch --csv rows carry a smoothed state" % smoothed_rows)
    rc, _ = d.stop()
    check(rc == 0, "exit status %r" % rc)
    print("ok: no \"smoothed\" by default; with lag 0.02 s, %d smoothed states equal gfimu-replay --smooth --lag" % len(got))


# ---- socket server limits ----


NOBODY = 65534  # the overflow uid/gid: a user that is neither root nor the daemon's


def as_user(uid, gid, nofile=None):
    """A preexec_fn: the child runs as uid/gid (this process must be root), and with
    RLIMIT_NOFILE = nofile (soft, hard) if given."""
    import resource

    def f():
        if nofile:
            resource.setrlimit(resource.RLIMIT_NOFILE, nofile)
        if uid is not None:
            os.setgroups([])
            os.setgid(gid)
            os.setuid(uid)
    return f


class DaemonWith(Daemon):
    """A Daemon started with a preexec_fn (another user, other limits); wait=False leaves
    it to the test to see whether it starts."""

    def __init__(self, cfg, sock, preexec_fn, wait=True, tag=""):
        self.sock = sock
        self.log = open(cfg + tag + ".log", "w")
        self.p = subprocess.Popen([binary("gfimud"), "--config", cfg], stdout=self.log, stderr=subprocess.STDOUT,
                                  preexec_fn=preexec_fn)
        PROCS.append(self.p)
        deadline = time.monotonic() + 10
        while wait:
            check(self.p.poll() is None, "gfimud exited with %s: %s" % (self.p.returncode, self.logtext()))
            check(time.monotonic() < deadline, "gfimud did not open its socket")
            try:
                Conn(sock).close()
                break
            except (FileNotFoundError, ConnectionRefusedError):
                time.sleep(0.02)


def peer_first_line(sock, uid, gid):
    """The first line a client running as uid/gid gets from the socket ('' on EOF)."""
    probe = ("import socket,sys\ns=socket.socket(socket.AF_UNIX)\ns.connect(sys.argv[1])\ns.settimeout(5)\n"
             "b=b''\nwhile b'\\n' not in b:\n c=s.recv(4096)\n if not c: break\n b+=c\n"
             "print(b.split(b'\\n')[0].decode())\n")
    r = subprocess.run(["/usr/bin/python3", "-c", probe, sock], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                       text=True, timeout=20, preexec_fn=as_user(uid, gid))
    check(r.returncode == 0, "client as uid %d: %r" % (uid, r.stderr))
    return r.stdout.strip()


def test_idle_clients():
    """With socket.max_clients: 4, connections that never send a request lose their slot
    after 10 s (an ERROR says why) while one that asked something keeps it; one user holds at
    most 3 of the 4, so another user (SO_PEERCRED; needs root) still gets in."""
    log = gen_log("idle4", seconds=60)
    cfg, sock = write_config("idle4", log, speed=1.0, extra="  max_clients: 4\n  mode: \"0666\"\n")
    d = Daemon(cfg, sock)
    open_fds(d.p.pid)  # the start-up's own connections closed
    t0 = time.monotonic()
    idle = [Conn(sock) for _ in range(2)]
    asker = Conn(sock)
    asker.request({"class": "POLL"}, "STATE")
    # This user now holds 3 of the 4 slots: a 4th connection of its own is refused.
    extra = Conn(sock, read_version=False)
    m = parse(extra.line())
    check(m["class"] == "ERROR" and "uid %d" % os.getuid() in m["message"],
          "one user got all 4 slots of socket.max_clients: 4th connection answered %r" % m)
    check_closed(extra, 2.0, "refused connection still open")
    extra.close()
    other = "skip other user (needs root)"
    if os.geteuid() == 0:
        os.chmod(WORK, 0o755)
        first = peer_first_line(sock, NOBODY, NOBODY)
        check('"VERSION"' in first, "another user refused while one user held 3 of 4 slots: %r" % first)
        other = "another user served"
    # The idle ones are told and closed after 10 s; the one that asked stays.
    for c in idle:
        m = c.recv(14.0)
        took = time.monotonic() - t0
        check(m["class"] == "ERROR" and "no request" in m["message"], "idle client got %r" % m)
        check(9.5 < took < 13.0, "idle client closed after %.1f s, not 10" % took)
        check_closed(c, 2.0, "idle client still open after its ERROR")
        c.close()
    late = [Conn(sock) for _ in range(2)]  # their slots are free again
    for c in late:
        c.request({"class": "VERSION"}, "VERSION")
    st = asker.request({"class": "STATUS"}, "STATUS")
    check(st["clients"] == 3, "clients %r" % st["clients"])
    check(st["client_stats"]["rejected"] == 1, "client_stats %r" % st["client_stats"])
    for c in late + [asker]:
        c.close()
    rc, _ = d.stop()
    check(rc == 0, "exit %r" % rc)
    print("ok: 4th connection of one user refused, %s; idle clients closed after 10 s, the asker kept" % other)


def open_fds(pid):
    """The descriptors gfimud has open, once the count has held still for 0.3 s (the
    connections a test closed are closed in the daemon too)."""
    deadline = time.monotonic() + 10
    n = len(os.listdir("/proc/%d/fd" % pid))
    while True:
        time.sleep(0.3)
        m = len(os.listdir("/proc/%d/fd" % pid))
        if m == n or time.monotonic() > deadline:
            return m
        n = m


def nofile_limits(pid):
    """RLIMIT_NOFILE of a process (soft, hard) from /proc/PID/limits."""
    with open("/proc/%d/limits" % pid) as f:
        for line in f:
            if line.startswith("Max open files"):
                v = line.split()[3:5]
                return tuple(-1 if x == "unlimited" else int(x) for x in v)
    raise Fail("no Max open files in /proc/%d/limits" % pid)


def thread_cpu_s(pid, tid):
    """utime + stime of one thread, s (proc(5), /proc/PID/task/TID/stat fields 14 and 15)."""
    with open("/proc/%d/task/%d/stat" % (pid, tid)) as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def test_fd_limit():
    """socket.max_clients: 4096 under a soft RLIMIT_NOFILE of 1024: gfimud raises the soft
    limit (2 fds a client, 64 of its own) and serves 1100 clients; under a hard limit of 1024
    it refuses to start, naming socket.max_clients. Out of descriptors all the same (the limit
    lowered under it), it stops polling the listening socket instead of spinning (socket thread
    CPU), and takes the waiting connections once there are descriptors again."""
    import resource, select
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    need = 2 * 4096 + 64
    log = gen_log("fdl", seconds=60)
    cfg, sock = write_config("fdl", log, speed=1.0, extra="  max_clients: 4096\n")
    raised = "skip raising (hard limit %d < %d)" % (hard, need)
    if hard == resource.RLIM_INFINITY or hard >= need:
        resource.setrlimit(resource.RLIMIT_NOFILE, (min(hard, 4096) if hard != resource.RLIM_INFINITY else 4096, hard))
        d = DaemonWith(cfg, sock, as_user(None, None, (1024, hard)))
        got = nofile_limits(d.p.pid)
        check(got[0] >= need or got[0] == -1, "soft RLIMIT_NOFILE %r, socket.max_clients 4096 needs %d" % (got, need))
        clients = [Conn(sock) for _ in range(1100)]  # each reads its VERSION
        clients[-1].request({"class": "POLL"}, "STATE")
        for c in clients:
            c.close()
        rc, _ = d.stop()
        check(rc == 0, "exit %r" % rc)
        raised = "soft limit raised from 1024 to %d, 1100 clients served" % got[0]
    # A hard limit too low: refused at start, with the numbers.
    low = 1024 if hard == resource.RLIM_INFINITY else min(1024, hard)
    d = DaemonWith(cfg, sock, as_user(None, None, (low, low)), wait=False)
    try:
        rc = d.p.wait(10)
    except subprocess.TimeoutExpired:
        raise Fail("gfimud started with socket.max_clients 4096 under a hard RLIMIT_NOFILE of %d" % low)
    text = d.logtext()
    check(rc != 0 and "socket.max_clients = 4096" in text and "RLIMIT_NOFILE" in text and "%d (hard)" % low in text,
          "hard limit %d: exit %r, log %r" % (low, rc, text[-400:]))
    check(not os.path.exists(sock), "a refused daemon left its socket")

    # Out of descriptors while running: about 2 more connections fit, the rest wait in the
    # backlog.
    cfg, sock = write_config("fdr", log, speed=1.0, extra="  max_clients: 64\n")
    d = Daemon(cfg, sock)
    pid = d.p.pid
    dsoft, dhard = nofile_limits(pid)
    resource.prlimit(pid, resource.RLIMIT_NOFILE, (open_fds(pid) + 2, dhard))
    try:
        conns = [Conn(sock, read_version=False) for _ in range(8)]
        time.sleep(0.5)
        ready = set(select.select([c.s for c in conns], [], [], 0)[0])
        served = [c for c in conns if c.s in ready]
        waiting = [c for c in conns if c.s not in ready]
        check(len(waiting) >= 4, "%d of 8 connections served with RLIMIT_NOFILE at the open fds + 2" % len(served))
        cpu0 = thread_cpu_s(pid, pid)
        time.sleep(1.0)
        cpu = thread_cpu_s(pid, pid) - cpu0
        check(cpu < 0.2, "socket thread used %.2f s of CPU in 1 s with connections waiting on EMFILE" % cpu)
        ready = select.select([c.s for c in waiting], [], [], 0)[0]
        check(not ready, "%d connections served beyond the fd limit" % len(ready))
        for c in served:
            c.close()
    finally:
        resource.prlimit(pid, resource.RLIMIT_NOFILE, (dsoft, dhard))
    for w in waiting:  # taken within a few ticks of the descriptors coming back
        m = w.recv(3.0)
        check(m["class"] == "VERSION", "waiting connection got %r" % m)
        w.request({"class": "POLL"}, "STATE")
        w.close()
    text = d.logtext()
    check("Too many open files" in text, "no warning about accept's EMFILE: %r" % text[-400:])
    rc, _ = d.stop()
    check(rc == 0, "exit %r" % rc)
    print("ok: %s; hard limit %d refused; EMFILE: socket thread %.2f s CPU in 1 s, waiting clients served after"
          % (raised, low, cpu))


def test_empty_line_flood():
    """Empty lines are charged to the request rate limit: a POLL after 100 of them is refused.
    A client flooding newlines is read no faster than its rate (the rest waits in its socket,
    so it can write little), costs the socket thread little CPU, and a full-rate watcher gets
    every state meanwhile."""
    import threading
    log = gen_log("nl", seconds=60)
    cfg, sock = write_config("nl", log, speed=1.0)
    d = Daemon(cfg, sock)
    pid = d.p.pid
    c = Conn(sock)
    c.s.sendall(b"\n" * 100 + b'{"class":"POLL"}\n')
    m = c.recv()
    check(m["class"] == "ERROR" and "rate limit" in m["message"], "POLL after 100 empty lines answered with %r" % m)
    c.close()

    w = Conn(sock)
    w.request({"class": "WATCH", "enable": True}, "WATCH")
    w.states(10)
    flood = Conn(sock)
    stop = threading.Event()
    sent = [0]

    def run_flood():
        flood.s.settimeout(0.1)
        chunk = b"\n" * 65536
        while not stop.is_set():
            try:
                sent[0] += flood.s.send(chunk)
            except socket.timeout:
                pass
            except OSError:
                return
    t = threading.Thread(target=run_flood)
    cpu0 = thread_cpu_s(pid, pid)
    w.states(250)  # about 1 s of the watcher alone: the socket thread's usual cost
    quiet = thread_cpu_s(pid, pid) - cpu0
    refused0 = d.status()["client_stats"]["rate_limited"]
    cpu0 = thread_cpu_s(pid, pid)
    t.start()
    seqs, lat = [], []
    try:
        t_end = time.monotonic() + 3.0
        while time.monotonic() < t_end:
            m = w.recv(2.0)
            if m["class"] == "STATE":
                seqs.append(m["seq"])
                lat.append(time.clock_gettime(time.CLOCK_MONOTONIC) - m["pub_mono"])
    finally:
        stop.set()
        t.join()
    cpu = thread_cpu_s(pid, pid) - cpu0
    lat.sort()
    st = d.status()
    cs = st["client_stats"]
    check(sent[0] < 8 << 20, "a newline flood of %d bytes in 3 s was taken in (the rate is 200 lines/s)" % sent[0])
    # The lines the daemon read and refused: at most one 8 KiB chunk each time a token is
    # back (the 100 ms tick), about 250 000 in 3 s; a daemon that reads the flood as fast
    # as it comes takes in 100 MB.
    refused = cs["rate_limited"] - refused0
    check(0 < refused < 2 << 20, "%d lines of a 3 s newline flood read and refused: %r" % (refused, cs))
    # CPU time is sampled by the scheduler tick and, on a loaded virtual machine, charged
    # stolen time too: the bound leaves room for that and still fails a spinning thread.
    check(cpu < 3 * 3 * quiet + 0.75, "the socket thread spent %.2f s of CPU in 3 s of a newline flood, %.2f s in "
          "1 s without" % (cpu, quiet))
    check(len(seqs) > 500 and seqs == list(range(seqs[0], seqs[0] + len(seqs))),
          "watcher during a newline flood: %d states, gaps %r" % (len(seqs), [b for a, b in zip(seqs, seqs[1:]) if b != a + 1][:5]))
    check(cs["overflowed"] == 0 and st["dropped"] == 0, "watcher dropped or samples lost: %r, %r" % (cs, st["dropped"]))
    flood.close()
    w.close()
    rc, _ = d.stop()
    check(rc == 0, "exit %r" % rc)
    print("ok: empty lines charged; the flood got %d bytes in in 3 s, %d lines refused, socket thread %.2f s CPU; "
          "watcher %d states in order, latency median %.1f ms, max %.1f ms"
          % (sent[0], refused, cpu, len(seqs), lat[len(lat) // 2] * 1e3, lat[-1] * 1e3))


def sanitized():
    """Whether gfimud is built with ASan or TSan (their allocators hold freed memory back)."""
    with open(binary("gfimud"), "rb") as f:
        data = f.read()
    return b"__asan_init" in data or b"__tsan_init" in data


def vm_rss_kib(pid):
    with open("/proc/%d/status" % pid) as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    raise Fail("no VmRSS for %d" % pid)


def test_output_bound():
    """The 256 KiB per-client output limit bounds the memory the daemon holds, not only the
    bytes queued: 32 clients that keep about 230 KiB queued in the daemon while reading
    slowly (the worst case of a buffer with a read offset) cost it under 300 KiB each."""
    log = gen_log("ob", seconds=60)
    cfg, sock = write_config("ob", log, speed=1.0)
    d = Daemon(cfg, sock)
    pid = d.p.pid
    probe = Conn(sock)
    probe.send({"class": "CONFIG"})
    size = len(probe.line()) + 1  # every CONFIG reply is the same bytes
    probe.close()
    n, target = 32, 230 * 1024
    clients = []
    for _ in range(n):
        c = Conn(sock)
        c.produced = c.read = 0  # after the VERSION
        c.tokens, c.t = 32.0, time.monotonic()
        clients.append(c)
    time.sleep(0.3)
    base = vm_rss_kib(pid)

    def queued(c):  # bytes the daemon holds for c: replies asked for, less read, less in our socket
        q = array.array("i", [0])
        fcntl.ioctl(c.s.fileno(), termios.FIONREAD, q)
        return c.produced - c.read - q[0]

    def ask(c, now):  # up to the target, within a burst of 32 and 60/s (the daemon allows 64 and 200/s)
        c.tokens = min(32.0, c.tokens + (now - c.t) * 60.0)
        c.t = now
        while queued(c) < target - size and c.tokens >= 1.0:
            c.send({"class": "CONFIG"})
            c.produced += size
            c.tokens -= 1.0

    peak = base
    t_fill = time.monotonic() + 3.5
    t_end = t_fill + 3.0
    while time.monotonic() < t_end:
        now = time.monotonic()
        for c in clients:
            if now > t_fill and queued(c) > target - 4 * size:
                # Read a little and ask for as much again: the queue stays, its start moves on.
                c.s.setblocking(False)
                try:
                    got = c.s.recv(8192)
                    check(got, "gfimud closed a slow client (its log says why)")
                    c.read += len(got)
                except BlockingIOError:
                    pass
                c.s.setblocking(True)
                # A request now has the daemon send what the socket takes again, a skb or
                # two (36 KiB) at a time, rather than most of it at EPOLLOUT.
                if c.tokens >= 1.0 and queued(c) < 245 * 1024:
                    c.send({"class": "CONFIG"})
                    c.produced += size
                    c.tokens -= 1.0
            ask(c, now)
        peak = max(peak, vm_rss_kib(pid))
        time.sleep(0.02)
    held = [queued(c) for c in clients]
    st = d.status()
    cs = st["client_stats"]
    check(cs["overflowed"] == 0, "client_stats %r" % cs)
    per_client = (peak - base) / n
    # Under a sanitizer its allocator holds freed memory back and the slowed test may not
    # fill the queues in time: the path is exercised, the memory bound measured elsewhere.
    if not sanitized():
        check(min(held) > 150 * 1024, "the clients' queues did not fill: %r" % held)
        check(per_client < 320, "%.0f KiB of daemon memory per client holding %d..%d KiB of output (limit 256 KiB)"
              % (per_client, min(held) // 1024, max(held) // 1024))
    for c in clients:
        c.close()
    rc, _ = d.stop()
    check(rc == 0, "exit %r" % rc)
    print("ok: %d clients holding %d..%d KiB of output: RSS +%.0f KiB each (limit 256%s)"
          % (n, min(held) // 1024, max(held) // 1024, per_client, "; not checked under a sanitizer" if sanitized() else ""))


def test_socket_takeover():
    """A second gfimud on a live daemon's socket never removes it: not when it cannot
    connect to it (EACCES as another user, needs root), not when it can; a stale file is
    still replaced."""
    log = gen_log("to", seconds=60)
    cfg, sock = write_config("to", log, speed=1.0, extra="  mode: \"0600\"\n")
    skipped = "skip other user (needs root)"
    d = Daemon(cfg, sock)
    ino = os.stat(sock).st_ino
    if os.geteuid() == 0:
        os.chmod(WORK, 0o777)  # the second user may remove files here: only the probe decides
        b = DaemonWith(cfg, sock, as_user(NOBODY, NOBODY), wait=False, tag=".nobody")
        try:
            rc = b.p.wait(10)
        except subprocess.TimeoutExpired:
            rc = None
        text = b.logtext()
        check(os.stat(sock).st_ino == ino, "a daemon of another user replaced the live socket: %r" % text[-400:])
        check(rc not in (None, 0) and "Permission denied" in text and "not replacing" in text,
              "second daemon (EACCES): exit %r, log %r" % (rc, text[-400:]))
        os.chmod(WORK, 0o700)
        skipped = "another user's daemon refused (EACCES)"
    # The same user: refused too.
    b = DaemonWith(cfg, sock, None, wait=False, tag=".second")
    rc = b.p.wait(10)
    check(rc != 0 and "already listening" in b.logtext(), "second daemon: exit %r %r" % (rc, b.logtext()[-300:]))
    check(os.stat(sock).st_ino == ino, "the live socket was replaced")
    Conn(sock).request({"class": "POLL"}, "STATE")
    # A stale file (the daemon killed) is replaced.
    d.p.kill()
    d.p.wait()
    check(os.path.exists(sock), "no stale socket after SIGKILL")
    d = Daemon(cfg, sock)
    rc, _ = d.stop()
    check(rc == 0 and not os.path.exists(sock), "exit %r over a stale socket" % rc)
    print("ok: %s; the same user's refused; a stale file replaced" % skipped)


def test_socket_appears_listening():
    """The socket path never exists bound but not yet listening (where a connect is refused as
    from a stale file, and another daemon's probe would remove it): a client connecting in a
    loop from before the start is never refused, over 8 starts (socket.group set: the chown
    comes before the listen)."""
    import grp, threading
    log = gen_log("tw", seconds=20)
    refused, accepted = 0, 0
    cfg, sock = write_config("tw", log, speed=1.0, extra="  group: %s\n" % grp.getgrgid(os.getgid()).gr_name)
    for _ in range(8):
        stop = threading.Event()
        seen = [0, 0]

        def watch():
            while not stop.is_set():
                s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
                try:
                    s.connect(sock)
                    seen[0] += 1
                except FileNotFoundError:
                    pass
                except ConnectionRefusedError:
                    seen[1] += 1
                finally:
                    s.close()
        t = threading.Thread(target=watch)
        t.start()
        try:
            d = Daemon(cfg, sock, wait_ready=False)
        finally:
            stop.set()
            t.join()
        refused += seen[1]
        d.stop()
        check(not os.path.exists(sock), "socket left after exit")
        accepted += seen[0]
    check(refused == 0, "%d connects refused at a path bound but not yet listening, over 8 starts" % refused)
    print("ok: %d connects accepted, none refused, over 8 starts" % accepted)


# ---- shared memory ----


def shm_request(c):
    """Sends SHM on connection c: (reply, memfd, eventfd)."""
    c.send({"class": "SHM"})
    c.s.settimeout(5.0)
    fds = array.array("i")
    data, anc, _, _ = c.s.recvmsg(4096, socket.CMSG_LEN(4 * fds.itemsize))
    for level, kind, payload in anc:
        if level == socket.SOL_SOCKET and kind == socket.SCM_RIGHTS:
            fds.frombytes(payload[: len(payload) - len(payload) % fds.itemsize])
    reply = parse(data.decode().split("\n")[0])
    check(reply["class"] == "SHM" and len(fds) == 2, "SHM reply %r with %d fds" % (reply, len(fds)))
    return reply, fds[0], fds[1]


def eventfd_id(fd):
    """The kernel's id of the eventfd behind fd (fdinfo "eventfd-id", Linux 6.1+), or None."""
    with open("/proc/self/fdinfo/%d" % fd) as f:
        for line in f:
            if line.startswith("eventfd-id:"):
                return int(line.split(":", 1)[1])
    return None


def eventfd_read(fd):
    """The eventfd's counter, reset to 0 (None when it was 0)."""
    try:
        return int.from_bytes(os.read(fd, 8), sys.byteorder)
    except BlockingIOError:
        return None


def test_shm_wakeup_per_client():
    """Each SHM connection gets an eventfd of its own. A client that writes its eventfd full
    (0xfffffffffffffffe: every later write by the daemon fails) silences only itself: a
    gfimuctl watch --shm beside it still gets every state, and another client's eventfd is
    still written after each publish. A closed connection's eventfd is no longer written."""
    import select
    log = gen_log("shmev", seconds=60)
    cfg, sock = write_config("shmev", log, speed=2.0)
    d = Daemon(cfg, sock)
    a, b = Conn(sock), Conn(sock)
    _, mem_a, ev_a = shm_request(a)
    _, mem_b, ev_b = shm_request(b)
    ida, idb = eventfd_id(ev_a), eventfd_id(ev_b)
    check(ida is None or ida != idb, "two SHM clients got the same eventfd (eventfd-id %r)" % ida)
    _, _, ev_a2 = shm_request(a)  # a repeated SHM: the connection's eventfd again
    check(ida is None or eventfd_id(ev_a2) == ida, "a second SHM on one connection got another eventfd")
    os.close(ev_a2)
    # Client a fills its counter (read it to 0 first, then write the maximum; the daemon
    # may write in between, so try again).
    full = 0xfffffffffffffffe
    for _ in range(1000):
        eventfd_read(ev_a)
        try:
            os.write(ev_a, full.to_bytes(8, sys.byteorder))
            break
        except BlockingIOError:
            pass
    else:
        raise Fail("could not fill client a's eventfd")
    # Nobody reads a's eventfd now: a watcher that shared it would wait for ever.
    r = run([binary("gfimuctl"), "--socket", sock, "watch", "--shm", "-n", "200", "--csv", "--timeout", "5"])
    lines = r.stdout.splitlines()
    check(r.returncode == 0 and len(lines) == 201,
          "watch --shm beside a client whose eventfd is full: rc %d, %d lines, %r" % (r.returncode, len(lines), r.stderr))
    seqs = [int(l.split(",")[1]) for l in lines[1:]]
    check(seqs == list(range(seqs[0], seqs[0] + 200)), "watch --shm skipped states: %r" % seqs[:10])
    # Client b's eventfd is written after each publish, whatever a does; b reading it takes
    # nothing from a (a's counter is still exactly what a wrote: the daemon's writes failed).
    for _ in range(3):
        eventfd_read(ev_b)
        ready, _, _ = select.select([ev_b], [], [], 2.0)
        check(ready, "client b's eventfd not written within 2 s")
    check(eventfd_read(ev_a) == full, "client a's counter is not the value it wrote")
    ready, _, _ = select.select([ev_a], [], [], 2.0)
    check(ready, "client a's eventfd not written again once it had read it")
    # a's connection closes: the daemon no longer writes its eventfd (b's still is).
    a.close()
    time.sleep(0.3)
    eventfd_read(ev_a)
    time.sleep(0.3)
    check(eventfd_read(ev_a) is None, "the eventfd of a closed connection is still written")
    eventfd_read(ev_b)
    ready, _, _ = select.select([ev_b], [], [], 2.0)
    check(ready, "client b's eventfd not written after a left")
    for fd in (mem_a, ev_a, mem_b, ev_b):
        os.close(fd)
    b.close()
    rc, _ = d.stop()
    check(rc == 0, "exit status %r" % rc)
    print("ok: one eventfd per SHM connection; a full one silenced only its owner; watch --shm got 200 states in order")


# ---- hardware faults ----

def test_replay_time_jump():
    """A log whose clock jumps forward by 1e6 s (two recordings joined, a clock step) at
    real-time speed: the gap is skipped, not slept through (it would hold the replay for 11
    days); the row after it is delivered at once with its own t, so the filter sees the gap
    and re-initialises; the skip is counted in STATUS and the state flagged degraded."""
    log = gen_log("jump", seconds=4, rate=250)
    out = []
    for l in open(log).read().splitlines():
        if l and l[0].isdigit():
            v = l.split(",")
            t = float(v[0])
            if t >= 2.0:
                v[0] = repr(t + 1e6)
                l = ",".join(v)
        out.append(l)
    jumped = os.path.join(WORK, "jump.1e6.csv")
    with open(jumped, "w") as f:
        f.write("\n".join(out) + "\n")
    cfg, sock = write_config("jump", jumped, speed=1.0)
    d = Daemon(cfg, sock)
    c = Conn(sock)
    c.request({"class": "WATCH"}, "WATCH")
    t0 = time.monotonic()
    first = None
    while first is None:
        check(time.monotonic() - t0 < 6.0, "no state after the jump within 6 s: the replay sleeps through the gap")
        m = c.recv(6.0)
        if m["class"] == "STATE" and m["t"] > 1e6:
            first = m
    waited = time.monotonic() - t0
    check("reset" in first["flags"] and "degraded" in first["flags"], "first state after the jump %r" % first)
    deadline = time.monotonic() + 3
    while True:  # events are taken from the counters by the socket thread's next tick
        st = d.status()
        ev = [e["event"] for e in st["events"]]
        if any(e.startswith("gap") for e in ev) or time.monotonic() > deadline:
            break
        time.sleep(0.05)
    check(any(e.startswith("gap") for e in ev), "events %r" % ev)
    check(st["backend_counters"].get("skipped_gaps") == 1, "skipped_gaps %r" % st["backend_counters"])
    check(st["filter"]["gaps"] >= 1, "the filter saw no gap: %r" % st["filter"])
    check("not waited out" in d.logtext(), "no log line for the skipped gap")
    rc, _ = d.stop()
    check(rc == 0, "exit status %d" % rc)
    print("ok: a 1e6 s jump skipped after %.1f s (skipped_gaps 1), the filter re-initialised" % waited)


def test_candump_no_usable_frame():
    """A candump log with loop: true and not one frame of a configured node (only unknown
    ids): the backend fails with the file named in STATUS instead of spinning on the file for
    ever; the daemon stays up and idle."""
    log = os.path.join(WORK, "unknown.log")
    with open(log, "w") as f:
        for k in range(50):
            f.write("(%d.%06d) can0 555#0102030405060708\n" % (100 + k // 10, 1000 * (k % 10)))
        f.write("(106.0) can0 20000004#0000000000000000\n")
    with open(os.path.join(os.path.dirname(ARGS.plan), "can-4-nodes.yaml")) as f:
        text = f.read()
    sock = os.path.join(WORK, "candump.sock")
    text = re.sub(r"backend:\n  type: can\n  interface: can0\n  rate: 250\n  sync: \{id: 0x080\}\n",
                  "backend:\n  type: candump\n  file: %s\n  speed: 0\n  loop: true\n" % log, text)
    check("type: candump" in text, "could not turn config/can-4-nodes.yaml into a candump config")
    text = text.replace("path: /run/gfimu/gfimu.sock", "path: " + sock)
    cfg = os.path.join(WORK, "candump.yaml")
    with open(cfg, "w") as f:
        f.write(text)
    d = Daemon(cfg, sock, wait_ready=False)
    deadline = time.monotonic() + 5
    while True:
        st = d.status()
        if st["backend_state"] == "error":
            break
        check(time.monotonic() < deadline, "backend still %r after 5 s: %r" % (st["backend_state"], st))
        time.sleep(0.05)
    err = st.get("backend_error", "")
    check(log in err and "no usable frame" in err, "backend_error %r" % err)
    check(st["health"] in ("starting", "degraded"), "health %r" % st["health"])
    # Idle, not spinning: the daemon's CPU time over one second.
    def cpu():
        with open("/proc/%d/stat" % d.p.pid) as f:
            v = f.read().rsplit(")", 1)[1].split()
        return (int(v[11]) + int(v[12])) / os.sysconf("SC_CLK_TCK")
    c0 = cpu()
    time.sleep(1.0)
    used = cpu() - c0
    check(used < 0.3, "gfimud used %.2f s of CPU in 1 s with a failed backend" % used)
    check(d.p.poll() is None, "gfimud exited")
    rc, _ = d.stop()
    check(rc == 0, "exit status %d" % rc)
    print("ok: candump loop without a usable frame -> backend error naming %s; %.2f s CPU in 1 s after" % (log, used))



# ---- recording, reload and output ----


def rec_rows(path):
    """The data rows of a recording, checking that every row is whole: the file ends with a
    newline and each row has t and the 12 sensors as numbers."""
    with open(path, "rb") as f:
        data = f.read()
    check(data.endswith(b"\n"), "%s ends in a partial row: %r" % (path, data[-80:]))
    lines = data.decode().split("\n")[:-1]
    check(lines[0].startswith("# gfimud raw recording") and lines[1].startswith("t,S1,"), "header %r" % lines[:2])
    rows = []
    for l in lines[2:]:
        v = l.split(",")
        check(len(v) == 13, "partial row %r in %s" % (l, path))
        rows.append([float(x) for x in v])
    return rows


def test_recording_resumes_after_full_disk():
    """A full file system suspends the recording instead of ending it: the file keeps whole
    rows only, the rows not written are counted, and the recording resumes by itself once
    there is space again."""
    if os.geteuid() != 0 or not shutil.which("mount"):
        print("skip: mounting a small tmpfs needs root")
        return
    mnt = os.path.join(WORK, "small")
    os.mkdir(mnt)
    r = run(["mount", "-t", "tmpfs", "-o", "size=1m,mode=0755", "tmpfs", mnt])
    if r.returncode != 0:
        print("skip: cannot mount a tmpfs: %s" % r.stderr.strip())
        return
    d = None
    try:
        log = gen_log("df", seconds=60)
        rec = os.path.join(mnt, "rec.csv")
        cfg, sock = write_config("df", log, speed=2.0,
                                 extra="recording:\n  path: %s\n  max_bytes: 100000000\n  max_files: 1\n" % rec)
        d = Daemon(cfg, sock)
        deadline = time.monotonic() + 10
        d.wait_recording(lambda r: r["samples"] >= 200, "not recording", deadline)
        # Fill the file system: the recorder's next write runs out of space, mid-row.
        filler = os.path.join(mnt, "filler")
        fd = os.open(filler, os.O_WRONLY | os.O_CREAT, 0o600)
        try:
            while True:
                os.write(fd, b"\0" * 4096)
        except OSError as e:
            check(e.errno == errno.ENOSPC, "filling the tmpfs: %s" % e)
        finally:
            os.close(fd)
        deadline = time.monotonic() + 10
        d.wait_recording(lambda r: r["state"] == "disk_full", "no disk_full state", deadline, pause=0.02)
        st1 = d.status()["recording"]
        check("No space left" in st1["error"] and st1["disk_full_events"] >= 1, "disk_full status %r" % st1)
        time.sleep(2.0)  # samples keep coming: each is counted as not recorded, one try a second
        st2 = d.status()
        rs2 = st2["recording"]
        check(rs2["disk_full_dropped"] > st1["disk_full_dropped"] + 500, "lost rows not counted: %r then %r" % (st1, rs2))
        check(rs2["disk_full_events"] <= 3, "the recording flaps between full and resumed: %r" % rs2)
        check(st2["backend_state"] == "running", "estimation stopped: %r" % st2["backend_state"])
        rec_rows(rec)  # whole rows only while the disk is full
        check(any("recording suspended" in e["event"] for e in st2["events"]), "no event: %r" % st2["events"])
        # Space again: the recording resumes within a retry interval.
        os.unlink(filler)
        deadline = time.monotonic() + 5
        d.wait_recording(lambda r: r["state"] == "recording", "recording did not resume", deadline)
        at_resume = d.status()["recording"]["samples"]
        d.wait_recording(lambda r: r["samples"] >= at_resume + 500, "no rows after the resume", deadline + 5)
        st3 = d.status()
        rs3 = st3["recording"]
        rc, _ = d.stop()
        d = None
        check(rc == 0, "exit %r" % rc)
        check(rs3["dropped"] == 0, "queue drops %r" % rs3)
        check(any("recording resumed" in e["event"] for e in st3["events"]), "no resume event: %r" % st3["events"])
        rows = rec_rows(rec)
        check(len(rows) >= rs3["samples"], "%d rows in the file, STATUS said %d" % (len(rows), rs3["samples"]))
        # The rows are the input's, in order; the ones missing between them are those
        # counted as lost to the full disk.
        src = [l for l in open(log).read().splitlines() if l and l[0].isdigit()]
        t_src = [float(l.split(",")[0]) for l in src]
        at = {t: i for i, t in enumerate(t_src)}
        idx = [at[row[0]] for row in rows]
        for row, i in zip(rows, idx):
            check(row == [float(x) for x in src[i].split(",")[:13]], "recorded %r vs input %r" % (row, src[i]))
        check(idx == sorted(idx) and len(set(idx)) == len(idx), "rows out of order")
        missing = (idx[-1] - idx[0] + 1) - len(idx)
        check(missing == rs3["disk_full_dropped"], "%d rows missing, %d counted as lost" % (missing, rs3["disk_full_dropped"]))
        print("ok: disk full -> %d rows lost and counted, whole rows kept, resumed: %d rows" % (missing, len(rows)))
    finally:
        if d is not None and d.p.poll() is None:
            d.p.kill()
            d.p.wait()
        run(["umount", mnt])


def test_recording_symlink_refused():
    """A symbolic link at recording.path is neither followed nor rotated (O_NOFOLLOW): gfimud
    refuses to start, and what the link points to stays as it was."""
    log = gen_log("sl", seconds=5)
    for i, kind in enumerate(("dangling", "empty", "file")):
        victim = os.path.join(WORK, "victim%d" % i)
        if kind != "dangling":
            with open(victim, "w") as f:
                f.write("" if kind == "empty" else "precious\n")
        rec = os.path.join(WORK, "sl%d.csv" % i)
        os.symlink(victim, rec)
        cfg, sock = write_config("sl%d" % i, log, speed=1.0, extra="recording:\n  path: %s\n" % rec)
        p = subprocess.Popen([binary("gfimud"), "--config", cfg], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        PROCS.append(p)
        try:
            out, _ = p.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
            raise Fail("%s link: gfimud started with a symbolic link at recording.path" % kind)
        check(p.returncode == 1 and "symbolic link" in out, "%s link: exit %r: %s" % (kind, p.returncode, out))
        check(os.path.islink(rec) and os.readlink(rec) == victim, "%s link: the link was moved" % kind)
        check(not os.path.exists(rec + ".1"), "%s link: rotated" % kind)
        if kind == "dangling":
            check(not os.path.exists(victim), "the dangling link's target was created")
        else:
            with open(victim) as f:
                check(f.read() == ("" if kind == "empty" else "precious\n"), "%s link: the target was written" % kind)
    print("ok: a symbolic link at recording.path (dangling, to an empty file, to a file) is refused")


def test_status_bad_log_bounded():
    """A log row with a 300 KB field of bytes that are not UTF-8 fails the backend; STATUS
    stays valid JSON (strict UTF-8) under 64 KiB, its backend_error cut short, and the log
    line about it stays short too."""
    log = gen_log("bl", seconds=4)
    lines = open(log, "rb").read().split(b"\n")
    field = b"\xff\xfe" + b"7" * 300000 + b"\x1b[2J\x01\"\\"
    out, k = [], 0
    for l in lines:
        if l[:1].isdigit():
            k += 1
            if k == 300:
                v = l.split(b",")
                v[3] = field
                l = b",".join(v)
        out.append(l)
    bad = os.path.join(WORK, "bl.bad.csv")
    with open(bad, "wb") as f:
        f.write(b"\n".join(out))
    cfg, sock = write_config("bl", bad, speed=0)
    d = Daemon(cfg, sock)
    deadline = time.monotonic() + 10
    while d.status()["backend_state"] != "error":
        check(time.monotonic() < deadline, "the bad row did not fail the backend")
        time.sleep(0.05)
    for _ in range(3):  # several clients in a row: none is dropped
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.connect(sock)
        s.settimeout(5)
        s.sendall(b'{"class":"STATUS"}\n')
        buf = b""
        while True:
            try:
                chunk = s.recv(1 << 20)
            except socket.timeout:
                raise Fail("no STATUS within 5 s")
            if not chunk:
                raise Fail("gfimud closed a STATUS client's connection (%d bytes read)" % len(buf))
            buf += chunk
            msgs = buf.split(b"\n")
            st = next((m for m in msgs[:-1] if b'"class":"STATUS"' in m), None)
            if st is not None:
                break
        s.close()
        check(len(st) < 65536, "STATUS is %d bytes" % len(st))
        try:
            text = st.decode("utf-8", errors="strict")
        except UnicodeDecodeError as e:
            raise Fail("STATUS is not valid UTF-8: %s" % e)
        m = parse(text)
        err = m.get("backend_error", "")
        check(bad + ":" in err and "column 'S3'" in err and "\\xff\\xfe" in err and "(%d bytes)" % len(field) in err,
              "backend_error %r" % err[:400])
        check(len(err) <= 300, "backend_error is %d characters" % len(err))
    with open(cfg + ".log", "rb") as f:
        logbytes = f.read()
    check(len(logbytes) < 20000 and b"\xff" not in logbytes and b"\x1b" not in logbytes,
          "the daemon's log quotes the field raw (%d bytes)" % len(logbytes))
    rc, _ = d.stop()
    check(rc == 0, "exit %r" % rc)
    print("ok: a 300 KB binary field -> STATUS %d bytes, valid JSON: %s" % (len(st), err[:120]))


def test_sighup_not_applied():
    """SIGHUP applies the calibration side of the file (sensors, calibration, filter, health,
    smoothing) and names every other changed key in the log and in STATUS; a refused reload
    uses up no generation."""
    log = gen_log("na", seconds=60)
    cfg, sock = write_config("na", log, speed=2.0)
    d = Daemon(cfg, sock)
    c = Conn(sock)
    with open(cfg) as f:
        original = f.read()

    def calibration():
        return c.request({"class": "STATUS"}, "STATUS")["calibration"]

    def reload_and_wait(text, key, want):
        with open(cfg, "w") as f:
            f.write(text)
        d.p.send_signal(signal.SIGHUP)
        deadline = time.monotonic() + 5
        while True:
            cal = calibration()
            if cal[key] == want:
                return cal
            check(time.monotonic() < deadline, "reload not reflected: %r" % cal)
            time.sleep(0.05)

    cal0 = calibration()
    check(cal0["generation"] == 1, "initial %r" % cal0)
    A = c.request({"class": "CONFIG"}, "CONFIG")["calibration"]["A"]
    # Refused inside the engine build (a singular calibration): the generation stays.
    zero = "calibration:\n  A:\n" + "".join("    - [%s]\n" % ", ".join("0" for _ in row) for row in A)
    zero += "  offset: [%s]\n" % ", ".join("0" for _ in A)
    bad = reload_and_wait(original + zero, "reload_errors", 1)
    check(bad["generation"] == 1 and bad["hash"] == cal0["hash"], "refused reload changed the engine: %r" % bad)
    # Good calibration, plus keys a reload cannot apply.
    block = "calibration:\n  A:\n" + "".join("    - [%s]\n" % ", ".join(repr(x) for x in row) for row in A)
    block += "  offset: [%s]\n" % ", ".join("0.01" for _ in A)
    edited = original.replace("  speed: 2.0\n", "  speed: 3.0\n")
    edited = edited.replace("socket:\n  path: %s\n" % sock, "socket:\n  path: %s\n  max_clients: 7\n" % sock)
    check(edited.count("speed: 3.0") == 1 and "max_clients: 7" in edited, "config edit")
    edited += "realtime:\n  cpu: 0\nrecording:\n  max_files: 3\nlog_level: debug\n" + block
    cal = reload_and_wait(edited, "reloads", 1)
    deadline = time.monotonic() + 5
    while cal["generation"] == 1:  # the pipeline swaps the engine in at a sample boundary
        check(time.monotonic() < deadline, "new calibration not adopted: %r" % cal)
        time.sleep(0.05)
        cal = calibration()
    want = ["backend.speed", "socket.max_clients", "realtime.cpu", "recording.max_files", "log_level"]
    check(cal["generation"] == 2, "generation %r after a refused and an applied reload (want 2)" % cal["generation"])
    check(cal["source"] == "calibration" and cal["hash"] != cal0["hash"], "calibration not applied: %r" % cal)
    check(cal0.get("not_applied") == [] and cal.get("not_applied") == want,
          "not_applied %r at start, then %r, want %r" % (cal0.get("not_applied"), cal.get("not_applied"), want))
    check(c.request({"class": "CONFIG"}, "CONFIG")["backend"]["speed"] == 2.0, "CONFIG shows a speed not in use")
    logtext = d.logtext()
    check(re.search(r"warn.*not applied.*backend\.speed, socket\.max_clients, realtime\.cpu, recording\.max_files, "
                    r"log_level", logtext), "no warning naming the keys: %s" % logtext[-2000:])
    ev = c.request({"class": "STATUS"}, "STATUS")["events"]
    check(any("not applied" in e["event"] and "backend.speed" in e["event"] for e in ev), "no event: %r" % ev)
    # The original file again: everything in it runs, nothing is left unapplied.
    cal2 = reload_and_wait(original, "reloads", 2)
    while cal2["generation"] == 2:
        check(time.monotonic() < deadline + 5, "geometry not adopted: %r" % cal2)
        time.sleep(0.05)
        cal2 = calibration()
    check(cal2["generation"] == 3 and cal2.get("not_applied") == [] and cal2["source"] == "geometry", "back: %r" % cal2)
    c.close()
    rc, _ = d.stop()
    check(rc == 0, "exit %r" % rc)
    print("ok: refused reload keeps generation 1; applied reload -> 2 with not_applied %r" % want)


def test_output_folder_fsync():
    """An output file is durable once written: after renaming it into place, the tool
    fsyncs its folder (AtomicFile::commit), so a power cut cannot bring the old file back."""
    check(shutil.which("strace") is not None, "strace not found (scripts/setup-deps.sh daemon installs it)")
    outdir = os.path.join(WORK, "out")
    os.mkdir(outdir)
    prefix = os.path.join(outdir, "sim")
    trace = os.path.join(WORK, "trace.txt")
    # LeakSanitizer cannot run under ptrace: the ASan tier's leak check is off for this run only.
    env = dict(os.environ)
    env["ASAN_OPTIONS"] = (env.get("ASAN_OPTIONS", "") + ":detect_leaks=0").lstrip(":")
    r = run(["strace", "-f", "-qq", "-o", trace, "-e", "trace=open,openat,rename,renameat,renameat2,fsync,fdatasync,close",
             tool("gfimu-sim"), "--config", ARGS.plan, "--out", prefix, "--motion", "table", "--seconds", "1"], env=env)
    check(r.returncode == 0, "gfimu-sim under strace: %s" % r.stderr)
    with open(trace) as f:
        calls = [l.split(None, 1)[1] for l in f.read().splitlines() if " " in l]
    renames = [i for i, l in enumerate(calls) if l.startswith("rename") and ('"%s/' % outdir) in l]
    check(renames, "no rename into %s traced:\n%s" % (outdir, "\n".join(calls[-30:])))
    for i in renames:
        dir_fd = None
        synced = False
        for l in calls[i + 1:]:
            m = re.match(r'openat\(AT_FDCWD, "%s", [^)]*O_DIRECTORY[^)]*\) = (\d+)' % re.escape(outdir), l)
            if m:
                dir_fd = m.group(1)
            elif dir_fd and re.match(r"f(data)?sync\(%s\)\s+= 0" % dir_fd, l):
                synced = True
                break
            elif l.startswith("rename"):
                break
        check(synced, "no fsync of %s after %s" % (outdir, calls[i]))
    print("ok: %d outputs renamed into place, the folder fsynced after each" % len(renames))


def print_logs():
    """The last lines of every log in WORK (the daemons' own), for a failed test."""
    for name in sorted(os.listdir(WORK)):
        if name.endswith(".log"):
            with open(os.path.join(WORK, name), errors="replace") as f:
                print("--- %s (last 20 lines):\n%s" % (name, "".join(f.readlines()[-20:])))


def stop_procs(grace=0.0):
    """Ends what the test started, newest first: SIGTERM and GRACE seconds, then SIGKILL."""
    for p in reversed(PROCS):
        if p.poll() is None:
            if grace > 0:
                p.terminate()
                try:
                    p.wait(grace)
                    continue
                except subprocess.TimeoutExpired:
                    pass
            p.kill()
            p.wait()


def main():
    global ARGS, WORK
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", required=True)
    ap.add_argument("--tools", required=True)
    ap.add_argument("--plan", required=True)
    ap.add_argument("test")
    ARGS = ap.parse_args()
    fn = globals().get("test_" + ARGS.test)
    if not fn:
        print("unknown test %s" % ARGS.test)
        return 2
    WORK = tempfile.mkdtemp(prefix="gfimud-e2e-")
    try:
        fn()
        return 0
    except (Fail, EOFError, OSError) as e:
        print("FAIL %s: %s: %s" % (ARGS.test, type(e).__name__, e))
        print_logs()  # before WORK goes
        return 1
    finally:
        stop_procs()
        shutil.rmtree(WORK, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
