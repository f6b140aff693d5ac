"""Fitting: twin experiments, identifiability, noise, reproducibility, failure handling.

Twin experiments use coarse analytic hoppers (16 x 24 nodes at 8.6 mm, the whole grid
scored) whose measurement is the implicit solution of a linear-zeta law with parameters
``TRUTH`` away from the Table 4.1 defaults; every fit starts from the defaults.
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
import pytest

import orientflow
from orientflow.experiment.run import law_range
from orientflow.fitting.driver import fit
from orientflow.fitting.results import LAW_REJECTED, NON_REALISABLE, OK, SOLVER_FAILED, FitResult
from orientflow.laws import LinearZeta, Nadler
from orientflow.laws.base import eq320_excess
from orientflow.optimizers import CMA, NelderMead
from orientflow.projections import project_2d, traceless_form

TRUTH = LinearZeta(lam_a=0.6, lam_b=1.2, psi_a=-0.5, psi_b=-1.0, psi_c=1.1)
RICE_R_G, LENTIL_R_G = 0.634, -0.475


def twin_scene(r_g: float, name: str, noise: float = 0.0, seed: int = 0,
               scheme: str = "semi_lagrangian", grid: tuple[int, int, float] = (16, 24, 8.6)
               ) -> orientflow.Scene:
    """A coarse hopper measured (as Q, symmetry-axis convention) from TRUTH's solution."""
    nx, ny, spacing = grid
    scene = orientflow.kinematic_hopper(nx=nx, ny=ny, spacing=spacing, r_g=r_g, name=name)
    Q = traceless_form(project_2d(orientflow.solve(scene, TRUTH, scheme).A))
    if noise:
        rng = np.random.default_rng(seed)
        q11, q12 = (noise * rng.standard_normal(scene.shape) for _ in range(2))
        Q = Q + np.stack([np.stack([q11, q12], -1), np.stack([q12, -q11], -1)], -2)
    scene.measurement = Q
    return scene


@pytest.fixture(scope="module")
def rice():
    return twin_scene(RICE_R_G, "rice")


@pytest.fixture(scope="module")
def lentil():
    return twin_scene(LENTIL_R_G, "lentil")


def identifiable(vector: np.ndarray, r_g: float) -> np.ndarray:
    """What one scene of shape ratio r_g determines: lam_a, lam_b and psi at zeta = 1, 0."""
    lam_a, lam_b, psi_a, psi_b, psi_c = vector
    return np.array([lam_a, lam_b, psi_a * abs(r_g) + psi_c, psi_b * abs(r_g) + psi_c])


def test_objective_is_zero_at_the_truth_and_flat_along_the_unidentifiable_direction(rice):
    # On one scene psi = (psi_a zeta + psi_b (1 - zeta)) |r_g| + psi_c only depends on
    # psi_a |r_g| + psi_c and psi_b |r_g| + psi_c: moving along (0, 0, 1, 1, -|r_g|) leaves
    # the law, hence Err, unchanged.  Err cannot identify that direction from one scene.
    direction = np.array([0.0, 0.0, 1.0, 1.0, -abs(RICE_R_G)])
    steps = np.array([0.0, -0.3, 0.3, 0.6])
    points = np.array([TRUTH.vector() + t * direction for t in steps])
    moved = np.array([TRUTH.vector() + t * np.array([0.0, 0.0, 1.0, 1.0, 0.0]) for t in steps])
    result = fit([rice], TRUTH, _Replay(np.vstack([points, moved])), progress_interval_s=None)
    objective = result.history["objective"]
    assert np.abs(objective[:4]).max() < 1e-9
    # ... while a move of the same size off that direction is clearly seen.
    assert objective[5:8].min() > 1.0


class _Replay(NelderMead):
    """Evaluates given points in order (a fixed design, to probe the objective)."""

    name = "nelder_mead"

    def __init__(self, points: np.ndarray) -> None:
        super().__init__(budget=len(points))
        self.points = points

    def _run(self, evaluations, x0, lower, upper):
        evaluations.batch(self.points)
        return "replayed"


