"""The HTTP side of gfimu-web: one page, its assets, and /events.

/events is a text/event-stream (Server-Sent Events) with the events
  hello   once: {"release", "socket", "rate"}
  daemon  on connect and on each change: {"reachable", "socket", "error"}
  status  gfimud's STATUS, once a second while it is reachable
  state   one decimated STATE: {"seq", "t", "a", "w", "dw", "a_std",
          "w_std", "dw_std", "sign_conf", "flags", "rpy", "nis"} (SI)
Two Clients of gfimud feed them (a request on a watching client would
stop its watch): one watches, one asks STATUS. Each reconnects with a
back-off when gfimud goes away, so the page outlives a daemon restart.

No authentication: the server listens on loopback unless told
otherwise (--allow-remote), and on loopback refuses a Host header that
is not a loopback name, so a page of another site cannot read it
through a DNS name rebound to 127.0.0.1.
"""

import argparse
import ipaddress
import json
import os
import queue
import signal
import socket
import socketserver
import sys
import threading
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

from ..client import DEFAULT_SOCKET, Client
from ..errors import GfimuError, ProtocolTimeout
from ..version import RELEASE

PROG = "gfimu-web"
ASSETS = {
    "/": ("index.html", "text/html; charset=utf-8"),
    "/index.html": ("index.html", "text/html; charset=utf-8"),
    "/app.js": ("app.js", "text/javascript; charset=utf-8"),
    "/style.css": ("style.css", "text/css; charset=utf-8"),
}
CSP = ("default-src 'none'; script-src 'self'; style-src 'self'; "
       "connect-src 'self'; img-src 'self' data:; base-uri 'none'; "
       "form-action 'none'; frame-ancestors 'none'")
STATUS_PERIOD = 1.0  # s between STATUS events
STATE_WAIT = 2.0  # s: the longest wait for a state before looking again
KEEPALIVE = 15.0  # s: an SSE comment when nothing else was sent
MAX_STREAMS = 32  # event streams at once (a thread each)
QUEUE_EVENTS = 256  # events buffered per stream; a slow one loses the oldest
BACKOFF_FIRST = 0.25  # s, doubling up to BACKOFF_MAX between reconnects
BACKOFF_MAX = 5.0
LOOPBACK_NAMES = frozenset(("localhost", "127.0.0.1", "::1"))


def _event(name, data):
    text = json.dumps(data, separators=(",", ":"), allow_nan=False)
    return ("event: %s\ndata: %s\n\n" % (name, text)).encode()


def state_payload(s):
    """What the page needs of a State, as a JSON-ready dict."""
    return {"seq": s.seq, "t": s.t, "a": s.a, "w": s.w, "dw": s.dw,
            "a_std": s.a_std, "w_std": s.w_std, "dw_std": s.dw_std,
            "sign_conf": s.sign_conf, "flags": list(s.flag_names),
            "rpy": s.rpy, "nis": s.nis}


class Hub:
    """Fans gfimud's states and STATUS out to the event streams."""

    def __init__(self, socket_path, rate):
        self.socket_path = socket_path
        self.rate = rate
        self.stopping = threading.Event()
        self._lock = threading.Lock()
        self._streams = set()
        self._daemon = {"reachable": False, "socket": socket_path,
                        "error": "connecting"}
        self._status = None

    # -------------------------------------------------------- streams
    def subscribe(self):
        """A queue of encoded events, primed with the current daemon
        state and STATUS; None when MAX_STREAMS are open."""
        q = queue.Queue(QUEUE_EVENTS)
        with self._lock:
            if len(self._streams) >= MAX_STREAMS:
                return None
            q.put_nowait(_event("hello", {"release": RELEASE,
                                          "socket": self.socket_path,
                                          "rate": self.rate}))
            q.put_nowait(_event("daemon", self._daemon))
            if self._status is not None:
                q.put_nowait(self._status)
            self._streams.add(q)
        return q

    def unsubscribe(self, q):
        with self._lock:
            self._streams.discard(q)

    def publish(self, data):
        with self._lock:
            for q in self._streams:
                try:
                    q.put_nowait(data)
                except queue.Full:
                    # A reader that lags loses its oldest event, never
                    # delays the others.
                    try:
                        q.get_nowait()
                    except queue.Empty:
                        pass
                    q.put_nowait(data)

    def _set_daemon(self, reachable, error=None):
        d = {"reachable": reachable, "socket": self.socket_path,
             "error": error}
        with self._lock:
            changed = d != self._daemon
            self._daemon = d
            if not reachable:
                self._status = None
        if changed:
            self.publish(_event("daemon", d))

    # -------------------------------------------------------- feeders
    def start(self):
        for target in (self._watch_states, self._poll_status):
            threading.Thread(target=target, daemon=True).start()

    def _reconnecting(self, body):
        """Runs body(client) on a fresh Client until stopped; between
        connections waits a back-off that grows while they fail.
        body's GfimuError (the daemon gone, a timeout) ends one
        connection; what it says is passed to on_error."""
        backoff = BACKOFF_FIRST
        while not self.stopping.is_set():
            try:
                with Client(self.socket_path, timeout=5.0) as c:
                    backoff = BACKOFF_FIRST
                    body(c)
            except GfimuError as e:
                yield str(e)
            except OSError as e:
                yield "%s: %s" % (self.socket_path, e)
            if self.stopping.wait(backoff):
                return
            backoff = min(2 * backoff, BACKOFF_MAX)

    def _watch_states(self):
        def body(c):
            w = c.watch(rate=self.rate, timeout=STATE_WAIT)
            while not self.stopping.is_set():
                try:
                    s = next(w)
                except ProtocolTimeout:
                    continue  # no sample (a replay that ended): still there
                try:
                    self.publish(_event("state", state_payload(s)))
                except ValueError:
                    pass  # not finite: gfimud publishes none, skip it

        for _ in self._reconnecting(body):
            pass  # _poll_status reports reachability

    def _poll_status(self):
        def body(c):
            while not self.stopping.is_set():
                status = c.status()
                ev = _event("status", status)
                self._set_daemon(True)
                with self._lock:
                    self._status = ev
                self.publish(ev)
                if self.stopping.wait(STATUS_PERIOD):
                    return

        for error in self._reconnecting(body):
            self._set_daemon(False, error)


