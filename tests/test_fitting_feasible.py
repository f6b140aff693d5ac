"""Fitting inside eq. 3.20 by construction (``constraints="feasible"``) and the warning of
a fit that ends on a failure plateau."""

from __future__ import annotations

import numpy as np
import pytest

import orientflow
from orientflow.errors import ConfigError
from orientflow.fitting.driver import fit
from orientflow.fitting.feasible import feasible_map, held_outside
from orientflow.fitting.objective import FitObjective
from orientflow.fitting.results import OK
from orientflow.fitting.uncertainty.local import _penalty_terms
from orientflow.laws import FlowType, LinearZeta, Spline
from orientflow.optimizers import LeastSquares, NelderMead
from orientflow.projections import project_2d, traceless_form

RICE_R_G, LENTIL_R_G = 0.634, -0.475
NAMES = list(LinearZeta.parameters)
# psi < 0 everywhere with large lam: the march fails on every scene (tests/test_fitting.py).
FAILING = LinearZeta(lam_a=4.0, lam_b=4.0, psi_a=-4.0, psi_b=-4.0, psi_c=-1.0)


@pytest.fixture(scope="module")
def rice():
    truth = LinearZeta(lam_a=0.6, lam_b=1.2, psi_a=-0.5, psi_b=-1.0, psi_c=1.1)
    scene = orientflow.kinematic_hopper(nx=12, ny=16, spacing=11.5, r_g=RICE_R_G, name="rice")
    scene.measurement = traceless_form(project_2d(orientflow.solve(scene, truth).A))
    return scene


@pytest.mark.parametrize("free", [NAMES, ["lam_a", "psi_a", "psi_b"], ["psi_a", "psi_c"]])
def test_every_point_of_the_box_is_a_law_inside_eq320(free):
    # Start inside eq. 3.20 so that the held parameters do not violate it themselves.
    start = LinearZeta(lam_a=0.5, lam_b=1.0, psi_a=0.2, psi_b=-0.3, psi_c=0.4)
    index = [NAMES.index(name) for name in free]
    lower, upper = (bound[index] for bound in LinearZeta.bounds())
    mapping = feasible_map(start, free, [RICE_R_G, LENTIL_R_G], lower, upper)
    unit = np.random.default_rng(0).random((500, len(free)))
    U = mapping.lower + unit * (mapping.upper - mapping.lower)
    X = mapping.to_law(U)
    for u, x in zip(U, X, strict=True):
        vector = start.vector()
        vector[index] = x
        law = start.with_vector(vector)
        # Exactly on the set up to the rounding of psi_c = g + s (a few ulps of 5).
        assert law.eq320_violation([RICE_R_G, LENTIL_R_G]) <= 1e-12
        assert np.all((lower <= x) & (x <= upper))
        # One to one where psi_c is neither clipped at its bound nor pressed onto its floor
        # (there psi_c - g = softness * exp(-10) still resolves c to about 1e-9).
        position = free.index("psi_c") if "psi_c" in free else None
        if position is None or (abs(vector[4]) < 4.9 and u[position] - mapping.floor(
                vector[2], vector[3]) > -10 * mapping.softness):
            np.testing.assert_allclose(mapping.from_law(x), u, rtol=0, atol=1e-8)


def test_a_start_outside_eq320_starts_on_its_nearest_edge():
    table_41 = LinearZeta()  # lam_b |r_g| = 1.35 for rice
    lower, upper = LinearZeta.bounds()
    mapping = feasible_map(table_41, NAMES, [RICE_R_G, LENTIL_R_G], lower, upper)
    moved = mapping.to_law(mapping.from_law(table_41.vector()))[0]
    np.testing.assert_allclose(moved, [0.17609, 1 / RICE_R_G, -1.1723, -1.4416, 1.3951])


def test_feasible_fits_only_laws_inside_eq320_and_warns_on_a_failure_plateau(rice):
    result = fit([rice], FAILING, NelderMead(budget=8), constraints="feasible",
                 progress_interval_s=None, uncertainty=False)
    assert result.constraints == "feasible"
    assert np.all(result.history["constraint_violation"] <= 1e-12)
    assert np.all(result.history["status"] == OK)  # psi >= 0: the march solves
    assert not any("failure plateau" in warning for warning in result.warnings)
    # Without the map least squares from there sees only failures: a zero Jacobian, a stop
    # "by tolerance" at once, and a warning that says what happened.
    plateau = fit([rice], FAILING, LeastSquares(budget=20), progress_interval_s=None,
                  uncertainty=False)
    assert np.all(plateau.history["status"] != OK)
    assert any("failure plateau" in warning and "'rice'" in warning
               for warning in plateau.warnings)


def test_feasible_is_a_penalty_for_a_law_without_a_map(rice):
    result = fit([rice], FlowType(), NelderMead(budget=2), constraints="feasible",
                 progress_interval_s=None, uncertainty=False)
    assert result.constraints == "penalty"
    assert any("no map onto eq. 3.20" in warning for warning in result.warnings)
    with pytest.raises(ConfigError, match="linear_zeta"):
        feasible_map(FlowType(), list(FlowType.parameters), [RICE_R_G], *FlowType.bounds())


