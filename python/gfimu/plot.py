"""gfimu-plot: the estimate over time, from a running gfimud or a CSV.

Four panels on one time axis: the angular rate w, the angular
acceleration dw and the specific force a (x, y, z each, with a band
of +/-2 standard deviations from the state's covariance), and the
sign confidence P(the sign of w_i is right). Spans where the state is
flagged are shaded on every panel. The data stay in SI units; w and
dw are shown in degrees (deg/s, deg/s^2) on the axes only, for people.

Sources: an estimate CSV (gfimu-replay --output, gfimuctl watch --csv)
or gfimud's socket (a rolling window, animated; or, with --image, the
first --count states rendered once). matplotlib is imported only when
something is drawn, so --help and --version need none.
"""

import argparse
import math
import os
import sys
import tempfile
import threading
import time

from . import csvio
from .client import DEFAULT_SOCKET, Client
from .errors import GfimuError, ProtocolTimeout
from .state import Flag
from .version import RELEASE

PROG = "gfimu-plot"
RAD_TO_DEG = 180.0 / math.pi
DPI = 100
# (key, title, y label, scale from SI to the axis's unit)
PANELS = (
    ("w", "angular rate", "\u03c9 (\u00b0/s)", RAD_TO_DEG),
    ("dw", "angular acceleration", "d\u03c9 (\u00b0/s\u00b2)", RAD_TO_DEG),
    ("a", "specific force", "a (m/s\u00b2)", 1.0),
)
AXES = "xyz"
COLOURS = {"x": "#d62728", "y": "#2ca02c", "z": "#1f77b4"}
# The shaded spans: a label, the flag bits that make one, a colour.
# low_rate is where the sign of w is ambiguous: |w| is below
# filter.observability_rate, the centripetal terms (eq. 1) carry
# little information and w comes mostly from integrating dw.
SPANS = (
    ("initialising", Flag.INITIALISING, "#9e9e9e"),
    ("low rate (sign ambiguous)", Flag.LOW_RATE, "#f1c40f"),
    ("sensor fault", Flag.SENSOR_FAULT, "#e67e22"),
    ("diverged / reset", Flag.DIVERGED | Flag.RESET, "#c0392b"),
    ("invalid / time fault / stale",
     Flag.INVALID | Flag.TIME_FAULT | Flag.STALE, "#8e44ad"),
)
STATE_KEYS = tuple(k + c for k in ("a", "w", "dw") for c in AXES)
SIGN_KEYS = tuple("p_sign_w" + c for c in AXES)
COLUMNS = (("t",) + STATE_KEYS + tuple("sd_" + k for k in STATE_KEYS)
           + ("flags",) + SIGN_KEYS)


class Trace:
    """The plotted columns: estimate-CSV names, SI units, one value a row."""

    def __init__(self, source):
        self.source = source
        self.cols = {name: [] for name in COLUMNS}

    @classmethod
    def from_csv(cls, path):
        """The Trace of an estimate CSV; GfimuError naming the file."""
        table = csvio.read_estimates(path)
        for name in COLUMNS:
            if name not in table:
                raise GfimuError(
                    "%s: no column '%s': not an estimate CSV (the file "
                    "gfimu-replay --output or gfimuctl watch --csv writes)"
                    % (path, name))
        if len(table) == 0:
            raise GfimuError("%s: no rows after the header" % path)
        trace = cls(os.fspath(path))
        for name in COLUMNS:
            trace.cols[name] = list(table[name])
        return trace

    def append(self, s):
        """Adds a State as one row."""
        c = self.cols
        c["t"].append(s.t)
        for i, name in enumerate(STATE_KEYS):
            c[name].append(s.x[i])
            c["sd_" + name].append(s.sd[i])
        c["flags"].append(int(s.flags))
        for i, name in enumerate(SIGN_KEYS):
            c[name].append(s.sign_conf[i])

    def trim(self, window):
        """Drops the rows older than window s before the newest."""
        t = self.cols["t"]
        if not t:
            return
        cut = 0
        while cut < len(t) and t[cut] < t[-1] - window:
            cut += 1
        if cut:
            for col in self.cols.values():
                del col[:cut]

    def copy(self):
        other = Trace(self.source)
        other.cols = {k: list(v) for k, v in self.cols.items()}
        return other

    def __len__(self):
        return len(self.cols["t"])

    def __getitem__(self, name):
        return self.cols[name]


