#!/usr/bin/python3
"""Sample-instant skew and its compensation (docs/filter.md, "Sample instants").

The chips of a unit are not read at one instant. gfimu-sim --skew S reads node k (here the
four triaxial nodes of an irregular unit, sensors S1-S3, S4-S6, ...) k*S seconds after the
row's t, and writes the matching `delay:` per sensor into its configs. For S = 0, 100 us,
333 us and 1 ms, on fast hand-held motion (gfimu-sim --motion hand and hand-busy, 286 Hz,
the irregular units of motion_study.py), gfimu-replay runs the true unit's config twice:
with `filter.align: false` (every value taken as read at t: uncompensated) and as written,
with the delays (compensated). Prints the w RMS against the truth over the whole set (deg/s,
after a 2 s warm-up) and its ratio to the unskewed logs'.

Acceptance: compensated w RMS at 100 us <= 1.03x and at 333 us <= 1.10x the unskewed.
Exit status 1 when one is missed.

  scripts/dev/skew-study.py [--bin build/src] [--out DIR] [--units 3] [--seconds 60]
"""
import argparse, os, sys, tempfile
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from gfimu_study import DEG, load, random_unit, run  # noqa: E402

SKEWS = [0.0, 100e-6, 333e-6, 1e-3]
TARGETS = {100e-6: 1.03, 333e-6: 1.10}
MOTIONS = ('hand', 'hand-busy')


def squared_w_error(est, truth, warmup=2.0):
    """Sum of squared w errors (rad/s)^2 after the warm-up, and the number of values."""
    E, T = load(est), load(truth)
    ok = E['t'] >= E['t'][0] + warmup
    e = np.column_stack([E[k][ok] - T[k][ok] for k in ('wx', 'wy', 'wz')])
    return float((e ** 2).sum()), e.size


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--bin', default='build/src')
    ap.add_argument('--out', default=None)
    ap.add_argument('--units', type=int, default=3)
    ap.add_argument('--seconds', type=float, default=60.0)
    ap.add_argument('--seed', type=int, default=5)  # motion_study.py's units
    a = ap.parse_args()
    out = a.out or tempfile.mkdtemp(prefix='gfimu-skew-')
    os.makedirs(out, exist_ok=True)
    rng = np.random.default_rng(a.seed)
    units = []
    for i in range(a.units):
        path = os.path.join(out, 'unit%d.yaml' % i)
        random_unit(rng, path, rng.uniform(0.03, 0.05))
        units.append(path)
    sim, replay = os.path.join(a.bin, 'gfimu-sim'), os.path.join(a.bin, 'gfimu-replay')
    # sums[(skew, compensated)] = [squared error, count]
    sums = {}
    for i, unit in enumerate(units):
        for motion in MOTIONS:
            for skew in SKEWS:
                name = os.path.join(out, '%s%d_%g' % (motion, i, skew * 1e6))
                run([sim, '--config', unit, '--out', name, '--motion', motion, '--seconds', str(a.seconds),
                     '--rate', '286', '--seed', str(10 + i), '--skew', repr(skew)])
                cfg = name + '.true.yaml'
                with open(cfg) as f, open(name + '.noalign.yaml', 'w') as g:
                    g.write(f.read() + 'filter:\n  align: false\n')
                for compensated, config in ((False, name + '.noalign.yaml'), (True, cfg)):
                    run([replay, '--config', config, '--input', name + '.csv', '--output', name + '.est.csv', '--quiet'])
                    sq, n = squared_w_error(name + '.est.csv', name + '.truth.csv')
                    acc = sums.setdefault((skew, compensated), [0.0, 0])
                    acc[0] += sq
                    acc[1] += n

    def rms(skew, compensated):
        sq, n = sums[(skew, compensated)]
        return np.sqrt(sq / n) * DEG

    base = rms(0.0, True)
    print('w RMS over %d irregular units x %s, %.0f s at 286 Hz each (deg/s; ratio to no skew)' %
          (a.units, '/'.join(MOTIONS), a.seconds))
    print()
    print('| skew | node 3 late by | uncompensated (align: false) | compensated (delay:) |')
    print('|---|---|---|---|')
    for skew in SKEWS:
        u, c = rms(skew, False), rms(skew, True)
        print('| %g us | %g us | %.3f (%.3fx) | %.3f (%.3fx) |' % (skew * 1e6, 3 * skew * 1e6, u, u / base, c, c / base))
    print()
    ok = True
    for skew, need in TARGETS.items():
        ratio = rms(skew, True) / base
        good = ratio <= need
        ok = ok and good
        print('compensated at %g us: %.3fx the unskewed (target <= %.2fx): %s' %
              (skew * 1e6, ratio, need, 'PASS' if good else 'FAIL'))
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
