#!/usr/bin/env python3
"""Tests of the gfimu Python package (python/gfimu) against a real gfimud.

usage: test_client.py --bin DIR --tools DIR --plan paper-unit.yaml
       [unittest options]

gfimud replays a gfimu-sim log (no root, no hardware), started by
tests/daemon/e2e.py's Daemon; what the client returns is compared
with gfimu-replay's estimate CSV of the same log and with gfimuctl.
The package comes from PYTHONPATH (ctest: the source tree's python/).
"""

import argparse
import json
import math
import os
import shutil
import sys
import tempfile
import time
import unittest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                "..", "daemon"))
import e2e  # noqa: E402  (the daemon tests' start-up code)

import gfimu  # noqa: E402

RATE = 250  # Hz, the simulated logs' sample rate


def close(a, b, tol=1e-9):
    """a and b equal within tol, relative above 1 (as e2e.py compares)."""
    return abs(a - b) <= tol * max(1.0, abs(a), abs(b))


class Fixture:
    """A daemon replaying a 120 s log in real time, one whose short log
    has ended (its last state stays), and gfimu-replay's estimates of
    both logs, keyed by t."""

    def __init__(self):
        self.log = e2e.gen_log("live", seconds=120, motion="hand", seed=3)
        self.est = self.replay(self.log, "live")
        cfg, self.sock = e2e.write_config("live", self.log, speed=1.0)
        self.daemon = e2e.Daemon(cfg, self.sock)
        self.short_log = e2e.gen_log("ended", seconds=2, seed=4)
        self.short_est = self.replay(self.short_log, "ended")
        cfg, self.ended_sock = e2e.write_config("ended", self.short_log,
                                                speed=20.0)
        self.ended = e2e.Daemon(cfg, self.ended_sock)
        deadline = time.monotonic() + 10
        while self.ended.status()["backend_state"] != "ended":
            if time.monotonic() > deadline:
                raise e2e.Fail("the 2 s log did not end within 10 s")
            time.sleep(0.05)

    def replay(self, log, name):
        path = os.path.join(e2e.WORK, name + ".est.csv")
        r = e2e.run([e2e.tool("gfimu-replay"), "--config", e2e.ARGS.plan,
                     "--input", log, "--output", path, "--quiet"])
        if r.returncode != 0:
            raise e2e.Fail("gfimu-replay failed: " + r.stderr)
        return path

    def stop(self):
        for d in (self.daemon, self.ended):
            d.stop()
            d.log.close()


FIX = None


def setUpModule():
    global FIX
    FIX = Fixture()


def tearDownModule():
    try:
        if FIX is not None:
            FIX.stop()
    finally:
        for p in e2e.PROCS:
            if p.poll() is None:
                p.kill()
                p.wait()


def rows_by_t(est):
    """An estimate Table's rows as {t: row dict}."""
    return {r["t"]: r for r in est.rows()}


class EstimateCase(unittest.TestCase):
    """Comparisons of States with gfimu-replay's rows."""

    @classmethod
    def setUpClass(cls):
        cls.rows = rows_by_t(gfimu.read_estimates(FIX.est))

    def assert_state_matches(self, s, rows):
        self.assertIn(s.t, rows, "t=%r not in gfimu-replay's output" % s.t)
        r = rows[s.t]
        names = gfimu.ESTIMATE_COLUMNS
        for i, v in enumerate(s.x):
            self.assertTrue(close(v, r[names[1 + i]]),
                            "t=%r %s: client %r, replay %r"
                            % (s.t, names[1 + i], v, r[names[1 + i]]))
        for i, v in enumerate(s.sd):
            self.assertTrue(close(v, r[names[10 + i]]),
                            "t=%r %s" % (s.t, names[10 + i]))
        # The CSV's flags are the estimator's bits, the low 8; the Flag
        # bits decode to the names the daemon sent.
        self.assertEqual(int(s.flags) & 0xff, r["flags"])
        self.assertEqual(s.flags.names, s.flag_names)
        for got, col in zip(s.sign_conf + s.q + s.rpy,
                            ("p_sign_wx", "p_sign_wy", "p_sign_wz", "qw",
                             "qx", "qy", "qz", "roll", "pitch", "yaw")):
            self.assertTrue(close(got, r[col]), "t=%r %s" % (s.t, col))
        self.assertTrue(close(s.yaw_std, r["yaw_std"]))
        self.assertTrue(close(s.nis, r["nis"]))