class Handler(BaseHTTPRequestHandler):
    server_version = "gfimu-web/" + RELEASE

    def log_message(self, fmt, *args):
        pass  # no access log: the page polls nothing, the stream is one GET

    def _host_allowed(self):
        allowed = self.server.allowed_hosts
        host = self.headers.get("Host")
        if allowed is None or host is None:
            return True
        host = host.strip().lower()
        if host.startswith("["):
            host = host[1:host.find("]")] if "]" in host else host
        elif host.count(":") == 1:
            host = host.split(":", 1)[0]
        return host in allowed

    def _plain(self, code, text):
        body = (text + "\n").encode()
        self.send_response(code)
        self.send_header("Content-Type", "text/plain; charset=utf-8")
        self.send_header("Content-Length", str(len(body)))
        self.send_header("X-Content-Type-Options", "nosniff")
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def do_HEAD(self):
        self.do_GET()

    def do_GET(self):
        if not self._host_allowed():
            self._plain(HTTPStatus.FORBIDDEN,
                        "Host %r is not a loopback name (gfimu-web "
                        "--allow-remote serves others)"
                        % self.headers.get("Host"))
            return
        path = self.path.split("?", 1)[0]
        if path == "/events":
            self._events()
            return
        asset = ASSETS.get(path)
        if asset is None:
            self._plain(HTTPStatus.NOT_FOUND, "no such page: %s" % path)
            return
        body = self.server.assets[asset[0]]
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", asset[1])
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-cache")
        self.send_header("Content-Security-Policy", CSP)
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("Referrer-Policy", "no-referrer")
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _events(self):
        hub = self.server.hub
        q = hub.subscribe()
        if q is None:
            self._plain(HTTPStatus.SERVICE_UNAVAILABLE,
                        "%d event streams are open already" % MAX_STREAMS)
            return
        try:
            self.send_response(HTTPStatus.OK)
            self.send_header("Content-Type", "text/event-stream")
            self.send_header("Cache-Control", "no-store")
            self.send_header("X-Content-Type-Options", "nosniff")
            self.end_headers()
            if self.command == "HEAD":
                return
            # The browser's EventSource reconnects after this many ms.
            self.wfile.write(b"retry: 1000\n\n")
            while not hub.stopping.is_set():
                try:
                    data = q.get(timeout=KEEPALIVE)
                except queue.Empty:
                    data = b": keep-alive\n\n"
                self.wfile.write(data)
        except OSError:
            pass  # the browser went away
        finally:
            hub.unsubscribe(q)


class Server(ThreadingHTTPServer):
    daemon_threads = True

    def __init__(self, family, address, hub, assets, allowed_hosts):
        self.address_family = family
        self.hub = hub
        self.assets = assets
        self.allowed_hosts = allowed_hosts
        super().__init__(address, Handler)

    def server_bind(self):
        # HTTPServer's would look the host's name up (getfqdn): a DNS
        # query that a sandbox without network may wait out.
        socketserver.TCPServer.server_bind(self)
        self.server_name = self.server_address[0]
        self.server_port = self.server_address[1]


def parse_listen(text):
    """HOST:PORT (an IPv6 host in brackets) as (host, port)."""
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        raise ValueError("'%s' is not HOST:PORT (e.g. 127.0.0.1:8080)" % text)
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    try:
        port = int(port)
    except ValueError:
        raise ValueError("'%s': port '%s' is not a number" % (text, port)) \
            from None
    if not 0 <= port <= 65535:
        raise ValueError("'%s': port %d is not 0..65535" % (text, port))
    return host, port


