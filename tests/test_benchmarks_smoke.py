"""Every benchmark runs with its tiny ``--quick`` arguments, so none rots unnoticed.

The numbers of a quick run mean nothing.  Each run gets its own temporary output folder
(``ORIENTFLOW_BENCHMARK_OUT``, read by ``benchmarks/_common.py``), so a smoke run never
overwrites results in ``benchmarks/out/``.  A new benchmark needs a ``--quick`` mode
(``_common.quick_argument``; an entry in ``EXTRA`` if it needs more arguments) and, if its
quick run takes more than about 1.5 s of CPU, an entry in ``SLOW``.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
# Scripts whose whole quick run another test runs already (in-process, asserting on what it
# finds): running them here as well would spend their CPU twice.
COVERED = {"kill_fit.py": "tests/test_reliability_cli.py (kill_once, concurrent_sweeps, "
                          "summarise)"}
SCRIPTS = sorted(p.name for p in BENCHMARKS.glob("*.py")
                 if not p.name.startswith("_") and p.name not in COVERED)
# Arguments besides --quick; "{tmp}" becomes the test's temporary directory.
EXTRA = {"work_precision.py": ["--out", "{tmp}/wp"], "stress_matrix.py": ["--out", "{tmp}/sm"],
         "noise_ladder.py": ["--out", "{tmp}/nl"]}
# Benchmarks whose tiny mode has another name.
SMOKE_FLAG = {"axisymmetric.py": "smoke"}
# Quick runs of more than about 1.5 s of CPU (measured, docs/testing.md): marked slow, so only
# `bash tasks.sh test` runs them.
SLOW = {"adversarial.py", "axisymmetric.py", "core_speed.py", "first_result.py",
        "fit_recovery.py", "fit_speed.py",
        "fit_uncertainty.py", "fuzz_inputs.py", "imaging_end_to_end.py", "imaging_synthetic.py",
        "fingerprint.py", "law_curves.py", "law_speed.py", "closures.py",
        "lift_bias.py", "noise_ladder.py", "packaged_scenes.py", "preset_speed.py",
        "regression.py", "semi_lagrangian.py", "stress_matrix.py", "uncertainty_example.py",
        "work_precision.py"}


def test_slow_list_names_only_benchmarks():
    assert SLOW <= set(SCRIPTS) and set(EXTRA) | set(SMOKE_FLAG) <= set(SCRIPTS)
    assert all((BENCHMARKS / name).is_file() for name in COVERED)


@pytest.mark.parametrize("script", [pytest.param(s, marks=pytest.mark.slow) if s in SLOW
                                    else s for s in SCRIPTS])
def test_benchmark_runs_with_tiny_arguments(script, tmp_path):
    extra = [a.replace("{tmp}", str(tmp_path)) for a in EXTRA.get(script, [])]
    flag = SMOKE_FLAG.get(script, "--quick")
    environment = {**os.environ, "ORIENTFLOW_BENCHMARK_OUT": str(tmp_path / "out")}
    done = subprocess.run([sys.executable, str(BENCHMARKS / script), flag, *extra],
                          cwd=tmp_path, capture_output=True, text=True, timeout=600,
                          env=environment)
    assert done.returncode == 0, f"{script} {flag} failed:\n{done.stderr[-4000:]}"
    assert done.stdout.strip(), f"{script} {flag} printed nothing"