@pytest.mark.slow
def test_nelder_mead_joint_fit_recovers_all_five_parameters():
    # Two shape ratios make psi_a, psi_b, psi_c identifiable (thesis Table 4.1 is one
    # parameter set fitted jointly to rice and lentils).  Nelder-Mead's path depends on the
    # scheme: with the implicit scheme on 16 x 24 nodes it reaches the truth within 0.03
    # after 260-280 evaluations; with semi_lagrangian it stops on its tolerance at Err 0.54
    # (the objective falls monotonically from there to 0 at the truth: a collapsed simplex).
    # Here crank_nicolson_linear on 10 x 14 nodes at 14.6 mm (about the same hopper, a third
    # of the CPU): measured within 0.04 of the truth after 150 evaluations, 0.004 after 200.
    grid = (10, 14, 14.6)
    rice, lentil = (twin_scene(r_g, name, scheme="crank_nicolson_linear", grid=grid)
                    for r_g, name in ((RICE_R_G, "rice"), (LENTIL_R_G, "lentil")))
    result = fit([rice, lentil], LinearZeta(), NelderMead(budget=220),
                 solve_options={"scheme": "crank_nicolson_linear"}, progress_interval_s=None)
    assert result.n_failures == 0 or result.best_value < 0.5
    np.testing.assert_allclose(result.best_law.vector(), TRUTH.vector(), atol=0.03)
    assert result.best_value < 0.01 * result.start_value
    assert result.history["per_scene"].shape == (result.n_evaluations, 2)
    assert result.scene_names == ["rice", "lentil"]


@pytest.mark.slow
def test_cma_single_scene_recovers_what_is_identifiable(rice):
    # Exploratory runs (seeds 0-3) were within 0.022 of the truth after 640 evaluations
    # and within 3e-4 after 800; 0.05 leaves room for other seeds and platforms.
    result = fit([rice], LinearZeta(), CMA(budget=640, seed=0), progress_interval_s=None)
    recovered = identifiable(result.best_law.vector(), RICE_R_G)
    np.testing.assert_allclose(recovered, identifiable(TRUTH.vector(), RICE_R_G), atol=0.05)
    assert result.best_value < 0.01 * result.start_value


def law_curves(law: LinearZeta, r_g: float, zetas: np.ndarray) -> np.ndarray:
    """``(lam, psi)`` of ``law`` on uniaxial tensors of the given orderings, ``(2, n)``."""
    A = np.array([np.diag([1 / 3 + 2 * t / 3, 1 / 3 - t / 3, 1 / 3 - t / 3]) for t in zetas])
    return np.array(law(r_g, A))


@pytest.mark.slow
def test_noisy_measurement_recovers_the_law_within_band():
    # Noise of 0.02 on each of Q11 and Q12 (|Q| of the scene is about 0.3-0.6), seed 1.
    # The scene's orderings span zeta of about 0.3-0.6, so what the data determine is the
    # law over that range: the stated band is |d lam|, |d psi| < 0.1 for zeta in [0.3, 0.6].
    # The end-point parameters (lam_a at zeta = 1, lam_b at zeta = 0) are extrapolations
    # and move along an anti-correlated valley (by up to ~0.4 at noise 0.03, seen in
    # exploratory runs); they are only checked to stay within 0.5.
    scene = twin_scene(RICE_R_G, "rice_noisy", noise=0.02, seed=1)
    result = fit([scene], LinearZeta(), NelderMead(budget=300), progress_interval_s=None)
    zetas = np.linspace(0.3, 0.6, 7)
    deviation = law_curves(result.best_law, RICE_R_G, zetas) - law_curves(TRUTH, RICE_R_G,
                                                                           zetas)
    assert np.abs(deviation).max() < 0.1
    error = identifiable(result.best_law.vector(), RICE_R_G) - identifiable(TRUTH.vector(),
                                                                           RICE_R_G)
    assert np.abs(error).max() < 0.5
    # The fit explains the data down to the noise floor (Err at the truth), not below it.
    truth_value = fit([scene], TRUTH, _Replay(TRUTH.vector()[None]),
                      progress_interval_s=None).best_value
    assert 0.9 * truth_value < result.best_value <= truth_value