def _pyplot(headless):
    """matplotlib.pyplot, with the Agg backend when headless."""
    try:
        import matplotlib
    except ImportError:
        raise GfimuError("matplotlib is not installed for %s (Debian "
                         "package python3-matplotlib)"
                         % sys.executable) from None
    if headless:
        matplotlib.use("Agg")
    elif not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise GfimuError("no display (DISPLAY and WAYLAND_DISPLAY are unset): "
                         "render to a file with --image FILE.png")
    import matplotlib.pyplot as plt
    if not headless and plt.get_backend().lower() in (
            "agg", "pdf", "ps", "svg", "cairo", "template"):
        raise GfimuError("matplotlib has no interactive backend here (%s; "
                         "Debian package python3-tk for TkAgg): render to a "
                         "file with --image FILE.png" % plt.get_backend())
    return plt


def make_figure(plt, size):
    """A figure of size (width, height) pixels and its four panels."""
    fig, axes = plt.subplots(4, 1, sharex=True,
                             figsize=(size[0] / DPI, size[1] / DPI), dpi=DPI,
                             gridspec_kw={"height_ratios": (3, 3, 3, 2)})
    fig.subplots_adjust(left=0.08, right=0.86, top=0.95, bottom=0.1,
                        hspace=0.14)
    return fig, axes


def _shade(ax, t, flags):
    """The flag spans on ax; {label: flagged rows} for the legend."""
    found = {}
    trans = ax.get_xaxis_transform()
    for label, bits, colour in SPANS:
        mask = [bool(f & bits) for f in flags]
        n = sum(mask)
        if n == 0:
            continue
        found[label] = n
        # step="post": row i's span lasts until row i+1.
        ax.fill_between(t, 0, 1, where=mask, step="post", transform=trans,
                        color=colour, alpha=0.25, linewidth=0, label=label,
                        gid="span")
    return found


def draw(fig, axes, trace, note=None):
    """Draws trace on the four panels (cleared first)."""
    t = trace["t"]
    spans = {}
    for ax in axes:
        ax.cla()
        ax.grid(True, linewidth=0.4, alpha=0.5)
    for (key, title, ylabel, scale), ax in zip(PANELS, axes[:3]):
        for c in AXES:
            v = [x * scale for x in trace[key + c]]
            sd = [2.0 * x * scale for x in trace["sd_" + key + c]]
            ax.fill_between(t, [a - b for a, b in zip(v, sd)],
                            [a + b for a, b in zip(v, sd)],
                            color=COLOURS[c], alpha=0.18, linewidth=0)
            ax.plot(t, v, color=COLOURS[c], linewidth=1.0, label=c, gid=c)
        ax.set_ylabel(ylabel)
        ax.set_title(title, loc="left", fontsize=9)
        spans = _shade(ax, t, trace["flags"])
    ax = axes[3]
    for c in AXES:
        ax.plot(t, trace["p_sign_w" + c], color=COLOURS[c], linewidth=1.0,
                label=c, gid=c)
    ax.set_ylim(0.45, 1.02)
    ax.set_ylabel("P(sign of \u03c9 right)")
    ax.set_title("sign confidence", loc="left", fontsize=9)
    _shade(ax, t, trace["flags"])
    ax.set_xlabel("t (s)")
    if t:
        axes[0].set_xlim(t[0], t[-1] if t[-1] > t[0] else t[0] + 1e-3)
    axes[0].legend(handles=axes[0].get_lines(), loc="upper left",
                   bbox_to_anchor=(1.01, 1.0), fontsize=8,
                   title="axis (band: ±2σ)")
    for legend in fig.legends:
        legend.remove()
    if spans:
        fig.legend(
            handles=[h for h in axes[3].collections if h.get_gid() == "span"],
            loc="lower center", ncol=len(spans), fontsize=8, frameon=False)
    head = "%s: %d states" % (trace.source, len(t))
    if t:
        head += ", t %.3f..%.3f s" % (t[0], t[-1])
    if note:
        head += "  [%s]" % note
    fig.suptitle(head, fontsize=10)
    return spans


