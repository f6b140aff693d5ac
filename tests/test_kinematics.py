"""Kinematics: exact stencils, second-order convergence, and who computes them (a scene
caches none; a fit computes each scene's once and hands them to every solve)."""

import pickle

import numpy as np
import pytest

from orientflow import kinematic_hopper, solve
from orientflow.derivatives import BACKWARD, FORWARD, derivative, derivative_matrix
from orientflow.errors import ConfigError
from orientflow.fitting.driver import fit
from orientflow.kinematics import Kinematics, kinematics_of
from orientflow.laws import LinearZeta
from orientflow.optimizers import NelderMead
from orientflow.projections import project_2d, traceless_form
from orientflow.schemes.options import SolveOptions


def test_edge_stencils_are_exact_on_quadratics():
    x = 0.7 + 1.3 * np.arange(6)
    f = 2.0 - 3.0 * x + 0.45 * x**2
    np.testing.assert_allclose(derivative(f, 1.3), -3.0 + 0.9 * x, rtol=0, atol=1e-12)
    # Each one-sided weight set differentiates 1, x and x^2 exactly at its end node.
    for weights, nodes in ((FORWARD, np.array([0.0, 1.0, 2.0])),
                           (BACKWARD, np.array([-2.0, -1.0, 0.0]))):
        assert np.allclose([weights @ nodes**k for k in range(3)], [0.0, 1.0, 0.0])


def test_printed_erratum_of_eq_3_11_would_fail_on_a_quadratic():
    # Thesis eq. 3.11 as printed: (-3 f_j - 4 f_{j+1} + f_{j+2}) / (2 dx).
    printed = np.array([-1.5, -2.0, 0.5])
    f = np.array([1.0, 3.0, 7.0])  # 1 + x + x^2 at x = 0, 1, 2: f'(0) = 1
    assert printed @ f == pytest.approx(-4.0)
    assert FORWARD @ f == pytest.approx(1.0)


def test_derivative_uses_the_spacing_of_the_axis_differentiated():
    dx, dy = 0.5, 2.0
    x, y = np.arange(7) * dx, np.arange(5) * dy
    u = (x[None, :] ** 2) * (1 + y[:, None]) + y[:, None] ** 2
    L = Kinematics.from_velocity(u, np.zeros_like(u), dx, dy).L
    np.testing.assert_allclose(L[..., 0, 0], 2 * x[None, :] * (1 + y[:, None]), atol=1e-12)
    np.testing.assert_allclose(L[..., 0, 1], x[None, :] ** 2 + 2 * y[:, None], atol=1e-12)


def test_derivative_matrix_is_the_derivative():
    f = np.random.default_rng(0).normal(size=(9, 3))
    np.testing.assert_allclose(derivative_matrix(9, 0.3) @ f, derivative(f, 0.3, axis=0),
                               atol=1e-13)


def test_hopper_kinematics_converge_at_second_order_to_the_exact_gradient():
    # The same physical window (40 mm wide, 24 mm tall, 16 mm above the outlet) refined.
    errors = []
    for h in (2.0, 1.0, 0.5):
        scene = kinematic_hopper(width=40.0, outlet_width=8.0, nx=int(40 / h) + 1,
                                 ny=int(24 / h) + 1, spacing=h, height_above_outlet=16.0)
        difference = kinematics_of(scene).L - kinematics_of(scene, exact=True).L
        errors.append(np.abs(difference).max())
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    print(f"velocity-gradient errors {errors}, orders {orders}")
    assert errors[-1] < 2e-3
    assert np.all((orders > 1.8) & (orders < 2.3))


def test_a_scene_holds_no_kinematics_they_are_computed_from_it():
    scene = kinematic_hopper(nx=20, ny=30)
    assert not hasattr(scene, "kinematics") and not hasattr(scene, "_kinematics")
    estimated = kinematics_of(scene)
    assert estimated is not kinematics_of(scene)  # computed each time, never cached
    np.testing.assert_array_equal(estimated.L, kinematics_of(scene).L)
    assert kinematics_of(scene, exact=True).L is scene.grad_exact
    assert not np.shares_memory(estimated.L, scene.grad_exact)
    cut = estimated.top_rows(7)
    assert cut.L.shape == (7, 20, 3, 3) and np.shares_memory(cut.L, estimated.L)
    assert cut.noise_level == estimated.noise_level and cut.settings == estimated.settings


def _counting_from_velocity(monkeypatch) -> list[int]:
    calls: list[int] = []
    original = Kinematics.from_velocity.__func__  # type: ignore[attr-defined]

    def counting(cls, *args, **kwargs):
        calls.append(1)
        return original(cls, *args, **kwargs)

    monkeypatch.setattr(Kinematics, "from_velocity", classmethod(counting))
    return calls


def test_a_fit_computes_each_scenes_kinematics_once_for_all_its_evaluations(monkeypatch):
    """The fit hands every solve its scene's kinematics (SolveOptions.kinematics, made once
    by fitting_scene): however many evaluations the optimizer makes, one estimate per scene,
    for a cut scene (window above the bottom rows) and a whole one alike."""
    truth = LinearZeta(lam_a=0.6, lam_b=1.2, psi_a=-0.5, psi_b=-1.0, psi_c=1.1)
    scenes = []
    for name, window in (("cut", (0, 9, 2, 10)), ("whole", None)):
        scene = kinematic_hopper(nx=12, ny=14, spacing=3.0, height_above_outlet=10.0,
                                 name=name)
        scene.measurement = traceless_form(project_2d(solve(scene, truth).A))
        scene.window = window
        scenes.append(scene)
    calls = _counting_from_velocity(monkeypatch)
    result = fit(scenes, LinearZeta(), NelderMead(budget=8), inlet_fraction="fixed",
                 progress_interval_s=None, uncertainty=False)
    assert result.n_evaluations >= 8
    assert len(calls) == len(scenes)


def test_solve_options_take_kinematics_and_refuse_anything_else():
    scene = kinematic_hopper(nx=12, ny=14)
    given = SolveOptions(kinematics=kinematics_of(scene))
    assert given == SolveOptions()  # arrays are left out of comparisons (and the hash)
    hash(given)
    # A fit's worker processes get them pickled with the options.
    carried = pickle.loads(pickle.dumps(given)).kinematics
    np.testing.assert_array_equal(carried.L, given.kinematics.L)
    assert carried.settings == given.kinematics.settings
    with pytest.raises(ConfigError, match="solve.kinematics must be a Kinematics"):
        SolveOptions(kinematics="smoothed")
    with pytest.raises(ConfigError, match="'kinematic' is not a solve option"):
        SolveOptions.of(None, kinematic=given.kinematics)
