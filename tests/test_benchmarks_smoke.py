"""Every benchmark runs with its tiny ``--quick`` arguments, so none rots unnoticed.

The numbers of a quick run mean nothing.  Each run gets its own temporary output folder
(``ORIENTFLOW_BENCHMARK_OUT``, read by ``benchmarks/_common.py``), so a smoke run never
overwrites results in ``benchmarks/out/``.  A new benchmark needs a ``--quick`` mode
(``_common.quick_argument``; an entry in ``EXTRA`` if it needs more arguments) and, if its
quick run takes more than about 1.5 s of CPU, an entry in ``SLOW``.

Most scripts run inside the test process (``runpy``, as ``python SCRIPT --quick`` would run
them): a subprocess costs an interpreter start and the imports of orientflow, scipy, hydra
and matplotlib, about 2 s of CPU, which for most quick runs is the larger part.  The scripts
in ``OWN_PROCESS`` keep a process of their own, because what they do to their process
must not reach the test worker's.
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import runpy
import signal
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
# Scripts whose whole quick run another test runs already (in-process, asserting on what it
# finds): running them here as well would spend their CPU twice.
COVERED = {"kill_fit.py": "tests/test_reliability_cli.py (kill_once, concurrent_sweeps, "
                          "summarise)",
           "fuzz_inputs.py": "tests/test_fuzz.py (campaign with more byte cases, table)"}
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
        "fit_uncertainty.py", "imaging_end_to_end.py", "imaging_synthetic.py", "kernel_load.py",
        "hydra_phases.py",
        "fingerprint.py", "law_curves.py", "law_speed.py", "closures.py",
        "lift_bias.py", "noise_ladder.py", "packaged_scenes.py", "preset_speed.py",
        "regression.py", "semi_lagrangian.py", "stress_matrix.py", "uncertainty_example.py",
        "work_precision.py", "step_exactness.py"}
# Scripts run as a process of their own, and why: a signal handler or an environment
# variable set at module level would outlive the run, and worker pools are forked from the
# whole worker.  (``_common.one_core`` does not pin a smoke run: ORIENTFLOW_BENCHMARK_PIN=0.)
OWN_PROCESS = {"adversarial.py": "signal handlers, threads, ADV_CACHE in os.environ",
               "fit_speed.py": "a pool of 2 processes"}


def test_slow_list_names_only_benchmarks():
    assert SLOW <= set(SCRIPTS) and set(EXTRA) | set(SMOKE_FLAG) <= set(SCRIPTS)
    assert set(OWN_PROCESS) <= set(SCRIPTS)
    assert all((BENCHMARKS / name).is_file() for name in COVERED)


def run_in_process(path: Path, argv: list[str]) -> tuple[int, str, str]:
    """``(exit status, stdout, stderr)`` of ``python PATH *argv`` run in this process.

    The caller sets the working directory and the environment (``monkeypatch``); this puts
    back what a script may change besides: ``sys.argv``, ``sys.path``, ``os.environ``, the benchmark
    modules it imported (``_common`` reads ``ORIENTFLOW_BENCHMARK_OUT`` on import, so each
    run imports it afresh), warning filters, numpy's error state, matplotlib's settings and
    open figures, the root logger's handlers and the handlers of the usual signals.
    """
    import matplotlib

    modules, saved_argv, saved_path = set(sys.modules), sys.argv, list(sys.path)
    saved_environment = dict(os.environ)
    root = logging.getLogger()
    saved_handlers, saved_level = list(root.handlers), root.level
    saved_signals = {number: signal.getsignal(number)
                     for number in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP,
                                    signal.SIGALRM)}
    out, err = io.StringIO(), io.StringIO()
    status = 0
    try:
        sys.argv = [str(path), *argv]
        sys.path.insert(0, str(path.parent))
        with (contextlib.redirect_stdout(out), contextlib.redirect_stderr(err),
              warnings.catch_warnings(), np.errstate(), matplotlib.rc_context()):
            try:
                runpy.run_path(str(path), run_name="__main__")
            except SystemExit as stop:
                code = stop.code
                status = code if isinstance(code, int) else (0 if code is None else 1)
            finally:
                if "matplotlib.pyplot" in sys.modules:
                    sys.modules["matplotlib.pyplot"].close("all")
    finally:
        sys.argv, sys.path[:] = saved_argv, saved_path
        if os.environ != saved_environment:
            os.environ.clear()
            os.environ.update(saved_environment)
        for name in set(sys.modules) - modules:
            if str(getattr(sys.modules[name], "__file__", None) or "").startswith(
                    str(path.parent)):
                del sys.modules[name]
        for number, handler in saved_signals.items():
            signal.signal(number, handler)
        for handler in root.handlers:
            if handler not in saved_handlers:
                handler.close()
        root.handlers[:] = saved_handlers
        root.setLevel(saved_level)
    return status, out.getvalue(), err.getvalue()


@pytest.fixture(scope="session")
def shared_references(tmp_path_factory) -> Path:
    """One folder of streamline references (``orientflow.reference``'s disk cache) for every
    smoke run of the session, on both xdist workers.  Five quick runs ask for the same
    reference of rice_10mm (``error_budget``, ``semi_lagrangian``, ``stress_matrix``,
    ``work_precision``; another is shared by ``noise_ladder`` and ``semi_lagrangian``), about
    1.5 s of CPU each: the first run computes it, the others read it.  Each benchmark reads
    and writes ``OUT/reference``; the cache key is the scene, the law, the nodes and the
    tolerances, so a run reads only a reference it would have computed identically.
    ``tests/test_reference.py`` tests the computation and the cache themselves."""
    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent  # the session's folder, above each worker's own
    folder = root / "benchmark-references"
    folder.mkdir(exist_ok=True)
    return folder


@pytest.mark.parametrize("script", [pytest.param(s, marks=pytest.mark.slow) if s in SLOW
                                    else s for s in SCRIPTS])
def test_benchmark_runs_with_tiny_arguments(script, tmp_path, monkeypatch, shared_references):
    argv = [SMOKE_FLAG.get(script, "--quick"),
            *(a.replace("{tmp}", str(tmp_path)) for a in EXTRA.get(script, []))]
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "reference").symlink_to(shared_references, target_is_directory=True)
    monkeypatch.setenv("ORIENTFLOW_BENCHMARK_OUT", str(tmp_path / "out"))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    monkeypatch.setenv("ORIENTFLOW_BENCHMARK_PIN", "0")  # quick times mean nothing
    monkeypatch.chdir(tmp_path)
    if script in OWN_PROCESS:
        done = subprocess.run([sys.executable, str(BENCHMARKS / script), *argv],
                              capture_output=True, text=True, timeout=600)
        status, stdout, stderr = done.returncode, done.stdout, done.stderr
    else:
        status, stdout, stderr = run_in_process(BENCHMARKS / script, argv)
    assert status == 0, f"{script} {argv[0]} failed:\n{stderr[-4000:]}"
    assert stdout.strip(), f"{script} {argv[0]} printed nothing"


@pytest.mark.slow
def test_core_speed_laws_table_runs_quick(tmp_path, monkeypatch):
    """``core_speed.py --laws --quick``: docs/speed.md's compiled-laws table (every shipped
    law compiled, on numpy and against the yardstick), which the plain quick run of the
    script does not reach.  Slow, as that run: 2.4 s of CPU alone (numba's load included),
    0.6 s after the plain quick run in the same process (one call per variant)."""
    monkeypatch.setenv("ORIENTFLOW_BENCHMARK_OUT", str(tmp_path / "out"))
    monkeypatch.setenv("ORIENTFLOW_BENCHMARK_PIN", "0")
    monkeypatch.chdir(tmp_path)
    status, stdout, stderr = run_in_process(BENCHMARKS / "core_speed.py", ["--laws", "--quick"])
    assert status == 0, stderr[-4000:]
    assert all(f"- {law}: compiled / yardstick" in stdout
               for law in ("Nadler", "LinearZeta", "FlowType", "Spline")), stdout