class TestGet(EstimateCase):
    def test_get_is_a_state_of_the_replayed_log(self):
        """get() is a State equal to gfimu-replay's row for its t."""
        with gfimu.Client(FIX.sock) as c:
            s = c.get()
            self.assertIsInstance(s, gfimu.State)
            self.assert_state_matches(s, self.rows)
            self.assertEqual(s.raw["class"], "STATE")
            self.assertEqual(list(s.w), s.raw["w"])
            self.assertEqual(s.seq, s.raw["seq"])
            self.assertFalse(s.has_smoothing)
            self.assertIsNone(s.smoothed)
            # Published on this host a moment ago: CLOCK_MONOTONIC.
            self.assertGreaterEqual(s.pub_mono, s.rx_mono)
            self.assertTrue(0 <= s.age() < 5, s.age())
            time.sleep(0.1)  # 25 samples at 250 Hz, real time
            later = c.get()
            self.assertGreater(later.seq, s.seq)
            self.assert_state_matches(later, self.rows)

    def test_get_equals_gfimuctl_get(self):
        """On a daemon whose log ended, get() and `gfimuctl get` return
        the same last state, which is gfimu-replay's last row."""
        r = e2e.run([e2e.binary("gfimuctl"), "--socket", FIX.ended_sock,
                     "get"])
        self.assertEqual(r.returncode, 0, r.stderr)
        ctl = json.loads(r.stdout)
        with gfimu.Client(FIX.ended_sock) as c:
            s = c.get()
        self.assertEqual(s.seq, ctl["seq"])
        for key in ("a", "w", "dw", "a_std", "w_std", "dw_std", "q", "rpy",
                    "sign_conf"):
            for got, want in zip(getattr(s, key), ctl[key]):
                self.assertTrue(close(got, want),
                                "%s: %r vs gfimuctl %r" % (key, got, want))
        est = gfimu.read_estimates(FIX.short_est)
        self.assertEqual(s.t, est["t"][-1])
        self.assert_state_matches(s, rows_by_t(est))


class TestWatch(EstimateCase):
    def test_watch_n_gives_n_consecutive_states(self):
        """watch(n=50): 50 States of consecutive seq, each equal to
        gfimu-replay's row; the watch stops after the 50th."""
        with gfimu.Client(FIX.sock) as c:
            w = c.watch(n=50)
            self.assertEqual(w.rate, 0)
            states = list(w)
            self.assertTrue(w.closed)
            self.assertIsNone(c._watch)
            # Stopped: the next request's reply is not a stale STATE.
            self.assertIn("samples", c.status())
        self.assertEqual(len(states), 50)
        seqs = [s.seq for s in states]
        self.assertEqual(seqs, list(range(seqs[0], seqs[0] + 50)))
        for s in states:
            self.assert_state_matches(s, self.rows)

    def test_watch_rate_decimates_on_the_samples_clock(self):
        """watch(rate=10): one state per 0.1 s of sample time."""
        with gfimu.Client(FIX.sock) as c:
            w = c.watch(rate=10, n=8)
            self.assertEqual(w.rate, 10)
            states = list(w)
        self.assertEqual(len(states), 8)
        # The first is whatever sample came next; then one per bucket.
        dts = [b.t - a.t for a, b in zip(states[1:], states[2:])]
        for dt in dts:
            self.assertAlmostEqual(dt, 0.1, delta=1.1 / RATE)
        steps = [b.seq - a.seq for a, b in zip(states[1:], states[2:])]
        self.assertEqual(sum(steps), 25 * len(steps))

    def test_request_during_watch_stops_it(self):
        """A request while a watch runs stops the watch first; its
        reply is the right class, and the Watch is then exhausted."""
        with gfimu.Client(FIX.sock) as c:
            w = c.watch()
            first = next(w)
            self.assertIsInstance(first, gfimu.State)
            self.assertEqual(c.config()["n"], 12)
            self.assertTrue(w.closed)
            self.assertEqual(list(w), [])
            s = c.get()
            self.assertGreaterEqual(s.seq, first.seq)
            # A watch used as a context manager stops on leaving it.
            with c.watch(rate=50) as w2:
                next(w2)
            self.assertTrue(w2.closed)
            self.assertEqual(c.version().proto_major, 1)

    def test_watch_timeout(self):
        """A daemon whose log ended sends no state: the watch raises
        ProtocolTimeout after its timeout, not before."""
        with gfimu.Client(FIX.ended_sock) as c:
            w = c.watch(timeout=0.3)
            t0 = time.monotonic()
            with self.assertRaises(gfimu.ProtocolTimeout) as e:
                next(w)
            self.assertGreaterEqual(time.monotonic() - t0, 0.29)
            self.assertIn("no STATE from gfimud within 0.3 s",
                          str(e.exception))
            self.assertIn("samples", c.status())

    def test_bad_rate_is_the_daemons_error(self):
        """watch(rate=-1): DaemonError with the daemon's ERROR text; the
        connection stays usable."""
        with gfimu.Client(FIX.sock) as c:
            with self.assertRaises(gfimu.DaemonError) as e:
                c.watch(rate=-1)
            self.assertIsInstance(e.exception, gfimu.GfimuError)
            self.assertIn("rate", e.exception.message)
            self.assertTrue(str(e.exception).startswith("gfimud: "))
            self.assertIsInstance(c.get(), gfimu.State)


