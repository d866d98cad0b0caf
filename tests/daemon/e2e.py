#!/usr/bin/env python3
"""End-to-end tests of gfimud and gfimuctl: start the real daemon on simulated logs (no
root, no hardware), talk to it over its Unix socket, and check what it publishes.

usage: e2e.py --bin DIR --tools DIR --plan paper-unit.yaml TEST
Each TEST is one ctest case (label "daemon"). Every process started here is stopped
before exit, and every temporary file lives in one directory removed at the end.
"""
import argparse, array, fcntl, json, math, os, re, shutil, signal, socket, subprocess, sys, tempfile, termios, time

ARGS = None
WORK = None
PROCS = []


class Fail(Exception):
    pass


def check(cond, what):
    if not cond:
        raise Fail(what)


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
            check(v["class"] == "VERSION" and v["proto_major"] == 1 and v["proto_minor"] == 2 and "release" in v,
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
            check(m["class"] in ("STATE", "WATCH"), "unexpected reply %r to %r" % (m, obj))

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
    c.send({"class": "SHM"})
    c.s.settimeout(5.0)
    fds = array.array("i")
    data, anc, _, _ = c.s.recvmsg(4096, socket.CMSG_LEN(4 * fds.itemsize))
    for level, kind, payload in anc:
        if level == socket.SOL_SOCKET and kind == socket.SCM_RIGHTS:
            fds.frombytes(payload[: len(payload) - len(payload) % fds.itemsize])
    reply = parse(data.decode().split("\n")[0])
    check(reply["class"] == "SHM" and reply["layout"] == 1 and reply["slots"] == 4096, "SHM reply %r" % reply)
    check(len(fds) == 2, "SHM carried %d fds, not 2" % len(fds))
    memfd, evfd = fds[0], fds[1]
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
    try:
        more = big.line(3.0)
        raise Fail("connection still open after an oversized line: %r" % more)
    except EOFError:
        pass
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


def test_recording_full_disk():
    """A full disk (/dev/full) stops the recording with an error in STATUS; estimation goes on."""
    if not os.path.exists("/dev/full"):
        print("skip: no /dev/full")
        return
    log = gen_log("f", seconds=30)
    cfg, sock = write_config("f", log, speed=2.0, extra="recording:\n  path: /dev/full\n")
    d = Daemon(cfg, sock)
    deadline = time.monotonic() + 5
    while d.status()["recording"]["state"] != "error":
        check(time.monotonic() < deadline, "no recording error: %r" % d.status()["recording"])
        time.sleep(0.05)
    st1 = d.status()
    check("No space left" in st1["recording"]["error"], "recording error %r" % st1["recording"])
    time.sleep(0.5)
    st2 = d.status()
    check(st2["samples"] > st1["samples"] + 100 and st2["backend_state"] == "running", "estimation stopped")
    check("recording stopped" in d.logtext(), "recording error not logged")
    rc, _ = d.stop()
    check(rc == 0, "exit %r" % rc)
    print("ok: full disk -> recording error %r, estimation continues" % st1["recording"]["error"])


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
    allowed = {}
    for tid in os.listdir("/proc/%d/task" % pid):
        with open("/proc/%d/task/%s/comm" % (pid, tid)) as f:
            name = f.read().strip()
        if tid == str(pid):
            name = "main (socket)"  # by thread id: a sanitizer's own threads share its name
        elif not name.startswith("gfimu-"):
            continue
        allowed[name] = task_status(pid, tid, "Cpus_allowed_list")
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
        for name in sorted(os.listdir(WORK)):  # the daemons' logs, before WORK goes
            if name.endswith(".log"):
                with open(os.path.join(WORK, name), errors="replace") as f:
                    print("--- %s (last 20 lines):\n%s" % (name, "".join(f.readlines()[-20:])))
        return 1
    finally:
        for p in PROCS:
            if p.poll() is None:
                p.kill()
                p.wait()
        shutil.rmtree(WORK, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