@pytest.mark.slow
def test_cma_with_two_workers_is_reproducible(rice, lentil):
    def run(num_workers):
        return fit([rice, lentil], LinearZeta(), CMA(budget=24, seed=7),
                   num_workers=num_workers, progress_interval_s=None)

    first, second, serial = run(2), run(2), run(1)
    for key in ("parameters", "objective", "per_scene", "scene_status", "status"):
        np.testing.assert_array_equal(first.history[key], second.history[key])
        np.testing.assert_array_equal(first.history[key], serial.history[key])
    assert first.best_law.values == second.best_law.values
    assert first.n_evaluations == 24


def test_failing_region_is_penalised_logged_and_not_fatal(rice, caplog):
    # psi < 0 with large lam: the march diverges or leaves the realisable set.
    start = LinearZeta(lam_a=4.0, lam_b=4.0, psi_a=-4.0, psi_b=-4.0, psi_c=-1.0)
    with caplog.at_level(logging.WARNING, logger="orientflow.fitting"):
        result = fit([rice], start, NelderMead(budget=12), progress_interval_s=None)
    status = result.history["status"]
    assert result.n_evaluations == 12
    assert result.n_failures == np.count_nonzero(status) >= 10
    assert set(status[status != OK]) <= {SOLVER_FAILED, NON_REALISABLE}
    assert np.all(np.isfinite(result.history["objective"]))
    assert np.all(np.isnan(result.history["per_scene"][status != OK]))
    # Any failure costs more than the worst possible fit (1.25 per scored node).
    n_nodes = orientflow.score(orientflow.solve(rice, TRUTH), rice).n_nodes
    assert result.history["objective"][status != OK].min() >= 2 * 1.25 * n_nodes
    assert "penalised" in caplog.text and "rice" in caplog.text
    assert result.failures[0].startswith("evaluation 0 at LinearZeta(lam_a=4")


def test_eq320_constraint_as_penalty_and_as_bound(rice):
    # Table 4.1 itself violates eq. 3.20 for rice: lam_b r_g = 2.1336 * 0.634 > 1.
    assert LinearZeta().eq320_violation([RICE_R_G]) == pytest.approx(2.1336 * RICE_R_G - 1)
    assert TRUTH.eq320_violation([RICE_R_G, LENTIL_R_G]) == 0.0
    assert Nadler().eq320_violation([RICE_R_G, LENTIL_R_G]) == 0.0

    points = np.array([LinearZeta().vector(), TRUTH.vector()])
    free = fit([rice], LinearZeta(), _Replay(points), progress_interval_s=None)
    penalised = fit([rice], LinearZeta(), _Replay(points), constraints="penalty",
                    progress_interval_s=None)
    hard = fit([rice], LinearZeta(), _Replay(points), constraints="hard",
               progress_interval_s=None)
    violation = 2.1336 * RICE_R_G - 1
    # The penalty's scale counts the window's nodes that are not stagnant, the nodes the
    # dependence rule masks in a solve included (FitObjective's worst value).
    solution = orientflow.solve(rice, TRUTH)
    flowing = dataclasses.replace(solution, valid=~solution.stagnant)
    worst = 1.25 * orientflow.score(flowing, rice).n_nodes
    assert penalised.history["objective"][0] == pytest.approx(
        free.history["objective"][0] + violation * worst)
    assert penalised.history["objective"][1] == free.history["objective"][1]
    assert hard.history["status"][0] != OK and hard.history["status"][1] == OK
    assert hard.history["objective"][0] == pytest.approx((2 + violation) * worst)
    np.testing.assert_allclose(hard.history["constraint_violation"], [violation, 0.0])


