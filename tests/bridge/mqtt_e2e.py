#!/usr/bin/env python3
"""End-to-end tests of gfimu-mqtt: a real gfimud replaying a gfimu-sim log (tests/daemon/
e2e.py's start-up code), the bridge, and a real mosquitto broker on a free loopback port,
started and stopped here; mosquitto_sub (mosquitto-clients) subscribes.

usage: mqtt_e2e.py --bin DIR --tools DIR --bridge DIR --plan paper-unit.yaml TEST
Each TEST is one ctest case (labels "mqtt;daemon"). Every process started here is stopped
before exit, and every temporary file lives in one directory removed at the end.
"""
import argparse, json, os, pwd, shutil, signal, socket, subprocess, sys, tempfile, threading, time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "daemon"))
import e2e  # noqa: E402  (the daemon tests' start-up code)
from e2e import Fail, check  # noqa: E402

ARGS = None
HINT = "scripts/setup-deps.sh test installs it (Debian packages mosquitto, mosquitto-clients, openssl)"


def program(name):
    """A program from PATH or /usr/sbin (Debian's mosquitto); missing is a failure."""
    p = shutil.which(name) or shutil.which(name, path="/usr/sbin:/usr/bin:/sbin")
    check(p is not None, "%s not found: %s" % (name, HINT))
    return p


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Broker:
    """mosquitto on 127.0.0.1:port with `extra` config lines; restartable on the same port."""

    def __init__(self, name, extra="", port=None, host="127.0.0.1"):
        self.port = port or free_port()
        self.conf = os.path.join(e2e.WORK, name + ".mosquitto.conf")
        with open(self.conf, "w") as f:
            # Run as root, mosquitto would switch to its own user, who cannot read this folder.
            f.write("user %s\n" % pwd.getpwuid(os.getuid()).pw_name)
            f.write("listener %d %s\npersistence false\nlog_dest stderr\nlog_type error\nlog_type warning\n"
                    "log_type notice\nlog_type information\n" % (self.port, host))
            f.write(extra if extra else "allow_anonymous true\n")
        self.name = name
        self.p = None
        self.start()

    def start(self):
        self.log = open(os.path.join(e2e.WORK, self.name + ".broker.log"), "a")
        self.p = subprocess.Popen([program("mosquitto"), "-c", self.conf], stdout=self.log, stderr=subprocess.STDOUT)
        e2e.PROCS.append(self.p)
        deadline = time.monotonic() + 10
        while True:
            check(self.p.poll() is None, "mosquitto exited with %s (see %s)" % (self.p.returncode, self.log.name))
            check(time.monotonic() < deadline, "mosquitto did not listen on port %d" % self.port)
            try:
                socket.create_connection(("127.0.0.1", self.port), timeout=1).close()
                return
            except OSError:
                time.sleep(0.05)

    def stop(self):
        self.p.terminate()
        self.p.wait(10)


class Sub:
    """mosquitto_sub -v on `topic`: collects (time, topic, payload) in a thread."""

    def __init__(self, port, topic="gfimu/#", extra=(), host="127.0.0.1"):
        self.msgs = []
        self.lock = threading.Lock()
        cmd = [program("mosquitto_sub"), "-h", host, "-p", str(port), "-t", topic, "-v", "-q", "1"] + list(extra)
        self.p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        e2e.PROCS.append(self.p)
        self.t = threading.Thread(target=self._read, daemon=True)
        self.t.start()

    def _read(self):
        for line in self.p.stdout:
            topic, _, payload = line.rstrip("\n").partition(" ")
            with self.lock:
                self.msgs.append((time.monotonic(), topic, payload))

    def on(self, topic):
        with self.lock:
            return [m[2] for m in self.msgs if m[1] == topic]

    def wait(self, topic, n, timeout, what):
        deadline = time.monotonic() + timeout
        while len(self.on(topic)) < n:
            if self.p.poll() is not None:
                raise Fail("mosquitto_sub exited: %s" % self.p.stderr.read())
            check(time.monotonic() < deadline, "%s: %d of %d messages on %s within %.0f s"
                  % (what, len(self.on(topic)), n, topic, timeout))
            time.sleep(0.05)
        return self.on(topic)

    def stop(self):
        self.p.terminate()
        self.p.wait(5)


