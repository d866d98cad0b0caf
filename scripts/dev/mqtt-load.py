#!/usr/bin/env python3
"""How many units x rate one mosquitto broker takes: one gfimud replays the sample log
(tests/data/sample-table.csv, looped, 250 Hz) and UNITS gfimu-mqtt bridges, each with its
own mqtt.unit, publish it at RATE Hz to a mosquitto on a free loopback port; one
mosquitto_sub on gfimu/# counts what arrives. Each unit publishes 2 x RATE messages a
second (state and imu), plus its status every 5 s.

usage: nice -n 19 scripts/dev/mqtt-load.py --build BUILD [--units 100] [--rate 10]
                                            [--seconds 20] [--warmup 5] [--qos 0]
Prints one line: units, rate, expected and received messages/s, loss %, CPU load.
Everything it starts is stopped on exit; the temporary folder is removed.
"""
import argparse, os, pwd, shutil, signal, socket, subprocess, sys, tempfile, threading, time

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def which(name):
    p = shutil.which(name) or shutil.which(name, path="/usr/sbin:/usr/bin")
    if not p:
        sys.exit("mqtt-load: %s not found (scripts/setup-deps.sh test installs mosquitto, mosquitto-clients)" % name)
    return p


def cpu_times():
    with open("/proc/stat") as f:
        v = [int(x) for x in f.readline().split()[1:]]
    return sum(v), v[3] + v[4]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--build", required=True)
    ap.add_argument("--units", type=int, default=100)
    ap.add_argument("--rate", type=float, default=10.0)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--warmup", type=float, default=5.0)
    ap.add_argument("--qos", type=int, default=0)
    a = ap.parse_args()
    work = tempfile.mkdtemp(prefix="gfimu-mqtt-load-")
    procs = []
    try:
        port = free_port()
        conf = os.path.join(work, "mosquitto.conf")
        with open(conf, "w") as f:
            f.write("user %s\nlistener %d 127.0.0.1\nallow_anonymous true\npersistence false\n"
                    "max_queued_messages 100000\n" % (pwd.getpwuid(os.getuid()).pw_name, port))
        broker = subprocess.Popen([which("mosquitto"), "-c", conf], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        procs.append(broker)
        sock = os.path.join(work, "gfimu.sock")
        cfg = os.path.join(work, "gfimu.yaml")
        with open(os.path.join(ROOT, "tests/data/sample-unit.yaml")) as f:
            text = f.read()
        with open(cfg, "w") as f:
            f.write(text)
            f.write("backend:\n  type: replay\n  file: %s\n  speed: 1\n  loop: true\n"
                    % os.path.join(ROOT, "tests/data/sample-table.csv"))
            f.write("socket:\n  path: %s\n  max_clients: %d\n" % (sock, max(128, 2 * a.units + 8)))
            f.write("log_level: warn\n")
            f.write("mqtt:\n  host: 127.0.0.1\n  port: %d\n  rate: %g\n  qos: %d\n" % (port, a.rate, a.qos))
        procs.append(subprocess.Popen([os.path.join(a.build, "src/daemon/gfimud"), "--config", cfg],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        deadline = time.monotonic() + 10
        while not os.path.exists(sock):
            if time.monotonic() > deadline:
                sys.exit("mqtt-load: gfimud did not open its socket")
            time.sleep(0.05)
        counts = {"n": 0}
        sub = subprocess.Popen([which("mosquitto_sub"), "-h", "127.0.0.1", "-p", str(port), "-t", "gfimu/#",
                                "-q", str(a.qos), "-F", "%t"], stdout=subprocess.PIPE, text=True)
        procs.append(sub)

        def count():
            for line in sub.stdout:
                if not line.endswith("/status\n"):
                    counts["n"] += 1
        threading.Thread(target=count, daemon=True).start()
        bridge = os.path.join(a.build, "src/bridge/gfimu-mqtt")
        for i in range(a.units):
            procs.append(subprocess.Popen([bridge, "--config", cfg, "--unit", "unit-%04d" % i],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        time.sleep(a.warmup)
        n0, c0, t0 = counts["n"], cpu_times(), time.monotonic()
        time.sleep(a.seconds)
        n1, c1, t1 = counts["n"], cpu_times(), time.monotonic()
        alive = sum(1 for p in procs[3:] if p.poll() is None)
        got = (n1 - n0) / (t1 - t0)
        want = a.units * a.rate * 2
        busy = 1 - (c1[1] - c0[1]) / max(1, c1[0] - c0[0])
        print("units %d rate %g Hz qos %d: expected %.0f msg/s, received %.0f msg/s, loss %.1f %%, "
              "bridges alive %d, CPU busy %.0f %% of %d" % (a.units, a.rate, a.qos, want, got,
                                                            max(0.0, 100 * (1 - got / want)), alive, 100 * busy,
                                                            os.cpu_count()))
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