class TestRaw(EstimateCase):
    @classmethod
    def setUpClass(cls):
        super().setUpClass()
        log = gfimu.read_log(FIX.log)
        names = log.sensors
        cls.log_rows = {t: [log.y[n][k] for n in names]
                        for k, t in enumerate(log.t)}

    def test_watch_raw_yields_each_sample_before_its_state(self):
        """watch(raw=True, n=40): a Sample, then the State estimated from
        it (same seq and t), 40 times; each Sample holds the log's row."""
        with gfimu.Client(FIX.sock) as c:
            w = c.watch(raw=True, n=40)
            self.assertTrue(w.raw)
            items = list(w)
            self.assertIn("samples", c.status())  # the watch stopped
        self.assertEqual(len(items), 80)
        for sm, st in zip(items[0::2], items[1::2]):
            self.assertIsInstance(sm, gfimu.Sample)
            self.assertIsInstance(st, gfimu.State)
            self.assertEqual((sm.seq, sm.t), (st.seq, st.t))
            self.assertEqual(list(sm.y), self.log_rows[sm.t])
            self.assertEqual(sm.delay, (0,) * 12)
            self.assertEqual(sm.fault, (False,) * 12)
            self.assertEqual(sm.temperature, {})  # a log replay
            self.assertAlmostEqual(sm.t_real, st.t_real, delta=1e-6)
            self.assert_state_matches(st, self.rows)

    def test_samples_decimated_like_states(self):
        """samples(rate=10, n=6): Samples only, one per 0.1 s."""
        with gfimu.Client(FIX.sock) as c:
            got = list(c.samples(rate=10, n=6))
        self.assertTrue(all(isinstance(m, gfimu.Sample) for m in got))
        self.assertEqual(len(got), 6)
        for a, b in zip(got[1:], got[2:]):
            self.assertAlmostEqual(b.t - a.t, 0.1, delta=1.1 / RATE)

    def test_t_real_is_the_wall_clock_of_the_sample(self):
        """State.t_real: within a few ms of time.time() when received
        (a real-time replay: the instant the row was delivered), and a
        constant offset from t over the watch."""
        lag, diff = [], []
        with gfimu.Client(FIX.sock) as c:
            for s in c.watch(n=200):
                lag.append(time.time() - s.t_real)
                diff.append(s.t_real - s.t)
        self.assertGreater(min(lag), -0.002)
        self.assertLess(sorted(lag)[len(lag) // 2], 0.02)
        self.assertLess(max(lag), 0.25)
        self.assertLess(max(diff) - min(diff), 0.05)
        with gfimu.Client(FIX.sock) as c:
            self.assertLess(abs(time.time() - c.get().t_real), 1.0)

    def test_gfimuctl_raw_csv_and_temperature_columns_read_as_logs(self):
        """gfimuctl watch --raw --csv is a log whose sensors are the
        config's (t_real, seq not sensors); temp_<chip> columns of a
        recording are not sensors either, empty while unknown."""
        r = e2e.run([e2e.binary("gfimuctl"), "--socket", FIX.sock, "watch",
                     "--raw", "--csv", "-n", "20"])
        self.assertEqual(r.returncode, 0, r.stderr)
        path = os.path.join(e2e.WORK, "raw.csv")
        with open(path, "w") as f:
            f.write(r.stdout)
        log = gfimu.read_log(path)
        self.assertEqual(log.sensors, ["S%d" % i for i in range(1, 13)])
        self.assertEqual(len(log.t), 20)
        for k, t in enumerate(log.t):
            self.assertEqual([log.y[n][k] for n in log.sensors],
                             self.log_rows[t])
        self.assertEqual(set(log.delays), set(log.sensors))
        rec = os.path.join(e2e.WORK, "temp.csv")
        with open(rec, "w") as f:
            f.write("# gfimud raw recording\nt,S1,delay_S1,"
                    "temp_/dev/spidev0.0\n0,1.5,0,\n0.004,1.25,0,24.12\n")
        log = gfimu.read_log(rec)
        self.assertEqual(log.sensors, ["S1"])
        self.assertEqual(log["temp_/dev/spidev0.0"], [None, 24.12])

    def test_sample_from_dict_refuses_a_malformed_sample(self):
        msg = {"class": "SAMPLE", "seq": 1, "t": 0.5, "t_real": 1.7e9,
               "y": [1.0, None], "delay": [0, 0], "fault": [False, True],
               "temperature": {"/dev/spidev0.0": 25.5}}
        s = gfimu.Sample.from_dict(msg)
        self.assertTrue(math.isnan(s.y[1]))  # null: not a number
        self.assertEqual(s.fault, (False, True))
        self.assertEqual(s.temperature, {"/dev/spidev0.0": 25.5})
        for key, bad in (("fault", [False]), ("delay", [0]),
                         ("temperature", {"x": "hot"}), ("y", "1,2")):
            with self.assertRaises(gfimu.GfimuError):
                gfimu.Sample.from_dict(dict(msg, **{key: bad}))


class TestSmoothed(unittest.TestCase):
    def test_smoothed_state(self):
        """With smoothing.lag 0.02 s, State.smoothed is the state of the
        sample 5 back (250 Hz) as the daemon sent it; CSV rows of
        gfimuctl watch --csv read it, empty fields as None."""
        cfg, sock = e2e.write_config("smooth", FIX.short_log, speed=1.0,
                                     extra="smoothing:\n  lag: 0.02\n")
        d = e2e.Daemon(cfg, sock)
        try:
            with gfimu.Client(sock) as c:
                states = list(c.watch(n=60))
            r = e2e.run([e2e.binary("gfimuctl"), "--socket", sock, "watch",
                         "-n", "5", "--csv"])
        finally:
            d.stop()
            d.log.close()
        self.assertTrue(all(s.has_smoothing for s in states))
        got = [s for s in states if s.smoothed is not None]
        # None for the first 8 + 5 samples (the sign probe, the lag).
        self.assertGreaterEqual(len(got), 40)
        for s in got:
            m, raw = s.smoothed, s.raw["smoothed"]
            self.assertEqual(m.seq, s.seq - 5)
            self.assertLess(m.t, s.t)
            self.assertEqual((list(m.w), list(m.dw_std)),
                             (raw["w"], raw["dw_std"]))
        self.assertEqual(r.returncode, 0, r.stderr)
        path = os.path.join(e2e.WORK, "smooth-watch.csv")
        lines = r.stdout.splitlines()
        # A row while nothing is smoothed (after a reset): empty s_ fields.
        lines.append(",".join(lines[-1].split(",")[:33] + [""] * 20))
        with open(path, "w") as f:
            f.write("\n".join(lines) + "\n")
        w = gfimu.read_estimates(path)
        self.assertEqual(w.header[33:35], ["s_seq", "s_t"])
        self.assertEqual(w["s_seq"][0], w["seq"][0] - 5)
        self.assertIsInstance(w["s_seq"][0], int)
        self.assertIsNone(w.row(5)["s_wz"])
        self.assertEqual(w.row(5)["wz"], w["wz"][4])  # the same state


class TestRequests(unittest.TestCase):
    def test_status_config_version(self):
        with gfimu.Client(FIX.sock) as c:
            st = c.status()
            for k in ("release", "uptime", "samples", "dropped", "backend",
                      "backend_state", "health", "clients", "filter",
                      "calibration", "timing"):
                self.assertIn(k, st)
            self.assertEqual(st["backend"], "replay")
            self.assertEqual(st["backend_state"], "running")
            cf = c.config()
            for k in ("n", "sensors", "calibration", "filter", "smoothing",
                      "backend"):
                self.assertIn(k, cf)
            self.assertEqual([s["name"] for s in cf["sensors"]],
                             ["S%d" % i for i in range(1, 13)])
            self.assertEqual(cf["calibration"]["hash"],
                             st["calibration"]["hash"])
            v = c.version()
            self.assertEqual(v, c.greeting)
            self.assertEqual((v.proto_major, v.release),
                             (1, st["release"]))
            self.assertGreaterEqual(v.proto_minor, 4)

    def test_missing_socket_names_the_path(self):
        path = os.path.join(e2e.WORK, "nobody-here.sock")
        with self.assertRaises(gfimu.GfimuError) as e:
            gfimu.Client(path)
        self.assertIsInstance(e.exception, gfimu.ConnectError)
        self.assertIn(path, str(e.exception))
        self.assertIn("is gfimud running?", str(e.exception))
        self.assertEqual(e.exception.path, path)

    def test_not_a_socket(self):
        path = os.path.join(e2e.WORK, "plain-file.sock")
        with open(path, "w"):
            pass
        with self.assertRaises(gfimu.ConnectError) as e:
            gfimu.Client(path)
        self.assertIn(path, str(e.exception))

    def test_closed_client(self):
        c = gfimu.Client(FIX.sock)
        c.close()
        with self.assertRaises(gfimu.ConnectionClosed):
            c.get()

    def test_idle_client_stays_connected(self):
        """The daemon closes a connection that asked nothing for 10 s;
        Client asks VERSION on connecting, so an idle one stays."""
        # 10 s of the daemon's limit plus its 0.1 s check, and margin.
        with gfimu.Client(FIX.ended_sock) as c:
            time.sleep(10.5)
            self.assertIsInstance(c.get(), gfimu.State)


class TestCsv(unittest.TestCase):
    def test_log_round_trip(self):
        """read_log of a gfimu-sim log, written back by write_log (with
        zero delay_ columns), replays to the same estimates."""
        path = e2e.gen_log("csv", seconds=4, seed=5)
        log = gfimu.read_log(path)
        self.assertEqual(log.sensors, ["S%d" % i for i in range(1, 13)])
        self.assertEqual(len(log), 4 * RATE)
        self.assertTrue(log.comments and "gfimu-sim" in log.comments[0],
                        log.comments)
        self.assertIsNone(log.ref)
        self.assertEqual(log.delays, {})
        # The numbers are the file's own text, parsed.
        with open(path) as f:
            lines = [ln for ln in f if not ln.startswith("#")]
        header = lines[0].strip().split(",")
        self.assertEqual(header, log.header)
        last = [float(v) for v in lines[-1].split(",")]
        self.assertEqual(last, [log[h][-1] for h in header])

        log.columns.update({"delay_" + s: [0.0] * len(log)
                            for s in log.sensors})
        log.header += ["delay_" + s for s in log.sensors]
        copy = os.path.join(e2e.WORK, "csv-copy.csv")
        log.write(copy)
        again = gfimu.read_log(copy, sensors=log.sensors)
        self.assertEqual(again.t, log.t)
        self.assertEqual(again.y, log.y)
        self.assertEqual(set(again.delays), set(log.sensors))
        self.assertEqual(again.comments, log.comments)
        a = gfimu.read_estimates(FIX.replay(path, "csv"))
        b = gfimu.read_estimates(FIX.replay(copy, "csv-copy"))
        self.assertEqual(a.header, list(gfimu.ESTIMATE_COLUMNS))
        self.assertEqual(a.columns, b.columns)

    def test_log_with_references(self):
        prefix = os.path.join(e2e.WORK, "ref")
        r = e2e.run([e2e.tool("gfimu-sim"), "--config", e2e.ARGS.plan,
                     "--out", prefix, "--seconds", "1", "--with-ref"])
        self.assertEqual(r.returncode, 0, r.stderr)
        log = gfimu.read_log(prefix + ".csv", sensors=["S1", "S12"])
        self.assertEqual(log.sensors, ["S1", "S12"])
        self.assertEqual(sorted(log.ref), sorted(gfimu.REF_COLUMNS))
        truth = gfimu.read_log(prefix + ".truth.csv")
        # The references are the true motion (eq. 1's inputs).
        self.assertEqual(log.ref["ref_wz"], truth["wz"])

    def test_estimates_of_gfimu_replay_and_gfimuctl(self):
        """read_estimates reads gfimu-replay's output and gfimuctl watch
        --csv's (seq after t, ints), with the same numbers."""
        est = gfimu.read_estimates(FIX.est)
        self.assertEqual(len(est), 120 * RATE)
        self.assertIsInstance(est["flags"][0], int)
        with open(FIX.est) as f:
            f.readline()
            first = [float(v) for v in f.readline().split(",")]
        self.assertEqual(first, [est[h][0] for h in est.header])
        out = os.path.join(e2e.WORK, "watch.csv")
        r = e2e.run([e2e.binary("gfimuctl"), "--socket", FIX.sock, "watch",
                     "-n", "20", "--csv"])
        self.assertEqual(r.returncode, 0, r.stderr)
        with open(out, "w") as f:
            f.write(r.stdout)
        w = gfimu.read_estimates(out)
        self.assertEqual(w.header[:2], ["t", "seq"])
        self.assertEqual(len(w), 20)
        self.assertIsInstance(w["seq"][0], int)
        rows = rows_by_t(est)
        for row in w.rows():
            ref = rows[row["t"]]
            for name in gfimu.ESTIMATE_COLUMNS:
                self.assertTrue(close(row[name], ref[name]), name)

    def test_bad_csv_names_file_line_and_column(self):
        path = os.path.join(e2e.WORK, "bad.csv")
        with open(path, "w") as f:
            f.write("# a comment\nt,S1,delay_S1\n0,1.5,0\n0.004,x,0\n")
        with self.assertRaises(gfimu.CsvError) as e:
            gfimu.read_log(path)
        self.assertEqual(str(e.exception),
                         "%s:4: column 'S1': 'x' is not a number" % path)
        self.assertEqual(e.exception.line, 4)
        cases = {
            "t,S1\n0,1\n1,2,3\n": ":3: expected 2 fields as in the header",
            "t,S1,delay_S1\n0,1,0.5\n": ":2: column 'delay_S1': 0.5 s is",
            "t,S1\n0,nan\n": ":2: column 'S1': non-finite value 'nan'",
            "S1,S2\n1,2\n": ":1: header has no 't' column",
            "t,S1,S1\n": ":1: column 'S1': appears twice",
            "# only a comment\n": ": no header line",
        }
        for text, want in cases.items():
            with open(path, "w") as f:
                f.write(text)
            with self.assertRaises(gfimu.CsvError) as e:
                gfimu.read_log(path)
            self.assertIn(path + want, str(e.exception), text)
        with open(path, "w") as f:
            f.write("t,S1\n0,1\n")
        with self.assertRaises(gfimu.CsvError) as e:
            gfimu.read_log(path, sensors=["S9"])
        self.assertIn(":1: column 'S9': sensor is missing", str(e.exception))
        with self.assertRaises(gfimu.CsvError) as e:
            gfimu.read_log(os.path.join(e2e.WORK, "absent.csv"))
        self.assertIn("absent.csv: cannot open", str(e.exception))

    def test_write_log_refuses_non_finite(self):
        path = os.path.join(e2e.WORK, "nan.csv")
        with self.assertRaises(ValueError):
            gfimu.write_log(path, [0.0, 0.004], {"S1": [1.0, math.nan]})
        self.assertFalse(os.path.exists(path))
        self.assertFalse(os.path.exists(path + ".tmp"))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", required=True)
    ap.add_argument("--tools", required=True)
    ap.add_argument("--plan", required=True)
    args, rest = ap.parse_known_args()
    e2e.ARGS = args
    e2e.WORK = tempfile.mkdtemp(prefix="gfimu-python-")
    try:
        prog = unittest.main(argv=[sys.argv[0]] + rest, exit=False,
                             verbosity=2)
        if prog.result.wasSuccessful():
            return 0
        for name in sorted(os.listdir(e2e.WORK)):  # the daemons' logs
            if name.endswith(".log"):
                with open(os.path.join(e2e.WORK, name),
                          errors="replace") as f:
                    print("--- %s (last 20 lines):\n%s"
                          % (name, "".join(f.readlines()[-20:])))
        return 1
    finally:
        shutil.rmtree(e2e.WORK, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
