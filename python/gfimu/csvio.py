"""Readers (and a writer) for gfimu's CSV files, stdlib only.

The log CSV (gfimu-sim, the daemon's recordings; src/io/log_csv.hpp):
``#`` comment lines, then a header ``t,<sensors>[,delay_<sensor>...]
[,ref_ax..ref_dwz][,anything]``, then one row per sample. Columns are
matched by name; SI units (s, m/s^2, rad/s, rad/s^2).

The estimate CSV (gfimu-replay --output, and gfimuctl watch --csv with
``seq`` after ``t`` and the smoothed ``s_*`` columns, empty while there
is none): ``t,ax..dwz,sd_ax..sd_dwz,flags,p_sign_wx..p_sign_wz,
qw..qz,roll,pitch,yaw,yaw_std,nis``.

Both readers return a Table of columns (lists of floats, no numpy).
Errors are CsvError: ``FILE:LINE: column 'NAME': reason``.
"""

import math
import os

from .errors import CsvError

DELAY_PREFIX = "delay_"
# gfimud's recording: temp_<chip> columns, a chip's temperature in degC, empty
# while unknown; gfimuctl watch --raw --csv adds t_real and seq. None are
# sensors.
TEMP_PREFIX = "temp_"
_NOT_SENSORS = ("t", "t_real", "seq")
REF_COLUMNS = ("ref_ax", "ref_ay", "ref_az", "ref_wx", "ref_wy", "ref_wz",
               "ref_dwx", "ref_dwy", "ref_dwz")
STATE_COLUMNS = ("ax", "ay", "az", "wx", "wy", "wz", "dwx", "dwy", "dwz")
ESTIMATE_COLUMNS = (("t",) + STATE_COLUMNS
                    + tuple("sd_" + c for c in STATE_COLUMNS)
                    + ("flags", "p_sign_wx", "p_sign_wy", "p_sign_wz",
                       "qw", "qx", "qy", "qz", "roll", "pitch", "yaw",
                       "yaw_std", "nis"))
# Whole numbers in an estimate CSV: read as int.
_INT_COLUMNS = frozenset(("seq", "flags", "s_seq"))
# The log's delay_ columns hold at most this, s (estimation/aligner.hpp).
MAX_DELAY = 0.01


class Table:
    """Columns of a CSV: ``table["wx"]`` is a list, one value a row.

    header    the column names, in file order
    comments  the ``#`` lines before the header, without the ``#``
    path      the file read
    lines     each row's line number in the file (1-based)
    """

    def __init__(self, path, header, comments):
        self.path = path
        self.header = list(header)
        self.comments = list(comments)
        self.columns = {name: [] for name in self.header}
        self.lines = []

    def __getitem__(self, name):
        try:
            return self.columns[name]
        except KeyError:
            raise KeyError("%s has no column %r (header: %s)"
                           % (self.path, name, ",".join(self.header))) \
                from None

    def __contains__(self, name):
        return name in self.columns

    def __len__(self):
        return len(self.lines)

    def row(self, i):
        """Row i as a dict {column: value}."""
        return {name: col[i] for name, col in self.columns.items()}

    def rows(self):
        """Each row as a dict, in file order."""
        for i in range(len(self)):
            yield self.row(i)


class Log(Table):
    """A log CSV.

    sensors  the sensor columns, in file order
    t        the sample times, s
    y        {sensor: readings, m/s^2}
    delays   {sensor: delay_ column, s}, for the sensors that have one
    ref      {ref_ax..ref_dwz: values} when all nine are there, else None
    """

    def __init__(self, path, header, comments, sensors):
        super().__init__(path, header, comments)
        self.sensors = list(sensors)

    @property
    def t(self):
        return self.columns["t"]

    @property
    def y(self):
        return {s: self.columns[s] for s in self.sensors}

    @property
    def delays(self):
        return {s: self.columns[DELAY_PREFIX + s] for s in self.sensors
                if DELAY_PREFIX + s in self.columns}

    @property
    def ref(self):
        if not all(c in self.columns for c in REF_COLUMNS):
            return None
        return {c: self.columns[c] for c in REF_COLUMNS}

    def write(self, path):
        """Writes this log with write_log: comments, sensors, delays,
        references (other columns are dropped)."""
        write_log(path, self.t, self.y, self.delays, self.ref,
                  self.comments)


def _split(line):
    return [f.strip(" \t\r") for f in line.split(",")]


def _where(path, lineno, name=None):
    w = "%s:%d" % (path, lineno)
    return w if name is None else "%s: column '%s'" % (w, name)


def _read(path, table_of_header, parse_field):
    """Reads path: comments, header, rows. table_of_header(header,
    comments, lineno) makes the Table; parse_field(text, name, where)
    returns a field's value."""
    path = os.fspath(path)
    try:
        f = open(path, encoding="utf-8", newline="")
    except OSError as e:
        raise CsvError("%s: cannot open: %s" % (path, e.strerror), path) \
            from None
    with f:
        comments = []
        table = None
        ncol = 0
        try:
            for lineno, raw in enumerate(f, 1):
                line = raw.rstrip("\n")
                text = line.strip(" \t\r")
                if not text or text.startswith("#"):
                    if table is None and text:
                        comments.append(text[1:].strip())
                    continue
                fields = _split(line)
                if table is None:
                    table = table_of_header(fields, comments, lineno)
                    ncol = len(fields)
                    continue
                if len(fields) != ncol:
                    raise CsvError(
                        "%s: expected %d fields as in the header, got %d"
                        % (_where(path, lineno), ncol, len(fields)),
                        path, lineno)
                for name, field in zip(table.header, fields):
                    table.columns[name].append(
                        parse_field(field, name, (path, lineno)))
                table.lines.append(lineno)
        except UnicodeDecodeError as e:
            raise CsvError("%s: not UTF-8 text: %s" % (path, e), path) \
                from None
    if table is None:
        raise CsvError("%s: no header line (expected 't,...')" % path, path)
    return table


