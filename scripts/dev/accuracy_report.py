#!/usr/bin/env python3
"""Reproduces the paper's Table 1 in simulation, plus Fig. 4, 5 and 6.

Unit: config/paper-unit.yaml (four triaxial nodes about 5 cm from the centre), noise
0.05 m/s^2, 250 Hz. The real unit differs from its construction plan by N(0, 0.5 mm) per
position axis and N(0, 0.5 deg) per sensitive axis, with N(0, 0.1 m/s^2) offsets.
Columns: (i) construction plan with offset adjustment, (ii) after calibration from a
separate 2 min calibration run, (iii) true parameters. Test motion: the 3D rotation table
(three random sinusoids, 60-250 deg/s), several runs pooled, scored after a 2 s warm-up.
"""
import argparse, json, os, sys
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import motion_study as ms  # noqa: E402
from gfimu_study import DEG, load, run  # noqa: E402

KEYS = ['ax', 'ay', 'az', 'wx', 'wy', 'wz', 'dwx', 'dwy', 'dwz']


def errors(est, truth, warmup=2.0):
    E, T = load(est), load(truth)
    ok = E['t'] >= E['t'][0] + warmup
    return np.column_stack([E[k][ok] - T[k][ok] for k in KEYS]), E, T


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--bin', required=True, help='folder with gfimu-sim, gfimu-replay, gfimu-calibrate')
    ap.add_argument('--plan', required=True, help='construction plan config (config/paper-unit.yaml)')
    ap.add_argument('--out', required=True, help='output folder for logs, table.json and PNG plots')
    ap.add_argument('--runs', type=int, default=3, help='test runs pooled per column')
    ap.add_argument('--seconds', type=float, default=60)
    ap.add_argument('--unit-seed', type=int, default=2009)
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    b = lambda tool: os.path.join(a.bin, tool)
    unit = ['--perturb-mm', '0.5', '--perturb-deg', '0.5', '--offset-std', '0.1', '--noise', '0.05',
            '--geom-seed', str(a.unit_seed), '--rate', '250']
    o = lambda name: os.path.join(a.out, name)

    # Calibration run (section 4): 2 min at 250 Hz, all rotational freedoms of the table.
    run([b('gfimu-sim'), '--config', a.plan, '--out', o('calrun'), '--motion', 'calibration', '--seconds', '120',
         '--seed', '1', '--with-ref'] + unit)
    report = run([b('gfimu-calibrate'), '--config', a.plan, '--input', o('calrun.csv'), '--output', o('calibrated.yaml')])
    with open(o('calibration-report.txt'), 'w') as f:
        f.write(report)

    cols = {'i': [], 'ii': [], 'iii': []}
    for k in range(a.runs):
        name = 'test%d' % k
        run([b('gfimu-sim'), '--config', a.plan, '--out', o(name), '--motion', 'table', '--seconds', str(a.seconds),
             '--seed', str(100 + k)] + unit)
        for col, cfg in (('i', o(name + '.offsetadj.yaml')), ('ii', o('calibrated.yaml')), ('iii', o(name + '.true.yaml'))):
            est = o('%s.%s.est.csv' % (name, col))
            run([b('gfimu-replay'), '--quiet', '--config', cfg, '--input', o(name + '.csv'), '--output', est])
            cols[col].append(errors(est, o(name + '.truth.csv'))[0])
    rms = {c: np.sqrt((np.vstack(v) ** 2).mean(0)) for c, v in cols.items()}

    print('RMS error (paper Table 1, simulated; %d runs x %.0f s of 3D-table motion)' % (a.runs, a.seconds))
    print('%-28s %4s %14s %14s %14s' % ('', '', '(i) plan+offs', '(ii) calibrated', '(iii) true'))
    rows = [('Body acceleration a_B [m/s^2]', 0, 1.0), ('Angular velocity w [deg/s]', 3, DEG),
            ('Angular acceleration dw [deg/s^2]', 6, DEG)]
    for label, base, scale in rows:
        for j, ax in enumerate('xyz'):
            print('%-33s %s %12.3f %14.3f %12.3f' % (label if j == 0 else '', ax,
                  rms['i'][base + j] * scale, rms['ii'][base + j] * scale, rms['iii'][base + j] * scale))

    # Recovered geometry (Fig. 6) against the real unit.
    import yaml
    cal = yaml.safe_load(open(o('calibrated.yaml')))
    true = yaml.safe_load(open(o('test0.true.yaml')))
    plan = yaml.safe_load(open(a.plan))
    A = np.array(cal['calibration']['A'])
    rec_pos, rec_ax = [], []
    for row in A:
        s = row[0:3]
        M = np.zeros((9, 3))
        M[0:3] = [[0, s[2], -s[1]], [-s[2], 0, s[0]], [s[1], -s[0], 0]]
        for i in range(3):
            M[3 + i] = -s
            M[3 + i, i] += s[i]
        M[6] = [s[1], s[0], 0]; M[7] = [s[2], 0, s[0]]; M[8] = [0, s[2], s[1]]
        rec_pos.append(np.linalg.lstsq(M, row[3:12], rcond=None)[0])
        rec_ax.append(s / np.linalg.norm(s))
    rec_pos, rec_ax = np.array(rec_pos), np.array(rec_ax)
    tpos = np.array([s['position'] for s in true['sensors']])
    tax = np.array([s['axis'] for s in true['sensors']])
    ppos = np.array([s['position'] for s in plan['sensors']])
    pos_err = np.linalg.norm(rec_pos - tpos, axis=1)
    ax_err = np.degrees(np.arccos(np.clip(np.sum(rec_ax * tax, axis=1), -1, 1)))
    print('recovered positions: max error %.3f mm; axes: max error %.3f deg (against the real unit)'
          % (pos_err.max() * 1e3, ax_err.max()))

    w_i, w_ii, w_iii = rms['i'][3:6] * DEG, rms['ii'][3:6] * DEG, rms['iii'][3:6] * DEG
    checks = [
        ('(iii) w RMS <= 1.2 deg/s per axis', bool((w_iii <= 1.2).all())),
        ('(iii) a_B RMS <= 0.03 m/s^2 per axis', bool((rms['iii'][0:3] <= 0.03).all())),
        ('calibration improves w RMS >= 2.8x over (i)', bool((w_i / w_ii >= 2.8).all())),
        ('(ii) w RMS within 1.1x of (iii)', bool((w_ii <= 1.1 * w_iii).all())),
        ('positions recovered within 0.2 mm', bool(pos_err.max() <= 0.2e-3)),
        ('axes recovered within 0.1 deg', bool(ax_err.max() <= 0.1)),
    ]
    checks += realistic(a)
    print('w improvement by calibration: x %.2f  y %.2f  z %.2f' % tuple(w_i / w_ii))
    for label, ok in checks:
        print('%-4s %s' % ('ok' if ok else 'FAIL', label))
    json.dump({'rms': {c: list(map(float, v)) for c, v in rms.items()}, 'pos_err_mm': float(pos_err.max() * 1e3),
               'axis_err_deg': float(ax_err.max()), 'checks': dict(checks)}, open(o('table.json'), 'w'), indent=1)

    plots(a, o, b, unit, ppos, rec_pos, tpos)
    return 0 if all(ok for _, ok in checks) else 1


