"""gfimu: a Python client of gfimud and readers of gfimu's CSV files.

Standard library only (Python 3.11). docs/python.md describes the API.

    import gfimu
    with gfimu.Client("/run/gfimu/gfimu.sock") as c:
        print(c.get().w)                  # the latest angular rate, rad/s
        for s in c.watch(rate=10, n=20):  # 10 Hz on the samples' clock
            print(s.t, s.w, s.flags.names)
        for m in c.watch(raw=True, n=5):  # each State after its raw Sample
            print(type(m).__name__, m.seq, m.t_real)

    log = gfimu.read_log("run.csv")       # t, sensors, delay_*, ref_*
    est = gfimu.read_estimates("est.csv")  # gfimu-replay --output

Client speaks the socket protocol (POLL, WATCH, STATUS, CONFIG,
VERSION); the shared-memory ring (SHM) is not read by this package:
its layout is the C++ types of the daemon's build. Use ``gfimuctl
watch --shm`` or the C++ ShmWatcher for it.
"""

from .client import DEFAULT_SOCKET, PROTO_MAJOR, Client, Watch
from .csvio import (ESTIMATE_COLUMNS, REF_COLUMNS, Log, Table, read_estimates,
                    read_log, write_log)
from .errors import (ConnectError, ConnectionClosed, CsvError, DaemonError,
                     GfimuError, ProtocolTimeout)
from .state import Flag, Sample, Smoothed, State, Version

__all__ = [
    "Client", "Watch", "DEFAULT_SOCKET", "PROTO_MAJOR",
    "State", "Sample", "Smoothed", "Version", "Flag",
    "read_log", "read_estimates", "write_log", "Log", "Table",
    "ESTIMATE_COLUMNS", "REF_COLUMNS",
    "GfimuError", "ConnectError", "DaemonError", "ProtocolTimeout",
    "ConnectionClosed", "CsvError",
]
