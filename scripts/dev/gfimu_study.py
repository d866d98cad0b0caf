"""What the simulation studies share: running gfimu's tools and reading their CSV logs.

accuracy_report.py and motion_study.py both import it (neither imports the other for it).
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
