"""The app's module imports nothing a run without a fit or a figure does not use, and a
default minimal run imports no scipy at all.

A run's first result costs its imports (docs/speed.md): scipy (any submodule brings about
0.3 s of CPU of scipy's own set-up; scipy.optimize and scipy.interpolate more), the fitting
layer and its uncertainty modules, matplotlib, numba and nevergrad are loaded where they
are used.  One fresh interpreter (imports are process-wide, so an in-process check would
see what earlier tests loaded).
"""

from __future__ import annotations

import json
import subprocess
import sys

LOADED_ON_USE = ("scipy", "matplotlib", "numba", "nevergrad", "orientflow.fitting.driver",
                 "orientflow.fitting.uncertainty", "orientflow.figures.fits",
                 "orientflow.uncertainty_report")
# What a default run's gradient, march and inlet estimate used to import from scipy.
SCIPY_ON_A_DEFAULT_RUN = ("scipy.ndimage", "scipy.special", "scipy.sparse", "scipy.linalg",
                          "scipy.optimize")


def test_importing_the_app_or_a_minimal_run_loads_no_scipy_fitting_plotting_or_compiling(
        tmp_path):
    script = (
        "import json, sys, orientflow.app\n"
        f"after_import = [m for m in {LOADED_ON_USE!r} if m in sys.modules]\n"
        "from orientflow.app import compose_config, run\n"
        "cfg, choices = compose_config(['output=minimal'])\n"
        f"run(cfg, {str(tmp_path / 'run')!r}, choices)\n"
        f"after_run = [m for m in {SCIPY_ON_A_DEFAULT_RUN!r} if m in sys.modules]\n"
        "print(json.dumps([after_import, after_run]))\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          check=True, cwd=tmp_path)
    after_import, after_run = json.loads(done.stdout.splitlines()[-1])
    assert after_import == []
    # The default run: noise estimate, smoothing and projection of the default gradient,
    # the semi-Lagrangian march, the inlet-fraction estimate (its 11 solves), the scores.
    assert after_run == []
    assert (tmp_path / "run" / "result.h5").is_file()