def resolve(host, port):
    """(family, sockaddr, every address is loopback) of host:port."""
    try:
        infos = socket.getaddrinfo(host, port, 0, socket.SOCK_STREAM, 0,
                                   socket.AI_PASSIVE)
    except socket.gaierror as e:
        raise GfimuError("--listen %s: %s" % (host, e.strerror)) from None
    loopback = all(
        ipaddress.ip_address(i[4][0].split("%", 1)[0]).is_loopback
        for i in infos)
    return infos[0][0], infos[0][4], loopback


def load_assets():
    folder = os.path.dirname(os.path.abspath(__file__))
    out = {}
    for name, _ in ASSETS.values():
        path = os.path.join(folder, name)
        try:
            with open(path, "rb") as f:
                out[name] = f.read()
        except OSError as e:
            raise GfimuError("%s: cannot read the page: %s"
                             % (path, e.strerror)) from None
    return out


def _rate(text):
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError("'%s' is not a number" % text) \
            from None
    if not 0 < v <= 1000:
        raise argparse.ArgumentTypeError("'%s' is not in (0, 1000] Hz" % text)
    return v


def parser():
    p = argparse.ArgumentParser(
        prog=PROG,
        description="Serve a live dashboard of gfimud: strip charts of the "
        "angular rate w, angular acceleration dw and specific force a (x, y, "
        "z with +/-2 sigma bands; w and dw in degrees on the axes), the sign "
        "confidence, the flags and the daemon's STATUS table, on one page "
        "updated over Server-Sent Events (/events: a state event per "
        "decimated state, a status event each second). It keeps running "
        "while gfimud is down or restarts: the page then says \"daemon not "
        "reachable\" and the server reconnects with a back-off.",
        epilog="Security: the dashboard has no authentication and no "
        "encryption; anyone who reaches its port sees the estimates and the "
        "daemon's status (paths, sensor names, events). It therefore "
        "listens on loopback only, and refuses a --listen address that is "
        "not loopback unless --allow-remote is given; put it behind an "
        "authenticating reverse proxy (or an SSH tunnel) instead where you "
        "can. Exit status: 0 after SIGTERM or SIGINT, 1 on an error (the "
        "address cannot be bound, the page cannot be read), 2 for usage "
        "errors.")
    p.add_argument("--listen", default="127.0.0.1:8080", metavar="HOST:PORT",
                   help="the address to serve on (default 127.0.0.1:8080; "
                   "[::1]:8080 for IPv6; port 0: any free port, printed at "
                   "start)")
    p.add_argument("--allow-remote", action="store_true",
                   help="allow a --listen address that is not loopback (the "
                   "dashboard has no authentication: see below)")
    p.add_argument("--socket", default=DEFAULT_SOCKET, metavar="PATH",
                   help="gfimud's socket (default %s)" % DEFAULT_SOCKET)
    p.add_argument("--rate", type=_rate, default=20.0, metavar="HZ",
                   help="states per second of sample time sent to the page, "
                   "decimated by gfimud (default 20)")
    p.add_argument("--version", action="version",
                   version="%s (gfimu) %s" % (PROG, RELEASE))
    return p


def main(argv=None):
    p = parser()
    args = p.parse_args(argv)
    try:
        host, port = parse_listen(args.listen)
    except ValueError as e:
        p.error("--listen %s" % e)
    try:
        family, addr, loopback = resolve(host, port)
        if not loopback and not args.allow_remote:
            print("%s: --listen %s is not a loopback address: the dashboard "
                  "has no authentication, so it serves this host only unless "
                  "--allow-remote is given" % (PROG, args.listen),
                  file=sys.stderr)
            return 2
        assets = load_assets()
        hub = Hub(args.socket, args.rate)
        allowed = None
        if not args.allow_remote:
            allowed = LOOPBACK_NAMES | {host.lower()}
        try:
            server = Server(family, addr, hub, assets, allowed)
        except OSError as e:
            raise GfimuError("cannot listen on %s: %s"
                             % (args.listen, e.strerror)) from None
    except GfimuError as e:
        print("%s: %s" % (PROG, e), file=sys.stderr)
        return 1

    def stop(signum, frame):
        hub.stopping.set()
        # shutdown() waits for serve_forever(), which runs in this thread.
        threading.Thread(target=server.shutdown, daemon=True).start()

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    bound = server.server_address
    shown = "[%s]" % bound[0] if family == socket.AF_INET6 else bound[0]
    print("%s: serving http://%s:%d/ for gfimud at %s"
          % (PROG, shown, bound[1], args.socket), file=sys.stderr, flush=True)
    hub.start()
    with server:
        server.serve_forever(poll_interval=0.5)
    return 0