def retained(port, topic, extra=()):
    """The retained message of a topic, read by a fresh subscriber (None: none)."""
    r = e2e.run([program("mosquitto_sub"), "-h", "127.0.0.1", "-p", str(port), "-t", topic, "-C", "1", "-W", "3",
                 "--retained-only"] + list(extra))
    return r.stdout.rstrip("\n") if r.returncode == 0 else None


def wait_retained(port, topic, want, timeout, what, extra=()):
    deadline = time.monotonic() + timeout
    while True:
        got = retained(port, topic, extra)
        if got is not None and want(got):
            return got
        check(time.monotonic() < deadline, "%s: retained %s is %r" % (what, topic, (got or "")[:120]))
        time.sleep(0.2)


class Bridge:
    def __init__(self, name, cfg, sock, unit, args=()):
        self.log = open(os.path.join(e2e.WORK, name + ".bridge.log"), "w")
        self.p = subprocess.Popen([os.path.join(ARGS.bridge, "gfimu-mqtt"), "--config", cfg, "--socket", sock,
                                   "--unit", unit] + list(args), stdout=self.log, stderr=subprocess.STDOUT)
        e2e.PROCS.append(self.p)

    def text(self):
        self.log.flush()
        with open(self.log.name) as f:
            return f.read()

    def stop(self, sig=signal.SIGTERM):
        self.p.send_signal(sig)
        try:
            return self.p.wait(10)
        except subprocess.TimeoutExpired:
            self.p.kill()
            raise Fail("gfimu-mqtt did not exit within 10 s of signal %d" % sig)


def once(cfg, sock, unit):
    return e2e.run([os.path.join(ARGS.bridge, "gfimu-mqtt"), "--config", cfg, "--socket", sock, "--unit", unit,
                    "--once"])


def unit_daemon(name, port, mqtt="", seconds=20, seed=1, speed=1.0):
    """A gfimud replaying its own log (looped) and gfimu-replay's estimates of that log."""
    log = e2e.gen_log(name, seconds=seconds, seed=seed)
    _, est = e2e.replay_estimate(log, name)
    cfg, sock = e2e.write_config(name, log, speed=speed, loop=True,
                                 extra="mqtt:\n  host: 127.0.0.1\n  port: %d\n  rate: 0\n  keepalive: 5\n%s" % (port, mqtt))
    return cfg, sock, e2e.Daemon(cfg, sock), est


def check_against_replay(states, imus, est, what):
    """Every published STATE's w (and the imu's angular_velocity) equals gfimu-replay's row
    of the same t (the log is looped: later passes shift t by the file's length)."""
    last = max(est)
    matched = 0
    for payload in states:
        m = e2e.parse(payload)
        check(m["class"] == "STATE", "%s: state topic carries %r" % (what, payload[:80]))
        if m["t"] > last:  # a looped pass restarts the filter's history: the first pass only
            continue
        row = est.get(m["t"])
        check(row is not None, "%s: t=%r is not a sample time of the log" % (what, m["t"]))
        for i in range(3):
            check(e2e.close(m["w"][i], row[4 + i]), "%s: t=%r w[%d] %r, gfimu-replay %r"
                  % (what, m["t"], i, m["w"][i], row[4 + i]))
        matched += 1
    check(matched >= 50, "%s: only %d published states were in gfimu-replay's first pass" % (what, matched))
    for payload in imus[:200]:
        m = json.loads(payload, parse_constant=e2e.no_nan_constant)
        t = m["header"]["stamp"]["sec"] + m["header"]["stamp"]["nanosec"] * 1e-9
        if t > last:
            continue
        row = est[min(est, key=lambda k: abs(k - t))]
        av = m["angular_velocity"]
        for i, k in enumerate("xyz"):
            check(abs(av[k] - row[4 + i]) <= 1e-9 * max(1, abs(row[4 + i])), "%s: imu angular_velocity %r vs %r"
                  % (what, av, row[4:7]))
        cov = m["angular_velocity_covariance"]
        check(len(cov) == 9 and abs(cov[0] - row[13] ** 2) <= 1e-9 * max(1e-12, row[13] ** 2) and cov[1] == 0,
              "%s: angular_velocity_covariance %r, w_std %r" % (what, cov, row[13:16]))
        check(len(m["orientation_covariance"]) == 9 and len(m["linear_acceleration_covariance"]) == 9, "covariances")
    return matched