def test_eq320_is_one_rule_for_the_fit_and_the_run(rice):
    # lam of the wrong sign for rice (0 < lam sign(r_g) < 1 fails) though |lam| < 1, psi > 0.
    wrong_sign = LinearZeta(lam_a=-0.5, lam_b=0.0, psi_a=0.5, psi_b=0.5, psi_c=0.1)
    assert wrong_sign.eq320_violation([RICE_R_G]) > 0.0
    extremes = law_range(wrong_sign, rice, orientflow.solve(rice, wrong_sign), {})
    assert extremes["lam_min"] < 0.0 and abs(extremes["lam_min"]) < 1.0
    assert extremes["psi_min"] > 0.0
    assert extremes["expectation_violated"] is True
    # lam is proportional to r_g: the sign is wrong for an oblate grain too.
    assert wrong_sign.eq320_violation([LENTIL_R_G]) > 0.0
    elementwise = eq320_excess(np.array([0.3, -0.3, 1.2, 0.3]), np.array([1.0, 1.0, 1.0, -0.2]),
                               RICE_R_G)
    np.testing.assert_allclose(elementwise, [0.0, 0.3, 0.2, 0.2])
    # TRUTH satisfies eq. 3.20 on rice: the run's check agrees.
    assert law_range(TRUTH, rice, orientflow.solve(rice, TRUTH), {})[
        "expectation_violated"] is False


def test_free_subset_and_bounds(rice):
    result = fit([rice], LinearZeta(), NelderMead(budget=60), free=["lam_a", "lam_b"],
                 bounds={"lam_a": (0.0, 1.0)}, progress_interval_s=None)
    parameters = result.history["parameters"]
    np.testing.assert_array_equal(parameters[:, 2:], np.tile(LinearZeta().vector()[2:],
                                                             (len(parameters), 1)))
    assert parameters[:, 0].min() >= 0.0 and parameters[:, 0].max() <= 1.0
    assert result.free_parameters == ["lam_a", "lam_b"]


def test_e_a_objective_summed(rice, lentil):
    points = TRUTH.vector()[None] + np.array([[0.0], [0.1]]) * np.eye(5)[0]
    mean = fit([rice, lentil], TRUTH, _Replay(points), objective="e_a",
               progress_interval_s=None)
    total = fit([rice, lentil], TRUTH, _Replay(points), objective="e_a", reduce="sum",
                progress_interval_s=None)
    assert mean.history["objective"][0] < 1e-12
    np.testing.assert_allclose(total.history["objective"],
                               mean.history["per_scene"].sum(axis=1))
    np.testing.assert_allclose(mean.history["objective"],
                               mean.history["per_scene"].mean(axis=1))
    assert 0.001 < mean.history["objective"][1] < 0.2


def test_result_fields_and_scalars(rice):
    result = fit([rice], LinearZeta(), NelderMead(budget=8), progress_interval_s=None)
    assert isinstance(result, FitResult)
    assert result.optimizer_name == "nelder_mead"
    assert result.parameter_names == ["lam_a", "lam_b", "psi_a", "psi_b", "psi_c"]
    history = result.history
    n = result.n_evaluations
    assert history["parameters"].shape == (n, 5)
    for key in ("objective", "status", "time_s", "best_objective"):
        assert history[key].shape == (n,)
    assert history["status"].dtype.kind == "i"
    assert np.all(history["time_s"] > 0)
    assert np.all(np.diff(history["best_objective"]) <= 0)
    assert result.best_value == history["objective"].min()
    scalars = result.scalars()
    assert scalars["fit_lam_a"] == result.best_law.lam_a
    assert scalars["fit_n_evaluations"] == n


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"objective": "rmse"}, "objective must be one of"),
    ({"reduce": "max"}, "reduce must be one of"),
    ({"constraints": "soft"}, "constraints must be one of"),
    ({"free": ["lam_z"]}, "free must name some"),
    ({"bounds": {"lam_a": (-9.0, 1.0)}}, "the law's bounds"),
    ({"bounds": {"lam_a": (0.5, 1.0)}}, "lies outside its fit bounds"),
])
def test_bad_fit_options_are_named(rice, kwargs, message):
    with pytest.raises(ValueError, match=message):
        fit([rice], LinearZeta(), "nelder_mead", **kwargs)