def realistic(a):
    """Beyond the paper: the paper's UKF at its best single constant tuning (grid search
    over the whole set) against gfimu's default filter, zero-lag and RTS-smoothed, on the
    realistic-motion set of scripts/dev/motion_study.py (hand-held-like motion on irregular
    units, and the rotation table). Returns the checks."""
    import types
    s = types.SimpleNamespace(bin=a.bin, plan=a.plan, out=os.path.join(a.out, 'realistic'), units=3, seconds=60.0,
                              seed=5, linear=1.0, motions=ms.MOTIONS)
    os.makedirs(s.out, exist_ok=True)
    logs = ms.make_set(s)
    best = None
    for qdw in (100, 300, 1000, 3000, 10000):
        for qa in (1, 3, 10):
            filt = 'filter:\n  model: paper\n  process_noise: {a_B: %g, dw: %g}\n' % (qa, qdw)
            res = ms.evaluate(s, logs, filt, 'paper-grid')
            if best is None or ms.total(res) < best[0]:
                best = (ms.total(res), qdw, qa, filt)
    paper = ms.evaluate(s, logs, best[3], 'paper', consistent=True)
    gfimu = ms.evaluate(s, logs, '', 'gfimu', consistent=True)
    smooth = ms.evaluate(s, logs, '', 'smooth', replay_args=['--smooth'], consistent=True)
    lag = ms.evaluate(s, logs, '', 'lag20ms', replay_args=['--smooth', '--lag', '0.02'])
    tp, tg, ts, tl = ms.total(paper), ms.total(gfimu), ms.total(smooth), ms.total(lag)

    print()
    print('Realistic motion (scripts/dev/motion_study.py set: %d irregular units x %s at 286 Hz; '
          'paper unit on the table at 250 Hz; %.0f s each)' % (s.units, s.motions, s.seconds))
    print('baseline: paper UKF at its best single constant tuning over the set: process_noise dw %g, a_B %g'
          % (best[1], best[2]))
    print('%-12s %27s %27s %27s %27s' % ('', 'paper (tuned) w/dw/a_B', 'gfimu default w/dw/a_B',
                                          'fixed lag 20 ms w/dw/a_B', 'RTS --smooth w/dw/a_B'))
    for k in paper:
        print('%-12s ' % k + ' '.join('%9.3f %8.2f %8.4f' % (r[k]['w'], r[k]['dw'], r[k]['a'])
                                      for r in (paper, gfimu, lag, smooth)))
    print('%-12s %9.3f %27.3f %27.3f %27.3f   (w RMS over the set, deg/s; dw deg/s^2, a_B m/s^2)'
          % ('set', tp, tg, tl, ts))
    print('gfimu / paper: %.2f (target <= 0.80); fixed lag 20 ms / zero-lag: %.2f; RTS / zero-lag: %.2f'
          % (tg / tp, tl / tg, ts / tg))
    print('w error by |w| band (deg/s RMS, share of the squared error), hand-held logs pooled:')
    hand = [k for k in paper if k != 'table']
    for label, r in (('paper', paper), ('gfimu', gfimu), ('smooth', smooth)):
        cells = []
        for j, (lo, hi) in enumerate(zip(ms.BANDS[:-1], ms.BANDS[1:])):
            rms = np.sqrt(np.mean([r[k]['bands'][j][0] ** 2 for k in hand]))
            share = np.mean([r[k]['bands'][j][1] for k in hand])
            cells.append('%g-%s: %.2f (%.0f%%)' % (lo, '%g' % hi if hi < 1e8 else 'inf', rms, 100 * share))
        print('  %-7s %s' % (label, '   '.join(cells)))
    print('consistency of the published standard deviations (gfimu default; 95.4% within 2 sd if honest):')
    for k, v in gfimu.items():
        c = v['consistency']
        print('  %-12s within 2 sd: a_B %.3f w %.3f dw %.3f   NEES/dof: a_B %.2f w %.2f dw %.2f   NIS mean %.1f '
              '(12), below chi2_12(95%%) %.3f' % (k, c['a']['within_2sd'], c['w']['within_2sd'], c['dw']['within_2sd'],
                                                c['a']['nees'], c['w']['nees'], c['dw']['nees'], c['nis']['mean'],
                                                c['nis']['below_95']))
    cover = [v['consistency'][b]['within_2sd'] for v in gfimu.values() for b in ('a', 'w', 'dw')]
    # Pooled over the set (every error of every log): the figure "about 95 % within 2 sd"
    # is about; single 60 s logs spread around it (their random-walk errors are few
    # independent realisations), so the per-log range is printed beside it.
    pooled = {}
    for b in ('a', 'w', 'dw'):
        n = sum(v['consistency'][b]['n'] for v in gfimu.values())
        pooled[b] = sum(v['consistency'][b]['within_2sd'] * v['consistency'][b]['n'] for v in gfimu.values()) / n
    print('  %-12s within 2 sd: a_B %.3f w %.3f dw %.3f   (every error of the set; per log %.3f-%.3f)'
          % ('pooled', pooled['a'], pooled['w'], pooled['dw'], min(cover), max(cover)))
    json.dump({'baseline': {'dw': best[1], 'a_B': best[2]}, 'paper': paper, 'gfimu': gfimu, 'lag20ms': lag,
               'smooth': smooth},
              open(os.path.join(a.out, 'realistic.json'), 'w'), indent=1)
    return [
        ('(realistic) gfimu w RMS <= 0.8x the best-tuned paper UKF', bool(tg <= 0.8 * tp)),
        ('(realistic) gfimu never worse than it on any log', all(gfimu[k]['w'] <= paper[k]['w'] for k in paper)),
        ('(realistic) RTS smoother and 20 ms fixed lag beat the zero-lag filter', bool(ts < tl < tg)),
        # Honest or slightly conservative: w is conservative in quiet stretches (docs/filter.md).
        # "About 95 %": within 2.5 points either way, pooled. Measured (docs/filter.md): a_B
        # 96.3 %, w 97.2 % (conservative at low rates, NEES/dof 0.5-0.8), dw 95.7 %.
        ('(realistic) 93-98% of the errors within 2 sd (a_B, w, dw, pooled over the set)',
         all(0.93 <= pooled[b] <= 0.98 for b in pooled)),
        ('(realistic) 90-99.9% within 2 sd on every single log (a_B, w, dw)',
         bool(min(cover) >= 0.90 and max(cover) <= 0.999)),
    ]


