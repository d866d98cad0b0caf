"""A client of gfimud's socket protocol (docs/protocol.md), stdlib only.

One Client is one connection. Requests are answered in order, so the
client is not safe to share between threads without a lock of the
caller's. Errors are GfimuError subclasses (errors.py).

The shared-memory ring (the SHM request) is not read here: its layout
is the C++ types of the daemon's build (src/daemon/shm.hpp), read
through seqlocks whose ordering Python cannot express; use
``gfimuctl watch --shm`` or the C++ ShmWatcher for it.
"""

import errno as _errno
import json
import os
import socket
import time

from .errors import (ConnectError, ConnectionClosed, DaemonError,
                     GfimuError, ProtocolTimeout)
from .state import Sample, State, Version

DEFAULT_SOCKET = "/run/gfimu/gfimu.sock"
# The protocol major version this client speaks; a minor one only adds.
PROTO_MAJOR = 1


def _timeout_text(timeout):
    return "%g s" % timeout


class Client:
    """A connection to gfimud.

    path     the daemon's socket (``socket.path`` of its config)
    timeout  seconds to wait for each reply (None: for ever)

    Connecting reads the VERSION greeting (``greeting``) and checks the
    protocol's major version. Use as a context manager, or call close().
    """

    def __init__(self, path=DEFAULT_SOCKET, timeout=5.0):
        self.path = os.fspath(path)
        self.timeout = timeout
        self._buf = bytearray()
        self._watch = None
        self._sock = socket.socket(socket.AF_UNIX,
                                   socket.SOCK_STREAM | socket.SOCK_CLOEXEC)
        try:
            self._sock.settimeout(timeout)
            self._connect()
            first = self._recv(timeout, "VERSION")
            if first.get("class") == "ERROR":
                # A connection refused for socket.max_clients or its
                # user's share: the daemon says why, then closes.
                raise DaemonError(str(first.get("message")))
            if first.get("class") != "VERSION":
                raise GfimuError("%s: first message is not VERSION: %r"
                                 % (self.path, first))
            self.greeting = Version.from_dict(first)
            if self.greeting.proto_major != PROTO_MAJOR:
                raise GfimuError(
                    "%s: gfimud speaks protocol %d.%d, this client %d.x"
                    % (self.path, self.greeting.proto_major,
                       self.greeting.proto_minor, PROTO_MAJOR))
            # The daemon closes a connection that has asked for nothing
            # within 10 s; one request keeps an idle client connected.
            self._request({"class": "VERSION"}, "VERSION")
        except BaseException:
            self._sock.close()
            raise

    def _connect(self):
        try:
            self._sock.connect(self.path)
        except socket.timeout:
            raise ProtocolTimeout("cannot connect to %s within %s"
                                  % (self.path,
                                     _timeout_text(self.timeout))) from None
        except OSError as e:
            hint = {_errno.ENOENT: " (is gfimud running?)",
                    _errno.ECONNREFUSED: " (is gfimud running?)",
                    _errno.EACCES: " (is this user in the socket's group?)"
                    }.get(e.errno, "")
            raise ConnectError("cannot connect to %s: %s%s"
                               % (self.path, os.strerror(e.errno), hint),
                               self.path, e.errno) from None

    # ------------------------------------------------------------ lines
    def _line(self, timeout, want):
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            nl = self._buf.find(b"\n")
            if nl >= 0:
                line = bytes(self._buf[:nl])
                del self._buf[:nl + 1]
                return line
            if deadline is None:
                self._sock.settimeout(None)
            else:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise ProtocolTimeout("no %s from gfimud within %s"
                                          % (want, _timeout_text(timeout)))
                self._sock.settimeout(left)
            try:
                chunk = self._sock.recv(65536)
            except socket.timeout:
                continue  # the deadline check above says so
            except OSError as e:
                raise ConnectionClosed("%s: %s" % (self.path, e)) from None
            if not chunk:
                raise ConnectionClosed(
                    "gfimud closed the connection on %s" % self.path)
            self._buf += chunk

    def _recv(self, timeout, want):
        line = self._line(timeout, want)
        try:
            msg = json.loads(line)
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise GfimuError("%s: not a JSON line (%s): %r"
                             % (self.path, e, line[:200])) from None
        if not isinstance(msg, dict) or "class" not in msg:
            raise GfimuError("%s: message without \"class\": %r"
                             % (self.path, line[:200]))
        return msg

    def _send(self, obj):
        if self._sock.fileno() < 0:
            raise ConnectionClosed("the connection to %s is closed"
                                   % self.path)
        data = json.dumps(obj, separators=(",", ":")).encode() + b"\n"
        try:
            self._sock.settimeout(self.timeout)
            self._sock.sendall(data)
        except socket.timeout:
            raise ProtocolTimeout("cannot send to gfimud within %s"
                                  % _timeout_text(self.timeout)) from None
        except OSError as e:
            raise ConnectionClosed("%s: %s" % (self.path, e)) from None

    def _request(self, obj, want):
        """Sends obj, returns the first reply of class want.

        A watch still running is stopped first: its STATEs could not be
        told from a POLL's reply.
        """
        if self._watch is not None:
            self._watch.close()
        self._send(obj)
        while True:
            msg = self._recv(self.timeout, want)
            cls = msg["class"]
            if cls == want:
                return msg
            if cls == "ERROR":
                raise DaemonError(str(msg.get("message")))
            # STATEs of a watch stopped just now, a late acknowledgement,
            # or a class a newer daemon adds: not the reply.

    # --------------------------------------------------------- requests
    def get(self):
        """The latest estimate (POLL), as a State."""
        return State.from_dict(self._request({"class": "POLL"}, "STATE"))

    def status(self):
        """The daemon's STATUS, as a dict (docs/protocol.md, "STATUS")."""
        return self._request({"class": "STATUS"}, "STATUS")

    def config(self):
        """The daemon's CONFIG (sensors, calibration, filter), a dict."""
        return self._request({"class": "CONFIG"}, "CONFIG")

    def version(self):
        """The daemon's VERSION, asked again, as a Version."""
        return Version.from_dict(self._request({"class": "VERSION"},
                                               "VERSION"))

    def watch(self, rate=None, n=None, timeout=10.0, raw=False):
        """A stream of States: every sample, or decimated to rate Hz.

        rate     Hz on the samples' own clock (the daemon decimates:
                 the first state of each 1/rate s); None or 0: all
        n        stop after n states (None: until closed)
        timeout  the longest wait for a state, s (None: for ever)
        raw      also yield each State's raw Sample, just before it
                 (protocol 1.4: WATCH raw), decimated alike

        Returns a Watch, an iterator; the WATCH is in effect when this
        returns (an invalid rate raises DaemonError here). Leaving a
        ``with`` block, closing it, its n-th state or any other request
        on this client stops the watch.
        """
        return self._start_watch(rate, n, timeout, raw, samples_only=False)

    def samples(self, rate=None, n=None, timeout=10.0):
        """A stream of raw Samples only (WATCH raw; the States skipped).

        rate, timeout as for watch(); n: stop after n samples.
        """
        return self._start_watch(rate, n, timeout, True, samples_only=True)

    def _start_watch(self, rate, n, timeout, raw, samples_only):
        if self._watch is not None:
            self._watch.close()
        req = {"class": "WATCH", "enable": True}
        if rate is not None:
            req["rate"] = rate
        if raw:
            req["raw"] = True
        ack = self._request(req, "WATCH")
        if raw and ack.get("raw") is not True:
            self._request({"class": "WATCH", "enable": False}, "WATCH")
            raise GfimuError("%s: gfimud did not acknowledge raw samples "
                             "(protocol 1.4 needed, it speaks %d.%d)"
                             % (self.path, self.greeting.proto_major,
                                self.greeting.proto_minor))
        self._watch = Watch(self, ack, n, timeout, samples_only)
        return self._watch

    def _stop_watch(self, watch):
        if self._watch is not watch:
            return
        self._watch = None
        if self._sock.fileno() >= 0:
            # In order: after this acknowledgement no STATE of it comes.
            self._request({"class": "WATCH", "enable": False}, "WATCH")

    # -------------------------------------------------------- lifetime
    def close(self):
        """Closes the connection (the daemon then drops this client)."""
        self._watch = None
        self._sock.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __repr__(self):
        return "Client(%r)" % self.path