# ------------------------------------------------------------------------------ tests
def test_publishes_daemon_values():
    """(a) The published w is gfimud's: each STATE on PREFIX/UNIT/state, and the imu
    message, equal gfimu-replay's estimate of the same t."""
    broker = Broker("a")
    sub = Sub(broker.port)
    cfg, sock, d, est = unit_daemon("a", broker.port)
    b = Bridge("a", cfg, sock, "rig-a")
    states = sub.wait("gfimu/rig-a/state", 400, 30, "state messages")
    imus = sub.wait("gfimu/rig-a/imu", 200, 10, "imu messages")
    n = check_against_replay(states, imus, est, "rig-a")
    st = d.status()
    check(st["client_stats"]["overflowed"] == 0, "gfimud dropped the bridge as a slow client: %r" % st["client_stats"])
    check(b.stop() == 0, "exit status on SIGTERM: %s" % b.text())
    print("ok: %d states and their imu equal gfimu-replay's w" % n)


def test_two_units():
    """(b) Two units (two gfimud, two bridges with different mqtt.unit) into one broker:
    each unit's topics carry its own daemon's numbers."""
    broker = Broker("b")
    sub = Sub(broker.port)
    c1, s1, d1, est1 = unit_daemon("u1", broker.port, seed=1)
    c2, s2, d2, est2 = unit_daemon("u2", broker.port, seed=7, mqtt="  topic_prefix: gfimu\n")
    Bridge("u1", c1, s1, "unit-1")
    Bridge("u2", c2, s2, "unit-2")
    st1 = sub.wait("gfimu/unit-1/state", 300, 30, "unit-1")
    st2 = sub.wait("gfimu/unit-2/state", 300, 30, "unit-2")
    n1 = check_against_replay(st1, sub.on("gfimu/unit-1/imu"), est1, "unit-1")
    n2 = check_against_replay(st2, sub.on("gfimu/unit-2/imu"), est2, "unit-2")
    w1 = e2e.parse(st1[10])["w"]
    check(all(e2e.parse(p)["w"] != w1 for p in st2[:50]), "unit-2 carries unit-1's states")
    check(wait_retained(broker.port, "gfimu/unit-1/status", lambda s: '"class":"STATUS"' in s, 10, "unit-1 status"), "")
    check(wait_retained(broker.port, "gfimu/unit-2/status", lambda s: '"class":"STATUS"' in s, 10, "unit-2 status"), "")
    print("ok: two units, %d and %d states matched to their own daemon" % (n1, n2))


def test_broker_restart():
    """(c) The broker goes away and comes back on the same port: the bridge keeps reading
    gfimud (never dropped as a slow client), drops what it cannot send, reconnects with
    back-off and publishing resumes."""
    broker = Broker("c")
    sub = Sub(broker.port)
    cfg, sock, d, _ = unit_daemon("c", broker.port, speed=2.0)
    b = Bridge("c", cfg, sock, "rig-c")
    sub.wait("gfimu/rig-c/state", 100, 30, "before the restart")
    broker.stop()
    sub.stop()
    time.sleep(3.0)  # 1500 states at 500 Hz go nowhere meanwhile
    st = d.status()
    check(st["clients"] >= 1 and st["client_stats"]["overflowed"] == 0,
          "the bridge stopped reading gfimud while the broker was away: %r" % st["client_stats"])
    broker.start()
    t0 = time.monotonic()
    sub = Sub(broker.port)
    sub.wait("gfimu/rig-c/state", 50, 40, "after the restart")
    took = time.monotonic() - t0
    text = b.text()
    check("lost the MQTT broker" in text, "no 'lost the MQTT broker' in the bridge's log:\n" + text)
    check(text.count("connected to the MQTT broker") >= 2, "no reconnection in the log:\n" + text)
    check("messages dropped while the broker was away" in text, "dropped messages not reported:\n" + text)
    check(wait_retained(broker.port, "gfimu/rig-c/status", lambda s: '"class":"STATUS"' in s, 10,
                        "status after the restart"), "")
    check(d.status()["client_stats"]["overflowed"] == 0, "gfimud dropped the bridge as a slow client")
    print("ok: publishing resumed %.1f s after the broker came back; gfimud never dropped the bridge" % took)


