"""Typed views of gfimud's STATE, SAMPLE and VERSION messages (docs/protocol.md).

Every number keeps the daemon's SI units: s, m/s^2, rad/s, rad/s^2, rad.
Vectors are tuples of floats. Each object keeps the message it came from
in ``raw``, so members this release does not know stay reachable.
"""

import enum
import time
from dataclasses import dataclass, field
from typing import Dict, Optional, Tuple

from .errors import GfimuError

Vec3 = Tuple[float, float, float]
Quat = Tuple[float, float, float, float]


class Flag(enum.IntFlag):
    """STATE ``flag_bits``: the bit values of docs/protocol.md, "STATE".

    An IntFlag keeps bits it does not name (``enum.KEEP``), so a
    newer daemon's flags survive; the daemon's own names are in
    ``State.flag_names``.
    """

    INITIALISING = 1
    RESET = 2
    REPAIRED = 4
    TIME_FAULT = 8
    INVALID = 16
    SENSOR_FAULT = 32
    DIVERGED = 64
    LOW_RATE = 128
    DEGRADED = 256
    STALE = 512
    STILL = 1024

    @property
    def names(self):
        """The set bits' protocol names ("initialising", ...), low first."""
        return tuple(f.name.lower() for f in Flag
                     if f.value & self.value)


def _vec(msg, key, n, where):
    v = msg.get(key)
    if not isinstance(v, list) or len(v) != n:
        raise GfimuError("%s: member %r is not an array of %d numbers: %r"
                         % (where, key, n, v))
    return tuple(v)


def _num(msg, key, where):
    v = msg.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise GfimuError("%s: member %r is not a number: %r"
                         % (where, key, v))
    return v


@dataclass(frozen=True)
class _Motion:
    """What a STATE and its smoothed object both carry (State lists them)."""

    seq: int
    t: float
    a: Vec3
    w: Vec3
    dw: Vec3
    a_std: Vec3
    w_std: Vec3
    dw_std: Vec3


def _motion(msg, where):
    """_Motion's members, read and checked from a STATE or its smoothed object."""
    d = {"seq": _num(msg, "seq", where), "t": _num(msg, "t", where)}
    for key in ("a", "w", "dw", "a_std", "w_std", "dw_std"):
        d[key] = _vec(msg, key, 3, where)
    return d


@dataclass(frozen=True)
class Smoothed(_Motion):
    """STATE ``smoothed``: the fixed-lag smoothed state of sample ``seq``.

    The members mean what the top-level ones of State do, for the
    earlier sample at ``t`` (``smoothing.lag`` seconds back).
    """

    @classmethod
    def from_dict(cls, msg):
        """The Smoothed of a STATE's ``smoothed`` object."""
        return cls(**_motion(msg, "STATE smoothed"))


@dataclass(frozen=True)
class State(_Motion):
    """One published estimate (a STATE message).

    seq        the backend's sample counter, from 0
    t          the sample's own timestamp, s
    a          specific force in the body frame, m/s^2
    w          angular rate, rad/s
    dw         angular acceleration, rad/s^2
    a_std, w_std, dw_std
               their standard deviations (square roots of diag P)
    flags      Flag (an int): ``flags & Flag.INVALID``, ``flags.names``
    flag_names the daemon's names of the set bits, as sent
    sign_conf  per axis P(the sign of w_i is right), 0.5..1
    q          orientation body -> world, quaternion (w, x, y, z)
    rpy        roll, pitch, yaw (rad, ZYX); yaw is free
    yaw_std    bound on the heading drift so far, rad
    nis        normalised innovation squared of this update
    rx_mono    CLOCK_MONOTONIC (s) when the backend delivered the sample
    pub_mono   CLOCK_MONOTONIC (s) when the daemon published it
    t_real     the sample's instant on CLOCK_REALTIME (s since the epoch,
               comparable with time.time(); docs/protocol.md, "Clocks");
               None from a daemon before protocol 1.4
    smoothed   Smoothed, or None: absent (no ``smoothing.lag``) or null
               (none yet, or not across a reset); ``has_smoothing``
               tells the two apart
    raw        the message as parsed JSON
    """

    flags: Flag
    flag_names: Tuple[str, ...]
    sign_conf: Vec3
    q: Quat
    rpy: Vec3
    yaw_std: float
    nis: float
    rx_mono: float
    pub_mono: float
    t_real: Optional[float]
    smoothed: Optional[Smoothed]
    has_smoothing: bool
    raw: dict = field(repr=False, compare=False)

    @classmethod
    def from_dict(cls, msg):
        """The State of a parsed STATE message; GfimuError if malformed."""
        where = "STATE seq %r" % (msg.get("seq"),)
        if msg.get("class") != "STATE":
            raise GfimuError("not a STATE: %r" % (msg.get("class"),))
        names = msg.get("flags")
        if not isinstance(names, list):
            raise GfimuError("%s: member 'flags' is not an array: %r"
                             % (where, names))
        sm = msg.get("smoothed")
        return cls(
            **_motion(msg, where),
            flags=Flag(_num(msg, "flag_bits", where)),
            flag_names=tuple(names),
            sign_conf=_vec(msg, "sign_conf", 3, where),
            q=_vec(msg, "q", 4, where), rpy=_vec(msg, "rpy", 3, where),
            yaw_std=_num(msg, "yaw_std", where),
            nis=_num(msg, "nis", where),
            rx_mono=_num(msg, "rx_mono", where),
            pub_mono=_num(msg, "pub_mono", where),
            t_real=_num(msg, "t_real", where) if "t_real" in msg else None,
            smoothed=Smoothed.from_dict(sm) if sm is not None else None,
            has_smoothing="smoothed" in msg,
            raw=msg)

    @property
    def x(self):
        """The state vector (a, w, dw) as 9 floats, gfimu-replay's order."""
        return self.a + self.w + self.dw

    @property
    def sd(self):
        """Its standard deviations (a_std, w_std, dw_std), 9 floats."""
        return self.a_std + self.w_std + self.dw_std

    @property
    def usable(self):
        """False for an invalid or stale state (the values are old)."""
        return not self.flags & (Flag.INVALID | Flag.STALE)

    def age(self):
        """Seconds since the backend delivered this sample.

        Valid on the daemon's host only: rx_mono is its CLOCK_MONOTONIC.
        """
        return time.clock_gettime(time.CLOCK_MONOTONIC) - self.rx_mono


