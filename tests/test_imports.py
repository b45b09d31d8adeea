"""What a fresh process pays before its first step: the DRC law imports no scipy.

scipy.linalg costs about half a second of CPU to import (0.88 s against numpy's 0.36 s on the project
machine). The Python DRC law needs none of it (its strain maps solve only when they are derived, and import
scipy there), so a process that runs the law, such as a user's co-simulation master in Python, does not pay
it. The plant still does: its static solve (LAPACK Cholesky) and its drive's matrix exponential are scipy's,
kept so that the Python model reproduces the v0.1 paper summary bit for bit (tests/test_regression_paper.py);
numpy's solve and a closed-form exponential move that summary by the integrator's resolution. The check runs
in a new interpreter: this process has scipy loaded already.
"""

from __future__ import annotations

import subprocess
import sys


def test_the_drc_law_imports_no_scipy():
    code = ("import sys\n"
            "from drc_fmu.control.design import parameter_set\n"
            "from drc_fmu.control.drc import DelayedReferenceControl\n"
            "c = DelayedReferenceControl(parameter_set('b'))\n"
            "out = c.step(0.0, 1e-3, {'strain_crank': 1e-4, 'strain_follower': 0.0})\n"
            "assert 'q_ref' in out\n"
            "print(sorted(m for m in sys.modules if m == 'scipy' or m.startswith('scipy.'))[:5])\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.strip().splitlines()[-1] == "[]", proc.stdout