def openssl(*args):
    r = e2e.run([program("openssl")] + list(args))
    check(r.returncode == 0, "openssl %s failed: %s" % (" ".join(args[:2]), r.stderr))


def make_pki():
    """A test CA, a server certificate for localhost/127.0.0.1 and a client certificate."""
    d = os.path.join(e2e.WORK, "pki")
    os.mkdir(d)
    p = lambda n: os.path.join(d, n)  # noqa: E731
    openssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2", "-subj", "/CN=gfimu test CA",
            "-keyout", p("ca.key"), "-out", p("ca.pem"))
    with open(p("san.ext"), "w") as f:
        f.write("subjectAltName=DNS:localhost,IP:127.0.0.1\n")
    for name, cn in (("server", "localhost"), ("client", "gfimu-mqtt")):
        openssl("req", "-newkey", "rsa:2048", "-nodes", "-subj", "/CN=" + cn, "-keyout", p(name + ".key"),
                "-out", p(name + ".csr"))
        openssl("x509", "-req", "-in", p(name + ".csr"), "-CA", p("ca.pem"), "-CAkey", p("ca.key"),
                "-CAcreateserial", "-days", "2", "-out", p(name + ".pem"), "-extfile", p("san.ext"))
    return p


def test_tls():
    """(d) TLS with a CA made here: the broker requires a client certificate; the bridge
    with tls {ca, cert, key} publishes; one without the client certificate does not."""
    p = make_pki()
    broker = Broker("d", host="localhost", extra="allow_anonymous true\ncafile %s\ncertfile %s\nkeyfile %s\n"
                    "require_certificate true\n" % (p("ca.pem"), p("server.pem"), p("server.key")))
    tls_args = ["--cafile", p("ca.pem"), "--cert", p("client.pem"), "--key", p("client.key")]
    sub = Sub(broker.port, extra=tls_args, host="localhost")
    tls = "  tls:\n    ca: %s\n    cert: %s\n    key: %s\n" % (p("ca.pem"), p("client.pem"), p("client.key"))
    cfg, sock, d, est = unit_daemon("d", broker.port, mqtt=tls)
    with open(cfg) as f:  # TLS checks the broker's name: connect to localhost, not 127.0.0.1
        text = f.read().replace("host: 127.0.0.1", "host: localhost")
    with open(cfg, "w") as f:
        f.write(text)
    b = Bridge("d", cfg, sock, "rig-tls")
    states = sub.wait("gfimu/rig-tls/state", 200, 30, "state messages over TLS")
    check_against_replay(states, sub.on("gfimu/rig-tls/imu"), est, "rig-tls")
    check(b.stop() == 0, "exit status on SIGTERM: %s" % b.text())
    # Without the client certificate the broker refuses the handshake: --once fails.
    nocert = cfg + ".nocert.yaml"
    with open(nocert, "w") as f:
        f.write(text.replace("    cert: %s\n    key: %s\n" % (p("client.pem"), p("client.key")), ""))
    r = once(nocert, sock, "rig-nocert")
    check(r.returncode == 1, "--once without a client certificate: exit %r, %s" % (r.returncode, r.stdout + r.stderr))
    check(not sub.on("gfimu/rig-nocert/state"), "published without a client certificate")
    print("ok: %d states over TLS with a client certificate; refused without one" % len(states))


