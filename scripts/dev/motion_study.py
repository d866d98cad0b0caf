#!/usr/bin/env python3
"""Realistic-motion study: the paper's UKF against gfimu's estimator on hand-held-like
motion and the rotation table.

Units: irregular 12-sensor units (four nodes within +-3..5 cm, tilted non-orthogonal
triads, 0.03 m/s^2 noise) and the paper-like unit. Motions (gfimu-sim): 'hand' (pauses,
slow drifts, reversals, flicks up to ~1400 deg/s over tremor), 'hand-busy' (no pauses),
'hand-translate' (slow turns, translations of 1-6 m/s^2), 'table'. Rates 286 Hz (hand) and 250 Hz (table).

  scripts/dev/motion_study.py --bin build/src --out DIR [--grid] [--filter KEY=VALUE ...]

--grid searches the paper filter's best single constant tuning (process_noise dw and a_B)
over the whole set. Prints w RMS per log and error by |w| band.
"""
import argparse, itertools, os, sys
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from gfimu_study import DEG, load, random_unit, run  # noqa: E402
BANDS = [0, 17, 60, 200, 1e9]  # deg/s
MOTIONS = 'hand,hand-busy,hand-translate'


def make_set(a):
    rng = np.random.default_rng(a.seed)
    logs = []
    for i in range(a.units):
        unit = os.path.join(a.out, 'unit%d.yaml' % i)
        random_unit(rng, unit + '.new', rng.uniform(0.03, 0.05))  # drawn every run: the rng sequence stays
        if os.path.exists(unit):
            os.remove(unit + '.new')  # keep the unit the cached logs were simulated from
        else:
            os.rename(unit + '.new', unit)
        for motion in a.motions.split(','):
            name = os.path.join(a.out, '%s%d' % (motion, i))
            if not os.path.exists(name + '.csv'):
                run([os.path.join(a.bin, 'gfimu-sim'), '--config', unit, '--out', name, '--motion', motion,
                     '--seconds', str(a.seconds), '--rate', '286', '--seed', str(10 + i), '--linear', str(a.linear)])
            logs.append((name, name + '.true.yaml'))
    name = os.path.join(a.out, 'table')
    if not os.path.exists(name + '.csv'):
        run([os.path.join(a.bin, 'gfimu-sim'), '--config', a.plan, '--out', name, '--motion', 'table',
             '--seconds', str(a.seconds), '--rate', '250', '--seed', '77', '--noise', '0.05'])
    logs.append((name, name + '.true.yaml'))
    return logs


def score(est, truth, warmup=2.0):
    E, T = load(est), load(truth)
    ok = E['t'] >= E['t'][0] + warmup
    w = np.column_stack([T[k][ok] for k in ('wx', 'wy', 'wz')])
    ew = np.column_stack([E[k][ok] - T[k][ok] for k in ('wx', 'wy', 'wz')])
    edw = np.column_stack([E[k][ok] - T[k][ok] for k in ('dwx', 'dwy', 'dwz')])
    ea = np.column_stack([E[k][ok] - T[k][ok] for k in ('ax', 'ay', 'az')])
    nw = np.linalg.norm(w, axis=1) * DEG
    sq = (ew ** 2).sum(1)
    bands = []
    for lo, hi in zip(BANDS[:-1], BANDS[1:]):
        m = (nw >= lo) & (nw < hi)
        bands.append((float(np.sqrt(sq[m].mean() / 3) * DEG) if m.any() else 0.0, float(sq[m].sum() / sq.sum())))
    return {'w': float(np.sqrt(sq.mean() / 3) * DEG), 'dw': float(np.sqrt((edw ** 2).mean()) * DEG),
            'a': float(np.sqrt((ea ** 2).mean())), 'bands': bands}


CHI2_12_95 = 21.026  # 95 % quantile of chi^2 with 12 degrees of freedom (the z-space NIS)


