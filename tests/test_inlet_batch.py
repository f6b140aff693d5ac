"""The inlet-fraction estimate's batched path: several inlets marched as one numpy march
(bit for bit as separate solves) and the grid search on it (to the estimate's tolerance)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import orientflow as of
from orientflow.fitting import inlet
from orientflow.fitting.inlet import FRACTION_TOLERANCE, estimate_fraction, grid_search, relift
from orientflow.laws import Law, Nadler, Parameter
from orientflow.schemes.inlet_batch import InletBatch, supports
from orientflow.schemes.numpy_march import march_numpy, set_up
from orientflow.schemes.options import SolveOptions
from orientflow.schemes.registry import make_scheme


class NegativePsi(Law):
    """Constant ``(lam, psi)`` with ``psi < 0``: the model leaves the realisable set, so the
    failure policy marks nodes (the batch's per-inlet path)."""

    parameters = {"lam": Parameter(0.9, -1.0, 1.0), "psi": Parameter(-0.4, -1.0, 1.0)}
    inputs = ("r_g",)

    def compute(self, x):
        return np.asarray(self.values["lam"]), np.asarray(self.values["psi"])


@pytest.fixture(scope="module")
def scene():
    """rice_10mm with a window of its top 20 rows (a cheap estimate: 20 rows marched)."""
    return dataclasses.replace(of.load_scene("rice_10mm"), window=(5, 20, 25, 55))


@pytest.mark.parametrize("law", [Nadler(), NegativePsi()], ids=["nadler", "psi<0"])
def test_inlets_marched_together_are_separate_solves_bit_for_bit(scene, law):
    cut = scene.top_rows(20)
    stepper = make_scheme("semi_lagrangian")
    options = SolveOptions(on_failure="mask")
    trials = [relift(cut, fraction) for fraction in (0.0, 0.37, 1.0)]
    setup = set_up(trials[0], law, stepper, options)
    assert supports(setup)
    together = InletBatch(setup).march(np.stack([trial.A_inlet for trial in trials]))
    alone = [march_numpy(set_up(trial, law, stepper, options)) for trial in trials]
    counts = ("n_invalid", "dependent_nodes", "non_realisable_nodes", "diverged_nodes")
    for batched, single in zip(together, alone, strict=True):
        # Bit for bit: every node sees the same numpy functions of the same values.
        np.testing.assert_array_equal(batched.A, single.A)
        np.testing.assert_array_equal(batched.valid, single.valid)
        for name in counts:
            assert getattr(batched.diagnostics, name) == getattr(single.diagnostics, name)
    if isinstance(law, NegativePsi):  # the per-inlet failure path was taken
        assert together[0].diagnostics.non_realisable_nodes > 0


@pytest.mark.parametrize("minimiser", [0.0, 1e-3, 0.2308, 0.5, 0.93, 1.0])
def test_grid_search_finds_the_minimiser_to_the_tolerance(minimiser):
    seen: list[float] = []

    def evaluate(points):
        seen.extend(points)
        # Smooth, not a parabola (so the first guess is off), minimum at `minimiser`.
        return [np.expm1(abs(x - minimiser) * 3.0) ** 2 + 0.1 * (x - minimiser) ** 4
                for x in points]

    found = grid_search(evaluate, FRACTION_TOLERANCE)
    assert abs(found - minimiser) <= 0.5 * FRACTION_TOLERANCE + 1e-12
    assert len(seen) == len(set(seen)) and len(seen) <= 60


def test_batched_estimate_agrees_with_the_bounded_search(scene, monkeypatch):
    law = Nadler()
    # compiled=False: the numpy path even where an earlier test loaded numba (with the
    # kernels loaded the estimate's solves are compiled, and Brent's search is taken).
    numpy_path = {"compiled": False}
    batched = estimate_fraction(scene, law, numpy_path)
    assert batched.method.startswith("grid search")
    monkeypatch.setattr(inlet, "_batch", lambda *args: None)
    brent = estimate_fraction(scene, law, numpy_path)
    assert brent.method.startswith("bounded scalar search")
    # Both are the best fraction they evaluated, each within its tolerance of the minimiser.
    assert abs(batched.fraction - brent.fraction) <= FRACTION_TOLERANCE
    assert batched.value <= brent.value * (1.0 + 1e-5)
