"""The inlet-fraction estimate's batched path: several inlets marched as one numpy march
(bit for bit as separate solves), the minimum of the solutions' interpolant in f on it, and
the grid search where the interpolant is refused (each to the estimate's tolerance)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import orientflow as of
from orientflow.fitting import inlet, inlet_polynomial
from orientflow.fitting.inlet import FRACTION_TOLERANCE, estimate_fraction, grid_search, relift
from orientflow.fitting.window import fitting_scene
from orientflow.laws import Law, Nadler, Parameter
from orientflow.projections import project_2d
from orientflow.schemes.inlet_batch import InletBatch, supports
from orientflow.schemes.numpy_march import march_numpy, set_up
from orientflow.schemes.options import SolveOptions
from orientflow.schemes.registry import make_scheme
from orientflow.scores import NodeObjective, components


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
    interpolated = estimate_fraction(scene, law, numpy_path)
    assert interpolated.method.startswith("minimum of the Chebyshev interpolant")
    assert interpolated.n_solves == inlet_polynomial.DEGREE + 1
    # Every interpolant refused (as if its error estimate were too large): marched grids.
    monkeypatch.setattr(inlet_polynomial, "ACCEPTED_SHARE", -1.0)
    gridded = estimate_fraction(scene, law, numpy_path)
    assert gridded.method.startswith("grid search")
    monkeypatch.setattr(inlet, "_batch", lambda *args: None)
    brent = estimate_fraction(scene, law, numpy_path)
    assert brent.method.startswith("bounded scalar search")
    # Each is within its tolerance of the minimiser; the grid's and the interpolant's are
    # within a fine spacing (tolerance / 2) of it.
    assert abs(interpolated.fraction - brent.fraction) <= FRACTION_TOLERANCE
    assert abs(interpolated.fraction - gridded.fraction) <= 0.5 * FRACTION_TOLERANCE
    # The objective is flat at its minimum: 1e-5 relative is far more than the change
    # within the tolerance (docs/speed.md: at most 2e-6 on the packaged scenes).
    assert interpolated.value <= brent.value * (1.0 + 1e-5)
    assert interpolated.value <= gridded.value * (1.0 + 1e-5)
    # The interpolant's value is the objective's at its fraction, to the interpolation's
    # error (far below 1e-6 relative here).
    solved = of.score(of.solve(relift(scene, interpolated.fraction), law, compiled=False),
                      scene)
    assert interpolated.value == pytest.approx(solved.e_a, rel=1e-6)


def test_the_chebyshev_interpolant_reproduces_polynomials_of_its_degree():
    points = inlet_polynomial.lobatto_points(6)
    assert points[0] == 0.0 and points[-1] == 1.0 and np.all(np.diff(points) > 0)
    cubic = (points - 0.3) ** 3 - 0.2 * points
    sextic = np.stack([cubic, points ** 6], axis=-1)
    coefficients = inlet_polynomial.chebyshev_coefficients(sextic)
    x = np.linspace(0.0, 1.0, 17)
    values = inlet_polynomial.chebyshev_basis(x, 6) @ coefficients
    # Exact but for the transform's round-off (entries of order 1).
    np.testing.assert_allclose(values, np.stack([(x - 0.3) ** 3 - 0.2 * x, x ** 6], axis=-1),
                               rtol=0, atol=1e-14)
    np.testing.assert_allclose(coefficients[4:, 0], 0.0, atol=1e-15)


def test_node_objective_is_the_score_to_round_off(scene):
    cut = scene.top_rows(20)
    solution = of.solve(relift(cut, 0.4), Nadler(), compiled=False)
    nodes = cut.window_mask() & solution.valid
    forms = components(project_2d(solution.A[nodes]))
    for representation in ("T", "Q"):
        scores = of.score(solution, cut, representation)
        assert scores.n_nodes == nodes.sum()
        for objective in ("e_a", "err"):
            value = NodeObjective(cut, nodes, objective, representation).values(forms[None])
            # The same terms; only E_A's Frobenius norm sums in another order.
            assert value[0] == pytest.approx(getattr(scores, objective), rel=1e-13)


def test_inlets_whose_failures_differ_are_not_interpolated(scene):
    # psi < 0 leaves the realisable set, and which nodes the policy marks depends on f:
    # the interpolant needs the same valid nodes for every inlet, so it is refused (and the
    # estimate searches on grids, not run here for the suite's time).  8 rows are enough:
    # the inlets' invalid nodes there number 33 to 546.
    short = dataclasses.replace(scene, window=(3, 8, 25, 55))
    cut, options = fitting_scene(short, SolveOptions(on_failure="mask", compiled=False))
    batch = inlet._batch(cut, NegativePsi(), None, options)
    assert batch is not None
    values: dict[float, float] = {}
    assert inlet._interpolated_estimate(cut, batch, "e_a", "T", FRACTION_TOLERANCE,
                                        values) is None
    # The marched inlets' values are kept for the grid search.
    assert sorted(values) == list(inlet_polynomial.lobatto_points())