class Watch:
    """The iterator Client.watch returns: States until n or close().

    ``rate`` is the decimation the daemon acknowledged (0: none);
    ``raw`` whether Samples come too (Client.watch(raw=True)), each
    before the State estimated from it. Client.samples() makes one
    that yields the Samples only and counts n in them.
    """

    def __init__(self, client, ack, n, timeout, samples_only=False):
        self._client = client
        self.rate = ack.get("rate", 0)
        self.raw = ack.get("raw") is True
        self._samples_only = samples_only
        self._left = n
        self._timeout = timeout
        self.closed = False

    def __iter__(self):
        return self

    def __next__(self):
        if self.closed or (self._left is not None and self._left <= 0):
            self.close()
            raise StopIteration
        c = self._client
        want = "SAMPLE" if self._samples_only else "STATE"
        while True:
            msg = c._recv(self._timeout, want)
            cls = msg["class"]
            if cls == "SAMPLE" and self.raw:
                if not self._samples_only:
                    return Sample.from_dict(msg)  # its State follows
                break
            if cls == "STATE" and not self._samples_only:
                break
            if cls == "ERROR":
                raise DaemonError(str(msg.get("message")))
        item = (Sample.from_dict(msg) if cls == "SAMPLE"
                else State.from_dict(msg))
        if self._left is not None:
            self._left -= 1
            if self._left == 0:
                self.close()  # the daemon stops streaming now, not later
        return item

    def close(self):
        """Stops the watch (WATCH enable:false); the client stays open."""
        if self.closed:
            return
        self.closed = True
        self._client._stop_watch(self)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        try:
            self.close()
        except GfimuError:
            if exc[0] is None:
                raise
