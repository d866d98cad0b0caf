#!/usr/bin/python3
"""Still periods: the zero-rate update and offset tracking against the same filter without.

Simulates (gfimu-sim) a 12-sensor unit (config/gfimu.yaml's geometry, 0.03 m/s^2 noise,
286 Hz) on
  hand-rest         hand-held motion set down in its pauses (w = 0 there)
  hand-rest-drift   the same with a --walk (m/s^2)/sqrt(s) offset random walk
  hand              hand-held motion whose pauses keep the hand's tremor (~1 deg/s)
  slow-turns        steady turns of 1-5 deg/s over the hand's tremor and sway
  slow-turns-quiet  the same turns without tremor or sway (a slowly turning mount)
  hand-busy         hand-held motion without pauses
replays each (gfimu-replay) with the features switched off, one at a time and both, and
prints omega RMS per axis (deg/s; truth from PREFIX.truth.csv, after 2 s) over all samples,
still samples (|w_true| < 3 deg/s), rest samples (w_true = 0: set down) and slow samples
(1-5 deg/s); the rests' share of the squared error; the share of the true rests
(w_true = 0) the detector called still; its false-still rate (samples with |w_true| in
1-5 deg/s flagged still), split by the rate at which gravity turns in the body, |w x g|/|g|
(a turn about the vertical is invisible to the detector); then the acceptance figures, and
the bound on any tracker that sees the offsets only while still: hand-rest-drift with each
sensor's true drift at its latest rest sample subtracted (known exactly, held through the
movement that follows), replayed with the default filter.

  scripts/dev/offset-tracking-study.py --bin BUILD/src --out DIR [--seconds 180] [--seed 11]
      [--walk 0.001] [--filter 'still: {window: 0.4}']   (extra filter: lines, every run)
"""
import argparse, os, sys
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from gfimu_study import DEG, load, run  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
FEATURES = {
    'off': 'zero_rate: false\n  offset_tracking: false',
    'zero_rate': 'zero_rate: true\n  offset_tracking: false',
    'tracking': 'zero_rate: false\n  offset_tracking: true',
    'both': 'zero_rate: true\n  offset_tracking: true',
}
STILL_BIT = 1024  # State flag 'still'


def score(prefix, est):
    t = load(prefix + '.truth.csv')
    e = load(est)
    W = np.c_[t['wx'], t['wy'], t['wz']]
    A = np.c_[t['ax'], t['ay'], t['az']]
    E = np.c_[e['wx'], e['wy'], e['wz']]
    m = t['t'] > 2
    wn = np.linalg.norm(W, axis=1) * DEG
    tilt = np.linalg.norm(np.cross(W, A), axis=1) / np.linalg.norm(A, axis=1) * DEG
    still = (e['flags'].astype(np.int64) & STILL_BIT) != 0
    err = (E - W) * DEG
    rms = lambda sel: float(np.sqrt((err[sel] ** 2).mean())) if sel.any() else float('nan')
    frac = lambda sel: float(still[sel].mean()) if sel.any() else float('nan')
    slow = m & (wn >= 1) & (wn <= 5)
    rest = m & (wn == 0)
    sq = (err ** 2).sum(axis=1)
    bins = [slow & (tilt < 0.5), slow & (tilt >= 0.5) & (tilt < 1), slow & (tilt >= 1)]
    return {'all': rms(m), 'still': rms(m & (wn < 3)), 'rest': rms(rest), 'slow': rms(slow),
            'rest_share': float(sq[rest].sum() / sq[m].sum()), 'rest_found': frac(rest), 'false': frac(slow),
            'bins': [(frac(b), int(b.sum())) for b in bins]}


