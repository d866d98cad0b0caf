#!/usr/bin/env python3
"""Two estimate CSVs of gfimu-replay (one per build, same log and config) compared column by
column: the state columns (ax..dwz) within TOL of each column's largest magnitude (an entry
near zero has no relative precision of its own), the sd columns the same plus 5e-10 of the
entry (they are written with 10 significant digits), t and flags equal.
  usage: compare_estimates.py A.csv B.csv [TOL]      (TOL default 1e-9; exit 1 on a mismatch)
"""
import sys


def rows(path):
    with open(path) as f:
        lines = [l.rstrip("\n") for l in f if not l.startswith("#")]
    return lines[0].split(","), [l.split(",") for l in lines[1:]]


def main():
    if len(sys.argv) not in (3, 4):
        sys.exit(__doc__.strip().splitlines()[-1])
    tol = float(sys.argv[3]) if len(sys.argv) == 4 else 1e-9
    ha, a = rows(sys.argv[1])
    hb, b = rows(sys.argv[2])
    if ha != hb or len(a) != len(b) or not a:
        sys.exit("compare_estimates: FAIL: headers or row counts differ (%d and %d rows)" % (len(a), len(b)))
    states = [c for c in range(len(ha)) if ha[c] in ("ax", "ay", "az", "wx", "wy", "wz", "dwx", "dwy", "dwz")]
    sds = [c for c in range(len(ha)) if ha[c].startswith("sd_")]
    exact = [c for c in range(len(ha)) if ha[c] in ("t", "flags")]
    if len(states) != 9 or len(sds) != 9 or len(exact) != 2:
        sys.exit("compare_estimates: FAIL: %s is not an estimate CSV (header %s)" % (sys.argv[1], ",".join(ha)))
    bad, worst = [], 0.0
    for c in states + sds:
        big = max(abs(float(r[c])) for r in a) or 1.0
        for i, (ra, rb) in enumerate(zip(a, b)):
            x, y = float(ra[c]), float(rb[c])
            d = abs(x - y)
            worst = max(worst, d / big)
            if d > tol * big + (5e-10 * abs(x) if c in sds else 0.0):
                bad.append("row %d (t=%s) %s: %.17g and %.17g" % (i + 1, ra[0], ha[c], x, y))
    for c in exact:
        bad += ["row %d %s: %s and %s" % (i + 1, ha[c], ra[c], rb[c]) for i, (ra, rb) in enumerate(zip(a, b)) if ra[c] != rb[c]]
    if bad:
        print("compare_estimates: FAIL: %d entries differ, e.g.\n  %s" % (len(bad), "\n  ".join(bad[:5])))
        return 1
    print("compare_estimates: %d rows equal within %g of each column's scale (largest difference %.2g)"
          % (len(a), tol, worst))
    return 0


if __name__ == "__main__":
    sys.exit(main())