def consistency(est, truth, warmup=2.0):
    """Are the published standard deviations honest? Share of errors within 2 sigma per
    state block (95.4 % if Gaussian and consistent), mean normalised error squared per
    component (NEES per degree of freedom, 1 if consistent) and the z-space NIS (chi^2 with
    12 dof: mean 12, 95 % below 21.03)."""
    E, T = load(est), load(truth)
    ok = E['t'] >= E['t'][0] + warmup
    out = {}
    for blk, keys in (('a', ('ax', 'ay', 'az')), ('w', ('wx', 'wy', 'wz')), ('dw', ('dwx', 'dwy', 'dwz'))):
        e = np.column_stack([E[k][ok] - T[k][ok] for k in keys])
        sd = np.column_stack([E['sd_' + k][ok] for k in keys])
        r = (e / sd) ** 2
        out[blk] = {'within_2sd': float((r <= 4).mean()), 'nees': float(r.mean()), 'n': int(r.size)}
    if 'nis' in E:
        nis = E['nis'][ok]
        out['nis'] = {'mean': float(nis.mean()), 'below_95': float((nis <= CHI2_12_95).mean())}
    return out


def evaluate(a, logs, filt, tag, replay_args=(), consistent=False):
    res = {}
    for name, cfg in logs:
        c = os.path.join(a.out, 'cfg-%s.yaml' % tag)
        with open(c, 'w') as f:
            f.write(open(cfg).read())
            f.write(filt)
        est = os.path.join(a.out, '%s.%s.est.csv' % (os.path.basename(name), tag))
        run([os.path.join(a.bin, 'gfimu-replay'), '--quiet', '--config', c, '--input', name + '.csv', '--output', est]
            + list(replay_args))
        res[os.path.basename(name)] = score(est, name + '.truth.csv')
        if consistent:
            res[os.path.basename(name)]['consistency'] = consistency(est, name + '.truth.csv')
    return res


def total(res):
    return float(np.sqrt(np.mean([r['w'] ** 2 for r in res.values()])))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--bin', required=True)
    ap.add_argument('--plan', default='config/paper-unit.yaml')
    ap.add_argument('--out', required=True)
    ap.add_argument('--units', type=int, default=3)
    ap.add_argument('--seconds', type=float, default=60)
    ap.add_argument('--seed', type=int, default=5)
    ap.add_argument('--motions', default=MOTIONS, help='gfimu-sim motions on each irregular unit')
    ap.add_argument('--linear', type=float, default=1.0, help="scale of the hand's linear acceleration (gfimu-sim --linear)")
    ap.add_argument('--grid', action='store_true')
    ap.add_argument('--grid-dw', default='1,3,10,30,100,300,1000,3000,10000', help='process_noise.dw values')
    ap.add_argument('--grid-a', default='1,3,10,30', help='process_noise.a_B values')
    ap.add_argument('--grid-base', default='', help='filter keys (YAML, two-space indent) for every grid point, e.g. "  model: paper\\n"')
    ap.add_argument('--tag', default='', help='prefix of the output names (to run several studies at once)')
    ap.add_argument('--filter', action='append', default=[], help='extra filter: YAML text appended to each config')
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    logs = make_set(a)
    if a.grid:
        best = None
        for qdw, qa in itertools.product([float(v) for v in a.grid_dw.split(',')], [float(v) for v in a.grid_a.split(',')]):
            filt = 'filter:\n%s  process_noise: {a_B: %g, dw: %g}\n' % (a.grid_base.replace('\\n', '\n'), qa, qdw)
            res = evaluate(a, logs, filt, a.tag + 'grid')
            t = total(res)
            print('dw %6g a_B %4g  w RMS %.3f deg/s  ' % (qdw, qa, t) +
                  ' '.join('%s %.2f' % (k, v['w']) for k, v in res.items()), flush=True)
            if best is None or t < best[0]:
                best = (t, qdw, qa)
        print('best: dw %g a_B %g -> %.3f deg/s' % (best[1], best[2], best[0]))
    for i, f in enumerate(a.filter):
        res = evaluate(a, logs, f.replace('\\n', '\n') + '\n', '%sf%d' % (a.tag, i), consistent=True)
        print('filter %r: w RMS %.3f deg/s' % (f, total(res)))
        for k, v in res.items():
            c = v['consistency']
            print('  %-12s w %.3f dw %.2f a %.4f  bands %s  2sd a/w/dw %.2f/%.2f/%.2f' % (k, v['w'], v['dw'], v['a'],
                  ' '.join('%.2f(%.0f%%)' % (b[0], 100 * b[1]) for b in v['bands']),
                  c['a']['within_2sd'], c['w']['within_2sd'], c['dw']['within_2sd']))


if __name__ == '__main__':
    main()