def held_drift_log(still_log, drift_log, truth, out):
    """drift_log less its true offset drift (drift_log - still_log: same motion and noise) as it
    was at the latest rest sample (w_true = 0), held through each movement."""
    def rows(path):
        with open(path) as f:
            lines = [l for l in f if l.strip()]
        head = [l for l in lines if l.startswith('#')] + [next(l for l in lines if not l.startswith('#'))]
        return head, np.loadtxt([l for l in lines if not l.startswith('#')][1:], delimiter=',', ndmin=2)
    head, y0 = rows(still_log)
    _, y1 = rows(drift_log)
    t = load(truth)
    rest = np.linalg.norm(np.c_[t['wx'], t['wy'], t['wz']], axis=1) == 0
    drift, held, last = y1[:, 1:] - y0[:, 1:], np.zeros_like(y1[:, 1:]), np.zeros(y1.shape[1] - 1)
    for k in range(len(y1)):
        if rest[k]:
            last = drift[k]
        held[k] = last
    y = y1.copy()
    y[:, 1:] -= held
    with open(out, 'w') as f:
        f.writelines(head)
        np.savetxt(f, y, delimiter=',', fmt='%.10g')


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--bin', required=True)
    ap.add_argument('--out', required=True)
    ap.add_argument('--seconds', type=float, default=180)
    ap.add_argument('--seed', type=int, default=11)
    ap.add_argument('--walk', type=float, default=0.001)
    ap.add_argument('--filter', default='', help='extra lines of the filter: section')
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    sim, rep = os.path.join(a.bin, 'gfimu-sim'), os.path.join(a.bin, 'gfimu-replay')
    logs = [('hand-rest', 'hand-rest', 0.0), ('hand-rest-drift', 'hand-rest', a.walk), ('hand', 'hand', 0.0),
            ('slow-turns', 'slow-turns', 0.0), ('slow-turns-quiet', 'slow-turns-quiet', 0.0),
            ('hand-busy', 'hand-busy', 0.0)]
    res = {}
    print('| log | features | w RMS all | still | rest | slow | rest share of sq. error | rests found | false still '
          '| by gravity turn rate < 0.5 / 0.5-1 / >= 1 deg/s (samples) |')
    print('|---|---|---|---|---|---|---|---|---|---|')
    for name, motion, walk in logs:
        prefix = os.path.join(a.out, name)
        run([sim, '--config', os.path.join(ROOT, 'config', 'gfimu.yaml'), '--out', prefix, '--motion', motion,
             '--seconds', str(a.seconds), '--rate', '286', '--seed', str(a.seed), '--noise', '0.03',
             '--offset-walk', str(walk)])
        base = open(prefix + '.true.yaml').read()
        for feat, text in FEATURES.items():
            cfg = '%s.%s.yaml' % (prefix, feat)
            extra = ''.join('\n  ' + l for l in a.filter.splitlines() if l.strip())
            open(cfg, 'w').write(base + 'filter:\n  %s%s\n' % (text, extra))
            est = '%s.%s.est.csv' % (prefix, feat)
            run([rep, '--config', cfg, '--input', prefix + '.csv', '--output', est, '--quiet'])
            r = score(prefix, est)
            res[(name, feat)] = r
            pct = lambda v: '-' if feat == 'off' or v != v else '%.1f %%' % (100 * v)
            print('| %s | %s | %.3f | %.3f | %.3f | %.3f | %.0f %% | %s | %s | %s |' % (
                name, feat, r['all'], r['still'], r['rest'], r['slow'], 100 * r['rest_share'], pct(r['rest_found']),
                pct(r['false']), ' / '.join('%s (%d)' % (pct(f), n) for f, n in r['bins'])))
    print()
    for feat in ('zero_rate', 'both'):
        h0, hz = res[('hand-rest', 'off')], res[('hand-rest', feat)]
        print('%s on hand-rest: rest %.3f, still %.3f (target <= 0.5; off %.3f, %.3f); slow %.3f vs %.3f off; '
              'all %.1f %% lower (target >= 15 %%)' % (feat, hz['rest'], hz['still'], h0['rest'], h0['still'],
                                                      hz['slow'], h0['slow'], 100 * (1 - hz['all'] / h0['all'])))
        for st in ('slow-turns', 'slow-turns-quiet'):
            s0, sz = res[(st, 'off')], res[(st, feat)]
            print('%s on %s: slow %.3f vs %.3f off' % (feat, st, sz['slow'], s0['slow']))
    for feat in ('tracking', 'both'):
        d, n0 = res[('hand-rest-drift', feat)], res[('hand-rest', feat)]
        print('%s with drift: all %.3f = %.2fx the run without drift (target <= 1.5x; off with drift %.3f, '
              'off without %.3f)' % (feat, d['all'], d['all'] / n0['all'], res[('hand-rest-drift', 'off')]['all'],
                                     res[('hand-rest', 'off')]['all']))
        b0, bt = res[('hand-busy', 'off')], res[('hand-busy', feat)]
        print('%s on hand-busy: %.4fx of off (target <= 1.02x)' % (feat, bt['all'] / b0['all']))
    prefix = os.path.join(a.out, 'hand-rest')
    oracle = prefix + '-held.csv'
    held_drift_log(prefix + '.csv', prefix + '-drift.csv', prefix + '.truth.csv', oracle)
    run([rep, '--config', prefix + '.zero_rate.yaml', '--input', oracle, '--output', oracle + '.est.csv', '--quiet'])
    o, n0 = score(prefix, oracle + '.est.csv'), res[('hand-rest', 'zero_rate')]
    print('bound: the true drift known at each rest and held: all %.3f = %.2fx the default filter without drift '
          '(%.3f)' % (o['all'], o['all'] / n0['all'], n0['all']))


if __name__ == '__main__':
    main()