def test_bad_fit_inputs_are_named(rice):
    bare = orientflow.kinematic_hopper(nx=16, ny=24, spacing=8.6, name="bare")
    with pytest.raises(ValueError, match="scene 'bare' has no measurement"):
        fit([bare], LinearZeta(), "nelder_mead")
    with pytest.raises(ValueError, match="law Nadler has no free parameters"):
        fit([rice], Nadler(), "nelder_mead")
    with pytest.raises(ValueError, match="unknown optimizer 'bfgs'"):
        fit([rice], LinearZeta(), "bfgs")


def test_law_rejecting_parameters_is_a_counted_failure(rice):
    class Picky(LinearZeta):
        def __init__(self, **values):
            super().__init__(**values)
            if self.values["lam_a"] > 0.5:
                raise ValueError("lam_a above 0.5 is not allowed by this law")

    points = np.array([Picky().vector(), Picky().vector() + [0.5, 0, 0, 0, 0]])
    result = fit([rice], Picky(), _Replay(points), progress_interval_s=None)
    assert list(result.history["status"]) == [OK, LAW_REJECTED]
    assert "not allowed" in result.failures[0]


class _ExponentialResiduals:
    """Residuals of a two-term curve fit with a known minimum (no solve): a cheap stand-in
    for the fit's residual vector, with a curved landscape a stale Jacobian can mislead."""

    truth = np.array([1.3, 2.1, 0.4, 3.3])

    def __init__(self) -> None:
        self.t = np.linspace(0.0, 1.0, 200)

    def _curve(self, x: np.ndarray) -> np.ndarray:
        return x[0] * np.exp(-x[1] * self.t) + x[2] * np.sin(x[3] * self.t)

    def evaluate_residuals(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        R = np.array([self._curve(x) - self._curve(self.truth) for x in X])
        return np.abs(R).sum(axis=1), R

    def evaluate_batch(self, X: np.ndarray) -> np.ndarray:
        return self.evaluate_residuals(X)[0]

    def __call__(self, x: np.ndarray) -> float:
        return float(self.evaluate_batch(x[None, :])[0])


def test_broyden_updates_reach_the_minimum_and_confirm_it_with_a_fresh_jacobian():
    """Rank-one updates between finite-difference Jacobians (the thesis preset's
    ``optimizer.broyden``) reach the same minimum as finite differences alone, count their
    updates, and end with a confirming fit whose Jacobians are all finite differences."""
    from orientflow.optimizers import LeastSquares

    x0, lower, upper = np.array([0.5, 1.0, 1.0, 2.0]), np.zeros(4), np.full(4, 5.0)
    plain = LeastSquares(budget=400).optimize(_ExponentialResiduals(), x0, lower, upper)
    updated = LeastSquares(budget=400, broyden=4).optimize(_ExponentialResiduals(), x0,
                                                           lower, upper)
    for result in (plain, updated):
        assert result.stop_reason == "tolerance"
        # Noise-free residuals of a well-determined curve: the minimum to 1e-6.
        np.testing.assert_allclose(result.best_x, _ExponentialResiduals.truth, atol=1e-6)
    local = updated.report["local_fits"][0]
    assert local["broyden_updates"] > 0 and local["confirmations"] == 1
    assert plain.report["local_fits"][0]["broyden_updates"] == 0
    assert updated.n_evaluations < plain.n_evaluations  # 35 against 40 when written
    with pytest.raises(ValueError, match="broyden must be >= 0"):
        LeastSquares(broyden=-1)
