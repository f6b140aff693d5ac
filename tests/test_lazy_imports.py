"""The app's module imports nothing a run without a fit or a figure does not use.

A run's first result costs its imports (docs/speed.md): scipy.optimize and scipy.interpolate
(about 0.3 s of CPU together), the fitting layer and its uncertainty modules, matplotlib,
numba and nevergrad are loaded where they are used.  One fresh interpreter (imports are
process-wide, so an in-process check would see what earlier tests loaded).
"""

from __future__ import annotations

import json
import subprocess
import sys

LOADED_ON_USE = ("scipy.optimize", "scipy.interpolate", "scipy.stats", "matplotlib", "numba",
                 "nevergrad", "orientflow.fitting.driver", "orientflow.fitting.uncertainty",
                 "orientflow.figures.fits", "orientflow.uncertainty_report")


def test_importing_the_app_loads_no_fitting_plotting_or_compiling_module():
    script = ("import json, sys, orientflow.app\n"
              f"print(json.dumps([m for m in {LOADED_ON_USE!r} if m in sys.modules]))\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          check=True)
    assert json.loads(done.stdout) == []
