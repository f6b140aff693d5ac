"""The regression guard's verdicts (benchmarks/regression.py) and the kernels' auto rule once
numba is loaded (kernels.wanted)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

import orientflow as of
from orientflow.schemes import kernels

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


@pytest.fixture(scope="module")
def regression():
    sys.path.insert(0, str(BENCHMARKS))  # the script imports its sibling _common
    try:
        spec = importlib.util.spec_from_file_location("regression_guard", BENCHMARKS
                                                      / "regression.py")
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(BENCHMARKS))
    return module


def _runs(seconds: list[float]) -> list[dict[str, dict[str, float]]]:
    return [{"cpu": {"Nadler implicit": s}, "wall": {"Nadler implicit": 2 * s}}
            for s in seconds]


def test_the_guard_flags_a_case_slower_beyond_its_spread_and_the_limit(regression):
    older = _runs([0.100, 0.100, 0.100])
    # 20 % slower in every round: flagged.
    rows, flagged = regression.compare(_runs([0.120, 0.121, 0.119]), older, 1.05)
    assert flagged and rows[0][-1] == "**slower**" and rows[0][5] == "1.200"
    # 3 % slower, within the limit: not flagged.
    assert not regression.compare(_runs([0.103, 0.103, 0.103]), older, 1.05)[1]
    # 12 % slower by the medians, but one round 30 % faster: within the spread.
    assert not regression.compare(_runs([0.112, 0.070, 0.130]), older, 1.05)[1]
    # No older checkout: a table of this checkout only.
    rows, flagged = regression.compare(_runs([0.1]), [], 1.05)
    assert rows == [["Nadler implicit", "100.0", "200.0"]] and not flagged


def test_auto_mode_compiles_every_march_once_numba_is_loaded(monkeypatch):
    monkeypatch.setattr(kernels, "_override", None)
    monkeypatch.setenv(kernels.MODE_VARIABLE, "auto")
    monkeypatch.delenv(kernels.DISABLE_VARIABLE, raising=False)
    single = 78 * 119  # one thesis-grid solve, below AUTO_MIN_WORK
    monkeypatch.setattr(kernels, "loaded", lambda: False)
    assert not kernels.wanted(single)
    monkeypatch.setattr(kernels, "loaded", lambda: True)
    assert kernels.wanted(single) == kernels.enabled()
    assert not kernels.wanted(single, requested=False)
    monkeypatch.setenv(kernels.MODE_VARIABLE, "never")
    assert not kernels.wanted(single)


@pytest.mark.skipif(not kernels.enabled(), reason="numba absent or disabled")
def test_a_single_solve_after_numba_is_loaded_agrees_with_numpy_to_round_off():
    # What the rule changes: a fit's later single solves (its final solve) march compiled.
    # The kernels do each node's arithmetic in the numpy path's order, so they differ from it
    # only in the last bits of a few operations (fused multiply-adds, libm against numpy's
    # exp), carried along 24 rows of A of order 1: 1e-12 is far above that and far below
    # any physical difference.
    scene = of.kinematic_hopper(nx=20, ny=25, spacing=6.9)
    of.solve(scene, of.Nadler(), compiled=True)  # numba loaded, as after a fit
    assert kernels.loaded()
    for law in (of.Nadler(), of.LinearZeta()):
        auto = of.solve(scene, law, on_failure="mask")
        numpy_path = of.solve(scene, law, on_failure="mask", compiled=False)
        assert np.array_equal(auto.valid, numpy_path.valid)
        assert np.nanmax(np.abs(auto.A - numpy_path.A)) < 1e-12
