"""Every benchmark runs with its tiny ``--quick`` arguments, so none rots unnoticed.

The numbers of a quick run mean nothing; benchmarks that write results get an output
directory under pytest's ``tmp_path``.  A new benchmark needs a ``--quick`` mode (and an
entry in ``EXTRA`` if it needs more arguments).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
SCRIPTS = sorted(p.name for p in BENCHMARKS.glob("*.py") if not p.name.startswith("_"))
# Arguments besides --quick; "{tmp}" becomes the test's temporary directory.
EXTRA = {"work_precision.py": ["--out", "{tmp}/wp"], "stress_matrix.py": ["--out", "{tmp}/sm"],
         "noise_ladder.py": ["--out", "{tmp}/nl"]}
# Benchmarks whose tiny mode has another name.
SMOKE_FLAG = {"fuzz_inputs.py": "--smoke", "kill_fit.py": "--smoke", "lift_bias.py": "--smoke",
              "axisymmetric.py": "smoke"}


@pytest.mark.parametrize("script", SCRIPTS)
def test_benchmark_runs_with_tiny_arguments(script, tmp_path):
    extra = [a.replace("{tmp}", str(tmp_path)) for a in EXTRA.get(script, [])]
    flag = SMOKE_FLAG.get(script, "--quick")
    done = subprocess.run([sys.executable, str(BENCHMARKS / script), flag, *extra],
                          cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, f"{script} {flag} failed:\n{done.stderr[-4000:]}"
    assert done.stdout.strip(), f"{script} {flag} printed nothing"