def _number(text, name, where):
    path, lineno = where
    if not text:
        raise CsvError("%s: empty field" % _where(path, lineno, name),
                       path, lineno)
    try:
        v = float(text)
    except ValueError:
        raise CsvError("%s: '%s' is not a number"
                       % (_where(path, lineno, name), text[:64]),
                       path, lineno) from None
    if not math.isfinite(v):
        raise CsvError("%s: non-finite value '%s'"
                       % (_where(path, lineno, name), text),
                       path, lineno)
    return v


def _check_header(path, header, lineno):
    seen = set()
    for h in header:
        if h in seen:
            raise CsvError("%s: appears twice" % _where(path, lineno, h),
                           path, lineno)
        seen.add(h)
    if "t" not in seen:
        raise CsvError("%s: header has no 't' column"
                       % _where(path, lineno), path, lineno)


def read_log(path, sensors=None):
    """Reads a log CSV into a Log.

    sensors  the config's sensor names (e.g. from Client.config()):
             each must be a column; the other columns that are not t,
             delay_<sensor> or ref_* are then extras, kept but not
             sensors. None: every such column is a sensor, but for
             temp_<chip> (degC), t_real and seq.

    Every field must be a finite number, as gfimud's reader demands;
    a delay_ value within +/-0.01 s; an empty temp_ field (unknown) is
    None.
    """
    path = os.fspath(path)

    def make(header, comments, lineno):
        _check_header(path, header, lineno)
        if sensors is None:
            names = [h for h in header if h not in _NOT_SENSORS
                     and not h.startswith((DELAY_PREFIX, TEMP_PREFIX))
                     and h not in REF_COLUMNS]
        else:
            names = list(sensors)
            for s in names:
                if s not in header:
                    raise CsvError(
                        "%s: sensor is missing from the header"
                        % _where(path, lineno, s), path, lineno)
        return Log(path, header, comments, names)

    def field(text, name, where):
        if not text and name.startswith(TEMP_PREFIX):
            return None
        v = _number(text, name, where)
        if name.startswith(DELAY_PREFIX) and not abs(v) <= MAX_DELAY:
            raise CsvError("%s: %r s is beyond +/-0.01 s (the instant of "
                           "the reading after t)"
                           % (_where(where[0], where[1], name), v),
                           where[0], where[1])
        return v

    return _read(path, make, field)


def read_estimates(path):
    """Reads an estimate CSV (gfimu-replay --output, gfimuctl watch
    --csv) into a Table; seq, flags and s_seq are ints, empty fields
    (the s_* columns while nothing is smoothed) None."""
    path = os.fspath(path)

    def make(header, comments, lineno):
        _check_header(path, header, lineno)
        return Table(path, header, comments)

    def field(text, name, where):
        if not text and name.startswith("s_"):
            return None
        v = _number(text, name, where)
        if name in _INT_COLUMNS:
            if v != int(v):
                raise CsvError("%s: '%s' is not a whole number"
                               % (_where(where[0], where[1], name), text),
                               where[0], where[1])
            return int(v)
        return v

    return _read(path, make, field)


def write_log(path, t, y, delays=None, ref=None, comments=()):
    """Writes a log CSV that gfimu-replay and gfimud's replay read.

    t         sample times, s (increasing)
    y         {sensor: readings}, in the column order wanted
    delays    {sensor: delay_ values, s}, optional
    ref       {ref_ax..ref_dwz: values}, optional (all nine)
    comments  lines written first, each as ``# text``

    Numbers are written with repr(), the shortest text that reads back
    to the same float. Written to PATH.tmp, then renamed over path.
    """
    path = os.fspath(path)
    names = list(y)
    delays = delays or {}
    cols = [t] + [y[s] for s in names]
    header = ["t"] + names
    for s in names:
        if s in delays:
            header.append(DELAY_PREFIX + s)
            cols.append(delays[s])
    unknown = set(delays) - set(names)
    if unknown:
        raise ValueError("delays for sensors not in y: %s"
                         % ",".join(sorted(unknown)))
    if ref is not None:
        missing = [c for c in REF_COLUMNS if c not in ref]
        if missing:
            raise ValueError("ref lacks " + ",".join(missing))
        header += REF_COLUMNS
        cols += [ref[c] for c in REF_COLUMNS]
    n = len(t)
    for name, col in zip(header, cols):
        if len(col) != n:
            raise ValueError("column %s has %d values, t has %d"
                             % (name, len(col), n))
    tmp = path + ".tmp"
    try:
        with open(tmp, "w", encoding="utf-8") as f:
            for c in comments:
                f.write("# %s\n" % c)
            f.write(",".join(header) + "\n")
            for i in range(n):
                row = [float(col[i]) for col in cols]
                if not all(map(math.isfinite, row)):
                    bad = [h for h, v in zip(header, row)
                           if not math.isfinite(v)]
                    raise ValueError("row %d: non-finite %s"
                                     % (i, ",".join(bad)))
                f.write(",".join(map(repr, row)) + "\n")
        os.replace(tmp, path)
    except BaseException:
        # No partial file: the old one, if any, stays.
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise

