#!/usr/bin/python3
"""Field calibration study: gfimu-calibrate --method static and --method gyro against the
construction plan and the true parameters, on one simulated irregular unit.

The unit: four nodes within +-L (default 0.025 m, a 5 cm unit), tilted non-orthogonal
triads (as scripts/dev/motion_study.py draws them); the real unit differs from its plan by
0.5 mm / 0.5 deg, 1 % scale and 0.1 m/s^2 offsets (one --geom-seed for every run). The
figure of merit is the w RMS (deg/s) of gfimu-replay on a separate hand-held test run.
Targets: static <= 2.5x true and >= 8x better than the plan; gyro <= 1.25x true, and its
clock offset within 1 ms.

usage: field-calibration-study.py BIN_DIR [--out DIR] [--seed N] [--size L]
"""
import argparse
import os
import subprocess
import sys
import tempfile

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from gfimu_study import random_unit  # noqa: E402

DEG = 180 / np.pi


def run(cmd):
    r = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if r.returncode != 0:
        sys.exit('failed: %s\n%s%s' % (' '.join(cmd), r.stdout, r.stderr))
    return r.stdout + r.stderr


def csv(path):
    with open(path) as f:
        lines = [l for l in f if not l.startswith('#')]
    head = lines[0].strip().split(',')
    return head, np.loadtxt(lines[1:], delimiter=',', ndmin=2)


def w_rms(est, truth, warmup=2.0):
    he, e = csv(est)
    ht, t = csv(truth)
    keep = e[:, 0] >= e[0, 0] + warmup
    cols = [he.index(c) for c in ('wx', 'wy', 'wz')]
    tcols = [ht.index(c) for c in ('wx', 'wy', 'wz')]
    d = e[keep][:, cols] - t[keep][:, tcols]
    return np.sqrt((d ** 2).mean()) * DEG


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('bin')
    ap.add_argument('--out', default=None)
    ap.add_argument('--seed', type=int, default=3)
    ap.add_argument('--size', type=float, default=0.025, help='nodes within +-SIZE m')
    ap.add_argument('--gyro-offset', type=float, default=0.0137)
    a = ap.parse_args()
    out = a.out or tempfile.mkdtemp(prefix='gfimu-fieldcal-')
    os.makedirs(out, exist_ok=True)
    sim, cal, rep = (os.path.join(a.bin, p) for p in ('gfimu-sim', 'gfimu-calibrate', 'gfimu-replay'))
    plan = os.path.join(out, 'plan.yaml')
    random_unit(np.random.default_rng(a.seed), plan, a.size)
    real = ['--perturb-mm', '0.5', '--perturb-deg', '0.5', '--scale-std', '0.01', '--offset-std', '0.1',
            '--geom-seed', str(100 + a.seed)]
    p = lambda n: os.path.join(out, n)
    run([sim, '--config', plan, '--out', p('test'), '--motion', 'hand', '--seconds', '60', '--seed', '11'] + real)
    run([sim, '--config', plan, '--out', p('static'), '--motion', 'poses', '--poses', '12', '--pose-seconds', '4',
         '--seed', '12'] + real)
    run([sim, '--config', plan, '--out', p('gyro'), '--motion', 'hand', '--seconds', '120', '--seed', '13',
         '--gyro-out', p('gyro.gyro.csv'), '--gyro-noise', '0.002', '--gyro-offset', str(a.gyro_offset)] + real)
    run([cal, '--config', plan, '--input', p('static.csv'), '--output', p('static.cal.yaml'), '--method', 'static',
         '--quiet'])
    g = run([cal, '--config', plan, '--input', p('gyro.csv'), '--output', p('gyro.cal.yaml'), '--method', 'gyro',
             '--gyro', p('gyro.gyro.csv')])
    offset = float(g.split('clock offset ')[1].split(' ms')[0]) * 1e-3
    rows = []
    for name, cfg in (('construction plan', plan), ('true parameters', p('test.true.yaml')),
                      ('--method static (12 poses of 4 s)', p('static.cal.yaml')),
                      ('--method gyro (2 min hand-held)', p('gyro.cal.yaml'))):
        est = os.path.join(out, 'est-%d.csv' % len(rows))
        run([rep, '--config', cfg, '--input', p('test.csv'), '--output', est, '--quiet'])
        rows.append((name, w_rms(est, p('test.truth.csv'))))
    true = rows[1][1]
    print('unit: nodes within +-%.3f m (seed %d); test run: hand, 60 s' % (a.size, a.seed))
    print('%-36s %12s %10s' % ('parameters', 'w RMS deg/s', 'x true'))
    for name, v in rows:
        print('%-36s %12.4f %10.2f' % (name, v, v / true))
    err = (offset - a.gyro_offset) * 1e3
    print('gyro clock offset: %.4f ms recovered, %.4f ms true (error %+.4f ms)' % (offset * 1e3, a.gyro_offset * 1e3, err))
    plan_v, st, gy = rows[0][1], rows[2][1], rows[3][1]
    checks = [('static <= 2.5x true', st <= 2.5 * true), ('static >= 8x better than the plan', plan_v >= 8 * st),
              ('gyro <= 1.25x true', gy <= 1.25 * true), ('gyro clock offset within 1 ms', abs(err) <= 1.0)]
    for what, ok in checks:
        print('%-4s %s' % ('met' if ok else 'MISS', what))
    print('files in', out)


if __name__ == '__main__':
    main()