def plots(a, o, b, unit, ppos, rec_pos, tpos):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    # Fig. 4 and 5 use the paper's test motion: a rotation about the body z-axis.
    run([b('gfimu-sim'), '--config', a.plan, '--out', o('zrot'), '--motion', 'zrot', '--seconds', '20', '--seed', '7']
        + unit)
    run([b('gfimu-replay'), '--quiet', '--config', o('calibrated.yaml'), '--input', o('zrot.csv'), '--output', o('zrot.cal.csv')])
    run([b('gfimu-replay'), '--quiet', '--config', o('zrot.offsetadj.yaml'), '--input', o('zrot.csv'), '--output', o('zrot.plan.csv')])
    C, P, T = load(o('zrot.cal.csv')), load(o('zrot.plan.csv')), load(o('zrot.truth.csv'))

    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(T['t'], T['wz'] * DEG, 'k', lw=2, label='reference')
    ax.plot(C['t'], C['wz'] * DEG, 'r', lw=0.8, label='gfimu UKF (calibrated)')
    ax.set_xlabel('t [s]'); ax.set_ylabel('w_z [deg/s]'); ax.legend(); ax.grid(alpha=0.3)
    ax.set_title('Fig. 4: w_z for a rotation about the body z-axis')
    fig.tight_layout(); fig.savefig(o('fig4_wz.png'), dpi=110); plt.close(fig)

    fig, axs = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for axp, D, title in ((axs[0], P, 'a) construction plan with offset adjustment'), (axs[1], C, 'b) after calibration')):
        axp.plot(D['t'], D['dwx'] * DEG, 'r', lw=0.6, label='estimate')
        axp.plot(T['t'], T['dwx'] * DEG, 'k', lw=1.5, label='reference')
        axp.set_ylabel('dw_x [deg/s^2]'); axp.set_title(title, fontsize=9); axp.grid(alpha=0.3)
    axs[0].legend(fontsize=8); axs[1].set_xlabel('t [s]')
    fig.suptitle('Fig. 5: dw_x during a rotation about z, before and after calibration')
    fig.tight_layout(); fig.savefig(o('fig5_dwx.png'), dpi=110); plt.close(fig)

    # Deviations of 0.5 mm are invisible at the 5 cm scale of the unit: one zoomed panel per node.
    nodes = []
    for p in ppos:
        if not any(np.allclose(p, q) for q in nodes):
            nodes.append(p)
    fig, axs = plt.subplots(2, (len(nodes) + 1) // 2, figsize=(8, 7))
    for n, (node, ax) in enumerate(zip(nodes, axs.flat)):
        idx = [i for i, p in enumerate(ppos) if np.allclose(p, node)]
        c = node[:2] * 1e3
        ax.scatter([c[0]], [c[1]], s=200, facecolors='none', edgecolors='b', label='construction plan')
        for i in idx:
            ax.scatter(tpos[i, 0] * 1e3, tpos[i, 1] * 1e3, marker='+', s=90, c='k', label='real unit' if i == idx[0] else None)
            ax.scatter(rec_pos[i, 0] * 1e3, rec_pos[i, 1] * 1e3, marker='x', s=40, c='r', label='calibration' if i == idx[0] else None)
            ax.annotate('S%d' % (i + 1), (rec_pos[i, 0] * 1e3, rec_pos[i, 1] * 1e3), textcoords='offset points', xytext=(5, 3), fontsize=8)
        ax.set_xlim(c[0] - 1.5, c[0] + 1.5); ax.set_ylim(c[1] - 1.5, c[1] + 1.5); ax.set_aspect('equal')
        ax.set_title('node at (%.0f, %.0f, %.0f) mm' % tuple(node * 1e3), fontsize=9); ax.grid(alpha=0.3)
        ax.set_xlabel('x [mm]', fontsize=8); ax.set_ylabel('y [mm]', fontsize=8)
        if n == 0:
            ax.legend(fontsize=7, loc='lower left')
    fig.suptitle('Fig. 6: sensor x-y positions, construction plan against calibration')
    fig.tight_layout(); fig.savefig(o('fig6_positions.png'), dpi=110); plt.close(fig)
    print('plots: %s %s %s' % (o('fig4_wz.png'), o('fig5_dwx.png'), o('fig6_positions.png')))


if __name__ == '__main__':
    sys.exit(main())
