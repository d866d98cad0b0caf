#!/usr/bin/python3
"""Still periods: the zero-rate update and offset tracking against the same filter without.

Simulates (gfimu-sim) a 12-sensor unit (config/gfimu.yaml's geometry, 0.03 m/s^2 noise,
286 Hz) on 'hand' (pauses over a tremor), 'slow-turns' (steady turns of 1-5 deg/s) and
'hand-busy' (no pauses), with and without a 0.001 (m/s^2)/sqrt(s) offset walk, replays each
(gfimu-replay) with the features switched on and off, and prints omega RMS per axis
(deg/s; truth from PREFIX.truth.csv, after 2 s) over all samples, still samples
(|w_true| < 3 deg/s) and slow samples (1-5 deg/s), the detector's still fraction and its
false-still rate on slow-turns (samples with |w_true| in 1-5 deg/s it called still).

  scripts/dev/offset-tracking-study.py --bin BUILD/src --out DIR [--seconds 180] [--seed 11]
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


def score(prefix, est, flags_still=None):
    t = load(prefix + '.truth.csv')
    e = load(est)
    W = np.c_[t['wx'], t['wy'], t['wz']]
    E = np.c_[e['wx'], e['wy'], e['wz']]
    m = t['t'] > 2
    wn = np.linalg.norm(W, axis=1) * DEG
    err = (E - W) * DEG
    rms = lambda sel: float(np.sqrt((err[sel] ** 2).mean())) if sel.any() else float('nan')
    return {'all': rms(m), 'still': rms(m & (wn < 3)), 'slow': rms(m & (wn >= 1) & (wn <= 5))}, wn, m


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--bin', required=True)
    ap.add_argument('--out', required=True)
    ap.add_argument('--seconds', type=float, default=180)
    ap.add_argument('--seed', type=int, default=11)
    ap.add_argument('--walk', type=float, default=0.001)
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    sim, rep = os.path.join(a.bin, 'gfimu-sim'), os.path.join(a.bin, 'gfimu-replay')
    logs = [('hand', 'hand', 0.0), ('hand-drift', 'hand', a.walk), ('slow-turns', 'slow-turns', 0.0),
            ('hand-busy', 'hand-busy', 0.0)]
    res = {}
    for name, motion, walk in logs:
        prefix = os.path.join(a.out, name)
        run([sim, '--config', os.path.join(ROOT, 'config', 'gfimu.yaml'), '--out', prefix, '--motion', motion,
             '--seconds', str(a.seconds), '--rate', '286', '--seed', str(a.seed), '--noise', '0.03',
             '--offset-walk', str(walk)])
        base = open(prefix + '.true.yaml').read()
        for feat, text in FEATURES.items():
            cfg = '%s.%s.yaml' % (prefix, feat)
            open(cfg, 'w').write(base + 'filter:\n  %s\n' % text)
            est = '%s.%s.est.csv' % (prefix, feat)
            out = run([rep, '--config', cfg, '--input', prefix + '.csv', '--output', est, '--quiet'])
            r, wn, m = score(prefix, est)
            e = load(est)
            res[(name, feat)] = r
            print('%-11s %-9s  all %6.3f  still %6.3f  slow %6.3f' % (name, feat, r['all'], r['still'], r['slow']))
    print()
    h0, hz = res[('hand', 'off')], res[('hand', 'zero_rate')]
    print('zero-rate on hand: still %.3f (target <= 0.5); slow %.3f vs %.3f without; all %.1f %% lower '
          '(target >= 15 %%)' % (hz['still'], hz['slow'], h0['slow'], 100 * (1 - hz['all'] / h0['all'])))
    s0, sz = res[('slow-turns', 'off')], res[('slow-turns', 'zero_rate')]
    print('zero-rate on slow-turns: slow %.3f vs %.3f without' % (sz['slow'], s0['slow']))
    d = res[('hand-drift', 'tracking')]
    print('tracking with drift: all %.3f = %.2fx the run without drift (target <= 1.5x); off with drift %.3f'
          % (d['all'], d['all'] / h0['all'], res[('hand-drift', 'off')]['all']))
    b0, bt = res[('hand-busy', 'off')], res[('hand-busy', 'tracking')]
    print('tracking on hand-busy: %.3fx of off (target <= 1.02x)' % (bt['all'] / b0['all']))


if __name__ == '__main__':
    main()
