"""The flow-aware law FlowType and the data-driven law Spline: their formulas, ranges and
shapes, the smoothness penalty reaching the fit objective, and short fits on a packaged
scene."""

from __future__ import annotations

import numpy as np
import pytest

import orientflow
from orientflow.errors import ConfigError
from orientflow.fitting.driver import fit
from orientflow.fitting.objective import FitObjective
from orientflow.laws import FlowRow, FlowType, Nadler, Spline
from orientflow.optimizers import NelderMead

ISOTROPIC = np.eye(3) / 3.0
ALIGNED = np.diag([1.0, 0.0, 0.0])


def _flow(xi: float) -> FlowRow:
    strain = np.array([1.0])
    spin = strain * (1.0 - xi) / (1.0 + xi)
    return FlowRow.from_gradient(np.array([[[0.0, strain[0] + spin[0], 0.0],
                                            [strain[0] - spin[0], 0.0, 0.0],
                                            [0.0, 0.0, 0.0]]]) / np.sqrt(2.0))


def test_flow_type_is_nadler_at_its_defaults_and_reads_the_flow():
    r_g = 0.634
    nadler_lam, nadler_psi = Nadler()(r_g, None)
    for xi in (-0.5, 0.0, 0.9):
        lam, psi = (float(v[0]) for v in FlowType()(r_g, ISOTROPIC, _flow(xi)))
        assert lam == pytest.approx(nadler_lam, rel=3e-3) and psi == pytest.approx(nadler_psi)
    law = FlowType(lam_f=1.0, psi_f=0.5)
    np.testing.assert_allclose(_flow(0.9).flow_type, 0.9)
    lam, psi = (float(v[0]) for v in law(r_g, ISOTROPIC, _flow(0.9)))
    assert lam == pytest.approx(np.tanh(r_g * (1.83 + 0.9)))
    assert psi == pytest.approx(0.85 * np.exp(-4 * r_g**2) * 1.45)


def test_flow_type_keeps_lam_and_psi_in_range_inside_its_bounds():
    lower, upper = FlowType.bounds()
    rng = np.random.default_rng(5)
    xi = FlowRow(np.ones(5), np.ones(5), np.linspace(-1.0, 1.0, 5))
    A = np.stack([ISOTROPIC, ALIGNED])[:, None]
    for vector in rng.uniform(lower, upper, size=(200, len(lower))):
        for r_g in (-0.475, 0.634):
            lam, psi = FlowType().with_vector(vector)(r_g, A, xi)
            assert np.all(np.abs(lam) < 1.0) and np.all(psi > 0.0)
    assert FlowType(lam_b=1.0, lam_f=1.0, psi_f=0.9).eq320_violation([0.634, -0.475]) == 0.0
    assert FlowType(lam_f=-5.0).eq320_violation([0.634]) > 0.0  # sign flips at xi = 1


def test_flow_type_changes_the_solution_where_the_flow_is_not_shear():
    scene = orientflow.kinematic_hopper(ny=25)
    base = orientflow.solve(scene, FlowType(), exact_gradient=True).A
    flowing = orientflow.solve(scene, FlowType(lam_f=1.0), exact_gradient=True).A
    assert np.abs(flowing - base).max() > 1e-3


def test_spline_curves_pass_through_the_knots_and_do_not_overshoot():
    knots = dict(lam0=0.5, lam1=0.6, lam2=2.0, lam3=2.1, psi0=0.3, psi1=0.2, psi2=0.2,
                 psi3=0.1)
    zeta = np.linspace(0.0, 1.0, 301)
    for shape in ("monotone", "free"):
        law = Spline(shape=shape, **knots)
        f, g = law.curves(np.array([0.0, 1 / 3, 2 / 3, 1.0]))
        np.testing.assert_allclose(f, [0.5, 0.6, 2.0, 2.1], atol=1e-12)
        np.testing.assert_allclose(g, [0.3, 0.2, 0.2, 0.1], atol=1e-12)
    f, g = Spline(shape="monotone", **knots).curves(zeta)
    assert np.all(np.diff(f) >= 0) and np.all(np.diff(g) <= 1e-15)
    f_free, _ = Spline(shape="free", **knots).curves(zeta)
    assert f_free.max() > 2.1 or f_free.min() < 0.5  # a natural cubic overshoots here
    lam, psi = Spline(**knots)(-0.475, np.stack([ISOTROPIC, ALIGNED]))
    np.testing.assert_allclose(lam, [-0.475 * 0.5, -0.475 * 2.1])
    np.testing.assert_allclose(psi, [0.3, 0.1])


def test_spline_penalty_and_options():
    law = Spline(smoothness=2.0, lam0=1.0, lam1=2.0, lam2=2.0, lam3=1.0, psi0=0.1, psi1=0.1,
                 psi2=0.4, psi3=0.4)
    # second differences: lam (-1, -1), psi (0.3, -0.3)
    assert law.penalty() == pytest.approx(2.0 * (1 + 1 + 0.09 + 0.09))
    moved = law.with_vector(law.vector())
    assert (moved.smoothness, moved.shape, moved.penalty()) == (2.0, "monotone", law.penalty())
    with pytest.raises(ConfigError, match="shape must be"):
        Spline(shape="wiggly")
    with pytest.raises(ConfigError, match="outside its bounds"):
        Spline(psi0=-0.1)


def test_the_penalty_is_added_to_the_fit_objective():
    scene = orientflow.load_scene("rice_10mm")
    values = []
    for smoothness in (0.0, 5.0):
        law = Spline(smoothness=smoothness, lam1=2.0)
        with FitObjective([scene], law, ["lam1"], objective="err", reduce="mean",
                          solve_options=[{"exact_gradient": False}], constraints="none",
                          constraint_weight=1.0, failure_penalty=None, num_workers=1,
                          progress_interval_s=None) as objective:
            values.append(objective(np.array([2.0])))
    assert values[1] - values[0] == pytest.approx(Spline(smoothness=5.0, lam1=2.0).penalty(),
                                                  rel=1e-9)


@pytest.mark.parametrize("law, free", [(FlowType(), ["lam_f", "psi_f"]),
                                       (Spline(), ["lam0", "lam3"])])
@pytest.mark.slow
def test_short_fit_on_a_packaged_scene_improves_on_the_start(law, free):
    scene = orientflow.load_scene("rice_10mm")
    result = fit([scene], law, NelderMead(budget=12), free=free, progress_interval_s=None)
    start = result.history["objective"][0]
    assert result.best_value < start


def test_the_run_reports_a_flow_law_range_from_the_solve_kinematics():
    from orientflow.experiment.run import law_range

    scene = orientflow.kinematic_hopper(ny=25)
    law = FlowType(psi_f=0.5)
    solution = orientflow.solve(scene, law, exact_gradient=True)
    extremes = law_range(law, scene, solution, {"exact_gradient": True})
    # psi = 0.85 exp(-4 r_g^2) (1 + 0.5 xi) spans the flow types of the hopper's nodes
    base = 0.85 * np.exp(-4 * scene.r_g**2)
    assert base * 0.5 <= extremes["psi_min"] < extremes["psi_max"] <= base * 1.5