def test_the_uncertainty_holds_the_fits_own_penalties(rice):
    # A rough spline: its smoothness penalty P (quadratic in the knots) enters both
    # estimators with its exact Hessian and gradient (no solve: the penalties are the law's).
    rough = Spline(smoothness=0.5)
    vector = rough.vector() + 0.3 * np.sin(np.arange(rough.vector().size))
    low, high = Spline.bounds()
    rough = rough.with_vector(np.clip(vector, low + 0.05, high - 0.05))  # room to difference
    objective = FitObjective([rice], rough, list(rough.parameters), objective="err",
                             reduce="mean", solve_options=[{}], constraints="penalty",
                             constraint_weight=1.0, failure_penalty=None, num_workers=1,
                             progress_interval_s=None)
    z = rough.vector()
    lower, upper = Spline.bounds()
    hessian, gradient, constraint = _penalty_terms(objective, z, np.full(z.size, 1e-6),
                                                   lower, upper, "objective")
    assert not constraint

    def penalty(x):
        return rough.with_vector(x).penalty()

    # Central differences of a quadratic are exact up to rounding (step 0.01 of a knot).
    for i, j in ((0, 0), (0, 1), (3, 5), (z.size - 1, z.size - 2)):
        e_i, e_j = 0.01 * np.eye(z.size)[i], 0.01 * np.eye(z.size)[j]
        exact = (penalty(z + e_i + e_j) - penalty(z + e_i - e_j) - penalty(z - e_i + e_j)
                 + penalty(z - e_i - e_j)) / (4e-4)
        assert hessian[i, j] == pytest.approx(exact, rel=1e-6, abs=1e-9)
        assert gradient[i] == pytest.approx((penalty(z + e_i) - penalty(z - e_i)) / 0.02,
                                            rel=1e-6, abs=1e-9)
    # Least squares holds sqrt(P) as a residual: half the cost's P, one scene's weight 1.
    squares = _penalty_terms(objective, z, np.full(z.size, 1e-6), lower, upper,
                             "least_squares")
    np.testing.assert_allclose(squares[0], 0.5 * hessian, rtol=1e-12)
    # Beyond eq. 3.20 a least-squares fit's per-part residuals enter as the fit has them;
    # the objective's estimator takes eq. 3.20 as a bound (and LinearZeta has no P).
    beyond = LinearZeta(lam_a=0.5, lam_b=1.0 / RICE_R_G + 0.01, psi_a=0.2, psi_b=0.2, psi_c=0.3)
    objective = FitObjective([rice], beyond, NAMES, objective="err", reduce="mean",
                             solve_options=[{}], constraints="penalty", constraint_weight=1.0,
                             failure_penalty=None, num_workers=1, progress_interval_s=None)
    lower, upper = LinearZeta.bounds()
    step = np.full(5, 1e-6)
    hessian, gradient, constraint = _penalty_terms(objective, beyond.vector(), step, lower,
                                                   upper, "least_squares")
    assert constraint and hessian[1, 1] > 0 and gradient[1] > 0  # back towards lam_b edge
    np.testing.assert_allclose(hessian[2:, :], 0.0, atol=1e-6)  # psi: not active
    assert _penalty_terms(objective, beyond.vector(), step, lower, upper, "objective") is None
    # The log names a penalised value as such, not as the scenes' Err.
    assert objective.value_label(1450.0, 0.4) == "mean err with the eq. 3.20 penalty 1450"
    assert objective.value_label(131.7, 0.0) == "mean err 131.7"
    objective.constraints = "none"
    assert objective.value_label(131.7, 0.4) == "mean err 131.7"


def test_held_parameters_outside_eq320_are_named_with_the_penalty_they_force(rice):
    # `fit.free=[psi_c]` from Table 4.1: the held lam_b (|r_g| lam_b = 1.35 on rice) breaks
    # eq. 3.20 for every candidate, so every objective value carries the same penalty (a
    # thesis-scene fit read 1925.6 as its Err where its scenes' mean Err was 475.6).
    table_41 = LinearZeta()
    r_g = [RICE_R_G, LENTIL_R_G]
    phrases, forced = held_outside(table_41, ["psi_c"], r_g)
    assert len(phrases) == 1 and phrases[0].startswith("lam_b = 2.1336 gives lam sign(r_g) 1.353")
    # The forced violation is what the objective records at any point of the map's box.
    on_floor = table_41.with_vector(np.array([0.17609, 2.1336, -1.1723, -1.4416, 0.914]))
    assert on_floor.eq320_violation(r_g) == pytest.approx(forced, abs=1e-12)
    # Free parameters that can satisfy eq. 3.20 force nothing.
    assert held_outside(table_41, NAMES, r_g) == ([], 0.0)
    assert held_outside(table_41, ["lam_b", "psi_c"], r_g) == ([], 0.0)
    sunk = LinearZeta(lam_a=0.5, lam_b=1.0, psi_b=-3.0, psi_c=1.0)  # psi -0.902 at zeta 0
    phrases, forced = held_outside(sunk, ["lam_a", "lam_b", "psi_a"], r_g)
    assert phrases == ["psi_b = -3 with psi_c = 1 gives psi -0.902 at zeta 0, below 0"]
    assert forced == pytest.approx(0.902)
    # A sphere (r_g = 0) has psi = psi_c: a held psi_c < 0 breaks eq. 3.20 there.
    assert held_outside(LinearZeta(psi_c=-0.1), ["lam_a"], [0.0])[1] == pytest.approx(0.1)
    result = fit([rice], table_41, NelderMead(budget=2), free=["psi_c"], constraints="feasible",
                 progress_interval_s=None, uncertainty=False)
    warning, = (w for w in result.warnings if "moves only the free parameters" in w)
    history = result.history
    assert np.all(history["status"] == OK)
    penalty = history["objective"] - history["per_scene"][:, 0]  # one scene: its Err
    np.testing.assert_allclose(penalty, penalty[0], rtol=1e-12)  # the same for every candidate
    assert f"penalty of {penalty[0]:.6g}" in warning