def test_wrong_password():
    """(e) A broker with a password file (mosquitto_passwd -b): a wrong password is
    refused with a message naming the cause, --once exits 1, the service keeps retrying
    with back-off; the right one publishes; a world-readable password file is refused."""
    pw = os.path.join(e2e.WORK, "broker.passwd")
    r = e2e.run([program("mosquitto_passwd"), "-c", "-b", pw, "rig", "right-pass"])
    check(r.returncode == 0, "mosquitto_passwd: " + r.stderr)
    os.chmod(pw, 0o600)
    broker = Broker("e", extra="allow_anonymous false\npassword_file %s\n" % pw)
    sub = Sub(broker.port, extra=["-u", "rig", "-P", "right-pass"])
    secret = os.path.join(e2e.WORK, "bridge.pass")
    with open(secret, "w") as f:
        f.write("wrong-pass\n")
    os.chmod(secret, 0o600)
    cfg, sock, d, _ = unit_daemon("e", broker.port, mqtt="  username: rig\n  password_file: %s\n" % secret)
    r = once(cfg, sock, "rig-e")
    out = r.stdout + r.stderr
    check(r.returncode == 1, "--once with a wrong password: exit %r: %s" % (r.returncode, out))
    check("refused the connection" in out and "mqtt.password_file" in out, "refusal not explained: %r" % out)
    b = Bridge("e", cfg, sock, "rig-e")
    deadline = time.monotonic() + 15
    while b.text().count("refused the connection") < 2:
        check(b.p.poll() is None, "the service exited on a refusal: %s" % b.text())
        check(time.monotonic() < deadline, "no retry after a refusal:\n" + b.text())
        time.sleep(0.1)
    check("retrying in" in b.text(), "no back-off in the log:\n" + b.text())
    check(not sub.on("gfimu/rig-e/state"), "states published with a wrong password")
    b.stop()
    with open(secret, "w") as f:
        f.write("right-pass\n")
    r = once(cfg, sock, "rig-e")
    check(r.returncode == 0, "--once with the right password: exit %r: %s" % (r.returncode, r.stdout + r.stderr))
    sub.wait("gfimu/rig-e/state", 1, 10, "state with the right password")
    os.chmod(secret, 0o644)
    r = once(cfg, sock, "rig-e")
    check(r.returncode == 1 and secret in r.stderr and "others" in r.stderr,
          "world-readable password file: exit %r: %s" % (r.returncode, r.stderr))
    print("ok: wrong password refused and retried, the right one publishes, a 0644 file refused")


def test_status_and_will():
    """(f) PREFIX/UNIT/status is retained STATUS; killing the bridge leaves the last will
    "offline" (retained); gfimud going away gives "offline" and its return STATUS again
    (the bridge reconnects to the socket); SIGTERM publishes "offline" and exits 0."""
    broker = Broker("f")
    cfg, sock, d, _ = unit_daemon("f", broker.port)
    topic = "gfimu/rig-f/status"
    is_status = lambda s: s.startswith('{"class":"STATUS"') and '"samples"' in s  # noqa: E731
    b = Bridge("f", cfg, sock, "rig-f")
    wait_retained(broker.port, topic, is_status, 15, "STATUS retained")
    b.stop(signal.SIGKILL)
    wait_retained(broker.port, topic, lambda s: s == "offline", 15, "last will after SIGKILL")
    b = Bridge("f2", cfg, sock, "rig-f")
    wait_retained(broker.port, topic, is_status, 15, "STATUS after the restart")
    d.stop()
    wait_retained(broker.port, topic, lambda s: s == "offline", 15, "offline while gfimud is away")
    check(b.p.poll() is None, "the bridge exited when gfimud went away: %s" % b.text())
    d = e2e.Daemon(cfg, sock)
    wait_retained(broker.port, topic, is_status, 20, "STATUS after gfimud came back")
    sub = Sub(broker.port)
    sub.wait("gfimu/rig-f/state", 20, 20, "states after gfimud came back")
    check(b.stop() == 0, "exit status on SIGTERM: %s" % b.text())
    wait_retained(broker.port, topic, lambda s: s == "offline", 5, "offline after SIGTERM")
    print("ok: retained STATUS, will 'offline' on SIGKILL, 'offline' without gfimud, 'offline' on SIGTERM")


def main():
    global ARGS
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", required=True)
    ap.add_argument("--tools", required=True)
    ap.add_argument("--bridge", required=True)
    ap.add_argument("--plan", required=True)
    ap.add_argument("test")
    ARGS = ap.parse_args()
    e2e.ARGS = ARGS
    fn = globals().get("test_" + ARGS.test)
    if not fn:
        print("unknown test %s" % ARGS.test)
        return 2
    e2e.WORK = tempfile.mkdtemp(prefix="gfimu-mqtt-e2e-")
    try:
        fn()
        return 0
    except (Fail, EOFError, OSError, subprocess.TimeoutExpired, TypeError, KeyError, ValueError) as e:
        print("FAIL %s: %s: %s" % (ARGS.test, type(e).__name__, e))
        e2e.print_logs()
        return 1
    finally:
        e2e.stop_procs(grace=3)
        shutil.rmtree(e2e.WORK, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