def axes_summary(fig, axes, trace, spans):
    """What is on the axes, for tests (--dump-axes): limits, the
    plotted arrays' extremes in the axes' units, the flagged rows."""
    panels = []
    for (key, _, ylabel, _), ax in zip(PANELS + (("sign", "", "", 1.0),),
                                       axes):
        series = {}
        for line in ax.get_lines():
            if line.get_gid() in AXES:
                y = [float(v) for v in line.get_ydata()]
                series[line.get_gid()] = {"n": len(y), "min": min(y),
                                          "max": max(y)}
        panels.append({"name": key, "ylabel": ax.get_ylabel(),
                       "xlim": list(ax.get_xlim()),
                       "ylim": list(ax.get_ylim()), "series": series})
    w, h = fig.get_size_inches() * fig.dpi
    return {"source": trace.source, "rows": len(trace),
            "image": {"width": int(round(w)), "height": int(round(h))},
            "panels": panels, "spans": spans}


def _atomic_write(path, write):
    """write(file) into a temporary file beside path, renamed over it."""
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    try:
        fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(path) + ".",
                                   suffix=".tmp", dir=folder)
    except OSError as e:
        raise GfimuError("cannot write %s: %s" % (path, e.strerror)) from None
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)
        os.replace(tmp, path)
    except OSError as e:
        _unlink(tmp)
        raise GfimuError("cannot write %s: %s" % (path, e.strerror)) from None
    except BaseException:
        _unlink(tmp)
        raise


def _unlink(path):
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass


def render(trace, image, size, dump=None):
    """Draws trace into the PNG file image (Agg), and its summary into
    the JSON file dump if given."""
    plt = _pyplot(headless=True)
    fig, axes = make_figure(plt, size)
    spans = draw(fig, axes, trace)
    _atomic_write(image, lambda f: fig.savefig(f, format="png", dpi=DPI))
    if dump:
        import json
        text = json.dumps(axes_summary(fig, axes, trace, spans), indent=1)
        _atomic_write(dump, lambda f: f.write(text.encode() + b"\n"))
    plt.close(fig)


def collect(socket_path, count, rate, timeout):
    """count States from gfimud, decimated to rate Hz, as a Trace."""
    trace = Trace(socket_path)
    with Client(socket_path, timeout=timeout) as c:
        try:
            for s in c.watch(rate=rate, n=count, timeout=timeout):
                trace.append(s)
        except ProtocolTimeout:
            raise GfimuError("%s: %d of %d states within %g s each (is the "
                             "daemon's backend delivering? gfimuctl status)"
                             % (socket_path, len(trace), count,
                                timeout)) from None
    return trace


class LiveFeed(threading.Thread):
    """Watches gfimud into a rolling Trace; reconnects with back-off.

    ``note`` says why there are no new states (None while connected).
    """

    def __init__(self, socket_path, rate, window):
        super().__init__(daemon=True)
        self.socket_path = socket_path
        self.rate = rate
        self.window = window
        self.lock = threading.Lock()
        self.trace = Trace(socket_path)
        self.note = "connecting"

    def run(self):
        backoff = 0.25
        while True:
            try:
                with Client(self.socket_path, timeout=5.0) as c:
                    with self.lock:
                        self.note = None
                    for s in c.watch(rate=self.rate, timeout=None):
                        with self.lock:
                            self.trace.append(s)
                            self.trace.trim(self.window)
                        backoff = 0.25
            except GfimuError as e:
                with self.lock:
                    self.note = "daemon not reachable: %s" % e
            time.sleep(backoff)
            backoff = min(2 * backoff, 5.0)

    def snapshot(self):
        with self.lock:
            return self.trace.copy(), self.note


def show_live(feed, size):
    plt = _pyplot(headless=False)
    from matplotlib.animation import FuncAnimation
    fig, axes = make_figure(plt, size)

    def frame(_):
        trace, note = feed.snapshot()
        draw(fig, axes, trace, note)

    feed.start()
    # Kept referenced until show() returns, or it is collected unrun.
    anim = FuncAnimation(fig, frame, interval=250, cache_frame_data=False)
    plt.show()
    del anim


def show_static(trace, size):
    plt = _pyplot(headless=False)
    fig, axes = make_figure(plt, size)
    draw(fig, axes, trace)
    plt.show()


