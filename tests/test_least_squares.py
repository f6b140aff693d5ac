"""Least squares: the optimizer on analytic residuals, and joint fits of a law with the inlet
fractions on small twins (seconds)."""

from __future__ import annotations

import numpy as np
import pytest

import orientflow
from orientflow.errors import ConfigError
from orientflow.fitting import uncertainty
from orientflow.fitting.driver import fit
from orientflow.fitting.inlet import relift
from orientflow.fitting.uncertainty.replicates import replicate_scenes
from orientflow.laws import LinearZeta
from orientflow.optimizers import LeastSquares, NelderMead
from orientflow.projections import project_2d, traceless_form

CENTER = np.array([0.7, -1.3, 2.1])
WEIGHTS = np.array([1.0, 10.0, 0.1])
LOWER, UPPER = np.full(3, -5.0), np.full(3, 5.0)


class Residuals:
    """Residuals of a shifted quadratic (and a nonlinear term), with their objective."""

    def __init__(self) -> None:
        self.calls = 0

    def vector(self, x: np.ndarray) -> np.ndarray:
        d = x - CENTER
        return np.concatenate([np.sqrt(WEIGHTS) * d, [0.3 * d[0] * d[1]]])

    def evaluate_residuals(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.calls += len(X)
        R = np.array([self.vector(x) for x in X])
        return (R ** 2).sum(axis=1), R

    def evaluate_batch(self, X: np.ndarray) -> np.ndarray:
        return self.evaluate_residuals(X)[0]

    def __call__(self, x: np.ndarray) -> float:
        return float(self.evaluate_batch(x[None, :])[0])


def test_least_squares_finds_the_minimum_and_reports_its_work():
    objective = Residuals()
    optimizer = LeastSquares(budget=200, tol=1e-12, xtol=1e-12, gtol=1e-12)
    result = optimizer.optimize(objective, np.zeros(3), LOWER, UPPER)
    # Forward differences of step 1e-3 of the range: the minimum (a zero residual) is
    # reached to far better than the step, since J's error multiplies a vanishing residual.
    np.testing.assert_allclose(result.best_x, CENTER, atol=1e-6)
    assert result.stop_reason == "tolerance"
    report = result.report
    assert report["termination"].startswith("tolerance (")
    assert 1 <= report["jacobian_evaluations"] == report["iterations"] < 30
    # Every residual evaluation went through the record: history == calls.
    assert result.n_evaluations == objective.calls <= 200
    assert len(report["minima"]) == 1


def test_least_squares_holds_the_bounds():
    upper = np.array([5.0, 5.0, 1.0])
    result = LeastSquares(budget=200, tol=1e-12, xtol=1e-12).optimize(
        Residuals(), np.zeros(3), LOWER, upper)
    assert np.all(result.history["x"] <= upper) and np.all(result.history["x"] >= LOWER)
    assert result.best_x[2] == pytest.approx(1.0, abs=1e-6)


def test_least_squares_budget_stops_it():
    result = LeastSquares(budget=9, tol=0.0, xtol=0.0, gtol=1e-15).optimize(
        Residuals(), np.zeros(3), LOWER, UPPER)
    assert result.n_evaluations <= 9
    assert result.stop_reason == "budget"


def test_least_squares_needs_residuals():
    with pytest.raises(ConfigError, match="evaluate_residuals"):
        LeastSquares().optimize(lambda x: float(np.sum(x ** 2)), np.zeros(2), LOWER[:2],
                                UPPER[:2])


class TwoMinima(Residuals):
    """A residual with two minima, x0 = -2 (objective 0.25) and x0 = +2 (objective 0)."""

    def vector(self, x: np.ndarray) -> np.ndarray:
        return np.array([(x[0] ** 2 - 4.0) / 4.0 + 0.0 * x[1], 0.5 * (x[0] < 0), x[1]])


def test_global_phase_reports_distinct_minima_and_warns_about_the_start():
    optimizer = LeastSquares(budget=1000, starts=4, refine=5, seed=1)
    result = optimizer.optimize(TwoMinima(), np.array([-1.0, 0.5]), np.array([-3.0, -1.0]),
                                np.array([3.0, 1.0]))
    minima = result.report["minima"]
    assert len(minima) == 2
    assert minima[0]["x"][0] == pytest.approx(2.0, abs=1e-3)
    assert minima[1]["x"][0] == pytest.approx(-2.0, abs=1e-3)
    assert result.best_x[0] == pytest.approx(2.0, abs=1e-3)
    assert any("local minimum" in w for w in result.report["warnings"])



class MedianAndMean(Residuals):
    """Residuals x - 1 (three times) and x + 2 whose objective is their L1 norm, as Err's:
    the objective's minimum is the median, x = 1 (value 3); the sum of squares' is the
    mean, x = 0.25 (value 4.5)."""

    def vector(self, x: np.ndarray) -> np.ndarray:
        return np.array([x[0] - 1.0, x[0] - 1.0, x[0] - 1.0, x[0] + 2.0])

    def evaluate_residuals(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.calls += len(X)
        R = np.array([self.vector(x) for x in X])
        return np.abs(R).sum(axis=1), R


def test_least_squares_returns_its_own_minimum_not_the_lowest_objective():
    # From the objective's minimum, least squares moves to the sum of squares' and returns
    # that point with its own (higher) objective: the best by the function it minimised.
    result = LeastSquares(budget=100).optimize(MedianAndMean(), np.array([1.0]),
                                               np.array([-5.0]), np.array([5.0]))
    assert result.best_x[0] == pytest.approx(0.25, abs=1e-5)
    assert result.best_value == pytest.approx(4.5, abs=1e-4)
    assert result.history["value"].min() == pytest.approx(3.0)  # the start, not returned
    assert result.best_index == int(np.nanargmin(result.history["cost"]))
    assert result.report["local_fits"][0]["cost"] == pytest.approx(0.5 * 6.75, abs=1e-6)
    # Nelder-Mead on the same objective keeps the lowest objective value.
    nelder = NelderMead(budget=60).optimize(MedianAndMean(), np.array([1.0]),
                                            np.array([-5.0]), np.array([5.0]))
    assert nelder.best_value == pytest.approx(3.0, abs=1e-3)


# -- joint fits with the inlet fractions, on small twins ---------------------------------
TRUTH = LinearZeta(lam_a=0.9, lam_b=0.5, psi_a=0.4, psi_b=0.8, psi_c=0.3)
TRUE_FRACTION, START_FRACTION = 0.3, 0.9


def lifted_twin(r_g: float, name: str) -> orientflow.Scene:
    """A 10 x 14 hopper whose measurement is TRUTH's implicit solution from an inlet lifted
    with f = TRUE_FRACTION, returned with its inlet lifted with f = START_FRACTION (as a
    start law's estimate far from the truth might leave it)."""
    scene = orientflow.kinematic_hopper(nx=10, ny=14, spacing=14.6, r_g=r_g, name=name,
                                        window=None)
    measured = np.zeros((*scene.shape, 2, 2))
    measured[0] = traceless_form(project_2d(scene.A_inlet))
    scene.measurement = measured
    truth = relift(scene, TRUE_FRACTION)
    truth.measurement = traceless_form(project_2d(orientflow.solve(truth, TRUTH,
                                                                   "implicit").A))
    return relift(truth, START_FRACTION)


@pytest.fixture(scope="module")
def twins():
    return [lifted_twin(0.634, "rice"), lifted_twin(-0.475, "lentil")]


def _fit(twins, inlet_fraction):
    start = LinearZeta(**{**TRUTH.values, "lam_a": 0.6, "psi_c": 0.6})
    return fit(twins, start, LeastSquares(budget=150), free=["lam_a", "psi_c"],
               solve_options={"scheme": "implicit"},
               inlet_fraction=inlet_fraction, progress_interval_s=None, uncertainty=False)



def test_scored_masks_hold_every_node_a_solve_scores(twins):
    # The residual vector holds the nodes of FitObjective.scored_masks; a node Err scores
    # but the mask lacks would be invisible to least squares.  The mask once came from a
    # threshold on the raw velocity and missed 14 slow nodes of this twin's 128 that every
    # solve scores (the march thresholds its smoothed velocity).
    from orientflow.fitting.objective import FitObjective
    from orientflow.scores import score

    scene = twins[0]
    options = {"scheme": "implicit", "on_failure": "raise", "check": True}
    objective = FitObjective([scene], TRUTH, ["lam_a"], objective="err", reduce="mean",
                             solve_options=[options], constraints="none",
                             constraint_weight=1.0, failure_penalty=None, num_workers=1,
                             progress_interval_s=None)
    mask = objective.scored_masks[0]
    for law in (TRUTH, LinearZeta()):
        solution = orientflow.solve(scene, law, **options)
        scored = score(solution, scene).scored
        assert not (scored & ~mask).any()
        # What the mask holds beyond them are nodes fed from a stagnant one (the march marks
        # them invalid whatever the law): they add a zero residual.
        assert not (mask & ~scored & (solution.valid | solution.stagnant)).any()



def test_each_active_part_of_eq320_is_its_own_residual(twins):
    # lam > 1 and psi < 0 at once (both active at zeta = 1 for rice): two residuals, so the
    # linearised constraints hold both; their maximum alone hid one of them.
    from orientflow.fitting.objective import FitObjective

    options = {"scheme": "implicit", "on_failure": "raise", "check": True}
    negative_psi = LinearZeta(**{**TRUTH.values, "psi_a": -1.0})
    objective = FitObjective(twins[:1], negative_psi, ["lam_a"], objective="err",
                             reduce="mean", solve_options=[options], constraints="penalty",
                             constraint_weight=2.0, failure_penalty=None, num_workers=1,
                             progress_interval_s=None)
    both = LinearZeta(**{**negative_psi.values, "lam_a": 2.0})
    excesses = both.eq320_excesses(objective.r_g_values)
    assert (excesses[:, 0] > 0).any() and (excesses[:, 1] > 0).any()
    assert both.eq320_violation(objective.r_g_values) == pytest.approx(
        excesses.sum(axis=1).max())
    tail = objective.n_constraint_residuals
    assert tail == excesses.size
    _, vectors = objective.evaluate_residuals(np.array([[2.0]]))
    worst_cost = 2 * objective.scored_masks[0].sum()  # Err: two residuals of 1 per node
    np.testing.assert_allclose(vectors[0, -tail - 1:-1],
                               np.sqrt(worst_cost) * 2.0 * excesses.ravel(), rtol=1e-12)


def test_joint_fit_recovers_law_and_inlet_fractions(twins):
    result = _fit(twins, "fit")
    # Noise-free twins of the model itself: the truth is a zero of the residuals, and
    # Gauss-Newton converges to it to about the forward-difference accuracy times the
    # (vanishing) residual; 1e-4 leaves room for the tolerances' early stop.
    assert result.best_law.values["lam_a"] == pytest.approx(0.9, abs=1e-4)
    assert result.best_law.values["psi_c"] == pytest.approx(0.3, abs=1e-4)
    assert result.inlet_fractions == pytest.approx({"rice": TRUE_FRACTION,
                                                    "lentil": TRUE_FRACTION}, abs=1e-4)
    assert result.best_value < 1e-3 * result.start_value
    history = result.history
    assert history["inlet_fraction"].shape == (result.n_evaluations, 2)
    np.testing.assert_allclose(history["inlet_fraction"][0], START_FRACTION)
    # A step in one scene's f re-solves that scene only: fewer solves than 2 per evaluation.
    assert result.n_solves < 2 * result.n_evaluations
    assert result.optimizer_report["jacobian_evaluations"] >= 1


def test_holding_the_start_fraction_misses_the_truth(twins):
    # The same fit with the inlets held at the start's f = 0.9 lands away from the truth:
    # this is what the joint fit above fixes (the test fails if fractions are held).
    held = _fit(twins, "fixed")
    error = max(abs(held.best_law.values["lam_a"] - 0.9), abs(held.best_law.values["psi_c"]
                                                              - 0.3))
    assert error > 0.02
    assert held.inlet_fractions == {}


def test_nelder_mead_fits_the_fractions_too(twins):
    result = fit(twins, TRUTH, NelderMead(budget=3), free=["lam_a"],
                 solve_options={"scheme": "implicit"}, progress_interval_s=None,
                 uncertainty=False)
    assert set(result.inlet_fractions) == {"rice", "lentil"}
    assert result.history["inlet_fraction"].shape == (3, 2)


def test_compare_rows_show_the_inlet_fraction_and_its_standard_error():
    from orientflow.runs.columns import COLUMNS
    from orientflow.runs.read import _rows_of_summary

    summary = {"attrs": {"status": "completed"},
               "fit": {"best_parameters": {"lam_a": 0.9},
                       "inlet_fraction_standard_errors": {"rice": 0.004}},
               "scenes": [{"name": "rice", "provenance": {"inlet_lift": {"fraction": 0.31}}},
                          {"name": "given", "provenance": {}}]}
    rows = _rows_of_summary({}, summary)
    assert {"inlet_f", "inlet_f_se"} <= set(COLUMNS)
    assert (rows[0]["inlet_f"], rows[0]["inlet_f_se"]) == (0.31, 0.004)
    assert np.isnan(rows[1]["inlet_f"]) and np.isnan(rows[1]["inlet_f_se"])


def test_exploration_runs_first_and_counts_against_the_budget():
    objective = Residuals()
    result = LeastSquares(budget=200, explore=30, seed=2, tol=1e-12, xtol=1e-12).optimize(
        objective, np.zeros(3), LOWER, UPPER)
    assert result.report["explore"]["evaluations"] == 30
    assert result.n_evaluations == objective.calls <= 200
    # The local fit starts from the exploration's best point and still reaches the minimum.
    np.testing.assert_allclose(result.report["local_fits"][0]["start"],
                               result.report["explore"]["best"])
    np.testing.assert_allclose(result.best_x, CENTER, atol=1e-6)


@pytest.fixture(scope="module")
def noisy_twins(twins):
    # Declared noise of sd 0.005 on Q11 and Q12.  Noise-free twins would not do: their
    # residuals are the fit's own error, so the standard errors shrink with it and a fit
    # stopping anywhere short of the exact zero is some standard errors from it.
    return replicate_scenes(twins, [scene.measurement for scene in twins], [0.005, 0.005],
                            [5, 0])


@pytest.fixture(scope="module")
def joint_least_squares(noisy_twins):
    start = LinearZeta(**{**TRUTH.values, "lam_a": 0.6, "psi_c": 0.6})
    return fit(noisy_twins, start, LeastSquares(budget=150), free=["lam_a", "psi_c"],
               solve_options={"scheme": "implicit"}, inlet_fraction="fit",
               progress_interval_s=None)


def test_least_squares_fit_is_judged_by_its_own_estimator(joint_least_squares):
    local = joint_least_squares.uncertainty
    assert local.ok and local.estimator == "least_squares"
    assert local.scalars()["estimator"] == "least_squares"
    assert "least_squares estimator" in local.summary()
    assert local.parameter_names == ["lam_a", "psi_c", "f_inlet[rice]", "f_inlet[lentil]"]
    assert set(joint_least_squares.inlet_fraction_standard_errors) == {"rice", "lentil"}
    # The Gauss-Newton step from the fit is below one standard error: measured 0.43 here,
    # all of it from the driver keeping the history's lowest-Err point rather than the
    # least-squares end (from which it is 0.002).  Judged by Err's L1 estimator the same fit
    # was flagged stopped short (1.25 standard errors).
    assert local.standard_errors_valid
    assert local.distance_to_minimum < 0.75
    assert np.all(np.isfinite(local.standard_errors)) and np.all(local.standard_errors > 0)


def test_bootstrap_of_a_joint_fit_is_not_ragged(joint_least_squares, noisy_twins):
    # The local uncertainty has p + S entries (law and fractions), the bootstrap the law's p.
    boot = uncertainty.parametric_bootstrap(
        joint_least_squares, noisy_twins, optimizer=LeastSquares(budget=60), n_replicates=2,
        fit_options={"solve_options": {"scheme": "implicit"}})
    assert boot.parameter_names == joint_least_squares.free_parameters == ["lam_a", "psi_c"]
    assert boot.estimates.shape == boot.standard_errors.shape == (2, 2)
    assert np.isfinite(boot.standard_errors).all() and not boot.stalled.any()
    # Replicates come from the fitted law with its fitted fractions (the scenes' inlets are
    # lifted with f = 0.9, the fit's ~0.3), so the noise estimated from the measurement is
    # the declared 0.005 (measured 0.0052, 0.0051; from the scenes' inlets 0.022, 0.019).
    assert boot.sigma == pytest.approx([0.005, 0.005], rel=0.1)
    se = joint_least_squares.uncertainty.standard_errors[:2]
    assert np.all(np.abs(boot.estimates - boot.generating) < 5 * se)
