"""What the simulation studies share: running gfimu's tools and reading their CSV logs.

accuracy_report.py, motion_study.py and field-calibration-study.py import it (none imports
another for it).
"""
import subprocess, sys
import numpy as np

DEG = 180 / np.pi


def run(cmd):
    """Runs a tool and returns its standard output; exits with its error output if it fails."""
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit('%s failed:\n%s' % (' '.join(cmd), r.stderr))
    return r.stdout


def load(path):
    """A gfimu CSV log (comment lines '#', one header line) as {column name: numpy array}."""
    with open(path) as f:
        lines = [l for l in f if l.strip() and not l.startswith('#')]
    hdr = lines[0].strip().split(',')
    M = np.loadtxt(lines[1:], delimiter=',', ndmin=2)
    return {h: M[:, i] for i, h in enumerate(hdr)}


def random_unit(rng, path, L, noise=0.03):
    """An irregular unit as a config: four nodes within +-L m, tilted non-orthogonal triads."""
    while True:
        nodes = rng.uniform(-L, L, (4, 3))
        if abs(np.linalg.det(nodes[1:4] - nodes[0])) > 0.2 * L ** 3:
            break
    lines = ['# irregular unit: nodes within +-%.3f m, tilted non-orthogonal triads' % L, 'sensors:']
    k = 1
    for n in nodes:
        M = np.eye(3) + rng.normal(0, 0.25, (3, 3))
        for ax in M:
            ax = ax / np.linalg.norm(ax)
            lines += ['  - name: S%d' % k, '    position: [%.6f, %.6f, %.6f]' % tuple(n),
                      '    axis: [%.6f, %.6f, %.6f]' % tuple(ax), '    noise_std: %g' % noise]
            k += 1
    open(path, 'w').write('\n'.join(lines) + '\n')