def _size(text):
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(
            "'%s' is not WIDTHxHEIGHT in pixels, e.g. 1200x900" % text) \
            from None
    if not (200 <= w <= 10000 and 200 <= h <= 10000):
        raise argparse.ArgumentTypeError(
            "%s: each side must be 200..10000 pixels" % text)
    return w, h


def _positive(kind):
    def parse(text):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError("'%s' is not a number" % text) \
                from None
        if not v > 0 or (kind is float and not math.isfinite(v)):
            raise argparse.ArgumentTypeError("'%s' must be > 0" % text)
        return v
    return parse


def parser():
    p = argparse.ArgumentParser(
        prog=PROG,
        description="Plot gfimu's estimate over time: angular rate w, angular "
        "acceleration dw and specific force a (x, y, z, each with a +/-2 "
        "sigma band from the state's standard deviations), and the sign "
        "confidence P(the sign of w_i is right), with the spans where the "
        "state is flagged shaded (initialising; low rate, where the sign of "
        "w is ambiguous; sensor fault; diverged or reset; invalid, time "
        "fault or stale). From an estimate CSV (gfimu-replay --output, "
        "gfimuctl watch --csv), or live from gfimud's socket: a rolling "
        "window in a window of its own, or with --image the next --count "
        "states rendered once. The data are SI units (rad/s, rad/s^2, "
        "m/s^2); w and dw are shown in deg/s and deg/s^2 on the axes.",
        epilog="Exit status: 0 on success, 1 on an error (a file or socket "
        "that cannot be read, an image that cannot be written), 2 for "
        "usage errors. Needs matplotlib (Debian package python3-matplotlib) "
        "to draw; a window needs a display, --image does not.")
    p.add_argument("csv", nargs="?", metavar="ESTIMATES.csv",
                   help="an estimate CSV to plot whole (default: live from "
                   "--socket)")
    p.add_argument("--socket", metavar="PATH",
                   help="gfimud's socket, live (default %s)" % DEFAULT_SOCKET)
    p.add_argument("--window", type=_positive(float), default=10.0,
                   metavar="S", help="live: the seconds of sample time shown "
                   "(default 10)")
    p.add_argument("--rate", type=_positive(float), default=50.0,
                   metavar="HZ", help="live: states per second of sample "
                   "time, decimated by the daemon (default 50)")
    p.add_argument("--image", metavar="FILE.png",
                   help="render a PNG without a display (written to a "
                   "temporary file, then renamed over FILE.png)")
    p.add_argument("--count", type=_positive(int), metavar="N",
                   help="live with --image: the states to render (default "
                   "--window x --rate)")
    p.add_argument("--timeout", type=_positive(float), default=10.0,
                   metavar="S", help="live with --image: the longest wait "
                   "for the daemon and for each state (default 10)")
    p.add_argument("--size", type=_size, default=(1200, 900),
                   metavar="WxH", help="the figure in pixels (default "
                   "1200x900)")
    p.add_argument("--dump-axes", metavar="FILE.json",
                   help="with --image: also write what the axes hold (limits, "
                   "the plotted series' extremes, the flagged rows) as JSON")
    p.add_argument("--version", action="version",
                   version="%s (gfimu) %s" % (PROG, RELEASE))
    return p


def main(argv=None):
    p = parser()
    args = p.parse_args(argv)
    if args.csv is not None and args.socket is not None:
        p.error("give an estimate CSV or --socket, not both")
    if args.dump_axes and not args.image:
        p.error("--dump-axes needs --image")
    if args.csv is None and args.count is not None and not args.image:
        p.error("--count needs --image")
    try:
        if args.csv is not None:
            trace = Trace.from_csv(args.csv)
            if args.image:
                render(trace, args.image, args.size, args.dump_axes)
            else:
                show_static(trace, args.size)
            return 0
        sock = args.socket or DEFAULT_SOCKET
        if args.image:
            count = args.count or max(2, int(round(args.window * args.rate)))
            trace = collect(sock, count, args.rate, args.timeout)
            render(trace, args.image, args.size, args.dump_axes)
        else:
            show_live(LiveFeed(sock, args.rate, args.window), args.size)
        return 0
    except GfimuError as e:
        print("%s: %s" % (PROG, e), file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