def _numbers(msg, key, where, null_ok=False):
    v = msg.get(key)
    if not isinstance(v, list) or not all(
            (x is None and null_ok) or
            (isinstance(x, (int, float)) and not isinstance(x, bool))
            for x in v):
        raise GfimuError("%s: member %r is not an array of numbers: %r"
                         % (where, key, v))
    return tuple(float("nan") if x is None else x for x in v)


@dataclass(frozen=True)
class Sample:
    """One raw sample (a SAMPLE message, ``Client.watch(raw=True)``).

    seq          the backend's sample counter: the State with this seq
                 is the estimate from it (it follows the Sample)
    t            the sample's own timestamp, s (the State's t)
    t_real       the same instant on CLOCK_REALTIME, s since the epoch
    y            the N readings in model order, m/s^2 (NaN: the daemon
                 sent null, a reading that was not a number)
    delay        when each reading was taken after t, s (the backend's
                 measured instants; 0 where it measures none)
    fault        per sensor: faulty or excluded by the sensor-health
                 check after this sample
    temperature  chip (device name) -> die temperature, degC, for the
                 chips whose temperature is known; {} for backends
                 without (a log replay, CAN)
    raw          the message as parsed JSON
    """

    seq: int
    t: float
    t_real: float
    y: Tuple[float, ...]
    delay: Tuple[float, ...]
    fault: Tuple[bool, ...]
    temperature: Dict[str, float]
    raw: dict = field(repr=False, compare=False)

    @classmethod
    def from_dict(cls, msg):
        """The Sample of a parsed SAMPLE message; GfimuError if malformed."""
        where = "SAMPLE seq %r" % (msg.get("seq"),)
        if msg.get("class") != "SAMPLE":
            raise GfimuError("not a SAMPLE: %r" % (msg.get("class"),))
        y = _numbers(msg, "y", where, null_ok=True)
        delay = _numbers(msg, "delay", where)
        fault = msg.get("fault")
        if (not isinstance(fault, list) or len(fault) != len(y) or
                not all(isinstance(b, bool) for b in fault)):
            raise GfimuError("%s: member 'fault' is not %d booleans: %r"
                             % (where, len(y), fault))
        if len(delay) != len(y):
            raise GfimuError("%s: %d delays for %d readings"
                             % (where, len(delay), len(y)))
        temp = msg.get("temperature", {})
        if not isinstance(temp, dict) or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool)
                for v in temp.values()):
            raise GfimuError("%s: member 'temperature' is not an object "
                             "of numbers: %r" % (where, temp))
        return cls(seq=_num(msg, "seq", where), t=_num(msg, "t", where),
                   t_real=_num(msg, "t_real", where), y=y, delay=delay,
                   fault=tuple(fault), temperature=dict(temp), raw=msg)


@dataclass(frozen=True)
class Version:
    """A VERSION message: the daemon's release and protocol version."""

    release: str
    proto_major: int
    proto_minor: int
    raw: dict = field(repr=False, compare=False)

    @classmethod
    def from_dict(cls, msg):
        """The Version of a parsed VERSION message."""
        where = "VERSION"
        return cls(release=str(msg.get("release")),
                   proto_major=_num(msg, "proto_major", where),
                   proto_minor=_num(msg, "proto_minor", where), raw=msg)
