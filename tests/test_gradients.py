"""Noisy velocity fields: the noise model, the noise level, estimators, stagnation by noise."""

from __future__ import annotations

import numpy as np
import pytest

import orientflow as of
from orientflow.derivatives import derivative
from orientflow.errors import ConfigError
from orientflow.gradients import (
    GRADIENT_ESTIMATORS,
    Auto,
    FiniteDifference,
    Gaussian,
    SavitzkyGolay,
    SmoothingSpline,
    add_velocity_noise,
    divergence_free_projection,
    make_estimator,
    max_speed,
    piv_noise,
)
from orientflow.kinematics import Kinematics, kinematics_of


@pytest.fixture(scope="module")
def hopper():
    return of.kinematic_hopper()


def test_piv_noise_has_the_documented_statistics_and_is_reproducible(hopper):
    scale = max_speed(hopper.u, hopper.v)
    u, v = piv_noise(hopper.u, hopper.v, absolute=0.01, seed=3)
    assert np.std(u - hopper.u) == pytest.approx(0.01 * scale, rel=0.03)
    assert np.std(v - hopper.v) == pytest.approx(0.01 * scale, rel=0.03)
    assert abs(np.corrcoef((u - hopper.u).ravel(), (v - hopper.v).ravel())[0, 1]) < 0.05
    np.testing.assert_array_equal(u, piv_noise(hopper.u, hopper.v, absolute=0.01, seed=3)[0])
    # Multiplicative noise is relative: none where the clean field is zero.
    u_m, v_m = piv_noise(hopper.u, hopper.v, absolute=0.0, multiplicative=0.05, seed=3)
    moving = hopper.v > 1e-3 * hopper.v.max()
    assert np.std(v_m[moving] / hopper.v[moving] - 1.0) == pytest.approx(0.05, rel=0.05)
    with pytest.raises(ValueError, match="non-negative"):
        piv_noise(hopper.u, hopper.v, absolute=-0.1)


def test_noisy_scene_records_its_noise_and_drops_the_exact_gradient(hopper):
    noisy = add_velocity_noise(hopper, absolute=0.005, seed=2)
    record = noisy.provenance["velocity_noise"]
    assert record["absolute_fraction"] == 0.005 and record["seed"] == 2
    assert noisy.grad_exact is None and hopper.grad_exact is not None
    assert (noisy.v < 0).sum() > 100  # noise-level negative v in the slow corners: accepted
    from orientflow.reference import ReferenceError, reference_solution

    with pytest.raises(ReferenceError, match="modified"):
        reference_solution(noisy, of.Nadler(), cache_dir=False)


@pytest.mark.parametrize("level", [0.0025, 0.005, 0.01, 0.02, 0.05])
def test_noise_level_is_recovered_from_the_field(hopper, level):
    noisy = add_velocity_noise(hopper, absolute=level, seed=4)
    relative = noisy.velocity_noise / max_speed(hopper.u, hopper.v)
    assert relative == pytest.approx(level, rel=0.08)


def test_a_clean_field_has_no_noise_and_auto_leaves_it_alone(hopper):
    assert hopper.velocity_noise / max_speed(hopper.u, hopper.v) < 1e-6
    auto = kinematics_of(hopper, gradient="auto")
    plain = kinematics_of(hopper, gradient="finite_difference")
    assert auto.settings["chosen"] == "finite_difference"
    np.testing.assert_array_equal(auto.L, plain.L)
    np.testing.assert_array_equal(auto.v, hopper.v)


def test_auto_smooths_more_the_noisier_the_field(hopper):
    sigmas = [kinematics_of(add_velocity_noise(hopper, absolute=a, seed=1)).settings
              for a in (0.0025, 0.01, 0.05)]
    assert all(s["chosen"] == "gaussian" for s in sigmas)
    widths = [s["sigma_nodes"] for s in sigmas]
    assert 2.0 < widths[0] < widths[1] < widths[2] <= 6.0


@pytest.mark.parametrize("estimator", [Gaussian(2.0), SavitzkyGolay(13, 3), SmoothingSpline(),
                                       Auto()])
def test_every_smoother_brings_the_noisy_gradient_closer_to_the_exact_one(hopper, estimator):
    noisy = add_velocity_noise(hopper, absolute=0.01, seed=5)
    inner = (slice(4, -4), slice(4, -4))
    exact = hopper.grad_exact[inner][..., :2, :2]
    raw = np.abs(kinematics_of(noisy, gradient="finite_difference").L[inner][..., :2, :2] - exact)
    smooth = np.abs(kinematics_of(noisy, gradient=estimator).L[inner][..., :2, :2] - exact)
    assert np.median(smooth) < 0.5 * np.median(raw)


def test_smoothers_keep_polynomials_of_their_degree():
    x, y = np.arange(20) * 1.5, np.arange(15) * 1.5
    f = 2.0 + 0.3 * x[None, :] - 0.2 * y[:, None] + 0.01 * x[None, :] * y[:, None]
    np.testing.assert_allclose(Gaussian(2.0).apply(f, {"sigma_nodes": 2.0}), f, atol=1e-9)
    cubic = f + 1e-3 * x[None, :] ** 3
    np.testing.assert_allclose(SavitzkyGolay(7, 3).apply(cubic, {"window": 7, "order": 3}),
                               cubic, atol=1e-9)


def test_divergence_free_projection_zeroes_the_discrete_divergence(hopper):
    noisy = add_velocity_noise(hopper, absolute=0.01, seed=6)
    u, v = divergence_free_projection(noisy.u, noisy.v, noisy.dx, noisy.dy)
    divergence = derivative(u, noisy.dx, axis=1) + derivative(v, noisy.dy, axis=0)
    before = derivative(noisy.u, noisy.dx, axis=1) + derivative(noisy.v, noisy.dy, axis=0)
    assert np.abs(divergence).max() < 1e-6 * np.abs(before).max()
    # The analytic field is incompressible, so the projection moves the noisy field towards it.
    assert np.linalg.norm(v - hopper.v) < np.linalg.norm(noisy.v - hopper.v)
    k = kinematics_of(noisy, gradient=Auto(divergence_free=True))
    assert k.settings["divergence_free"] == "yes"
    np.testing.assert_allclose(k.L[..., 0, 0] + k.L[..., 1, 1], 0.0, atol=1e-8)


def test_estimators_by_name_and_their_errors():
    assert set(GRADIENT_ESTIMATORS) == {"auto", "finite_difference", "gaussian",
                                        "savitzky_golay", "smoothing_spline"}
    assert isinstance(make_estimator(None), FiniteDifference)
    with pytest.raises(ValueError, match="unknown gradient estimator 'sobel'"):
        make_estimator("sobel")
    with pytest.raises(ValueError, match="odd integer"):
        SavitzkyGolay(window=8)
    with pytest.raises(ValueError, match="sigma_nodes"):
        Gaussian(-1.0)


def test_a_solve_handed_its_kinematics_computes_none(hopper, monkeypatch):
    noisy = add_velocity_noise(hopper, absolute=0.005, seed=7)
    calls = []
    original = Kinematics.from_velocity.__func__

    def counting(cls, *args, **kwargs):
        calls.append(args)
        return original(cls, *args, **kwargs)

    monkeypatch.setattr(Kinematics, "from_velocity", classmethod(counting))
    kinematics = kinematics_of(noisy)
    first = of.solve(noisy, of.Nadler(), "implicit_linear", on_failure="mask")
    assert len(calls) == 2  # the scene caches nothing: the solve computed them again
    for _ in range(2):
        again = of.solve(noisy, of.Nadler(), "implicit_linear", on_failure="mask",
                         kinematics=kinematics)
        np.testing.assert_array_equal(again.A, first.A)
    assert len(calls) == 2
    of.solve(noisy, of.Nadler(), "implicit_linear", on_failure="mask", gradient=Gaussian(1.0))
    assert len(calls) == 3
    with pytest.raises(ConfigError, match="solve.kinematics are of a"):
        of.solve(noisy, of.Nadler(), kinematics=kinematics.top_rows(5))


def test_fitting_scene_carries_the_full_scenes_smoothed_field(hopper):
    from orientflow.fitting.window import fitting_scene

    noisy = add_velocity_noise(hopper, absolute=0.01, seed=8)
    options = of.SolveOptions(gradient="auto", v_min=1e-3, on_failure="mask")
    cut, cut_options = fitting_scene(noisy, options)
    full = kinematics_of(noisy, gradient="auto")
    rows = cut.shape[0]
    assert rows < noisy.shape[0]
    cut_kinematics = cut_options.kinematics
    np.testing.assert_array_equal(cut_kinematics.v, full.v[:rows])
    np.testing.assert_array_equal(cut_kinematics.L, full.L[:rows])
    assert cut_kinematics.noise_level == noisy.velocity_noise
    law = of.Nadler()
    whole = of.solve(noisy, law, "implicit_linear", options)
    part = of.solve(cut, law, "implicit_linear", cut_options)
    np.testing.assert_allclose(part.A, whole.A[:rows], atol=1e-12)
    np.testing.assert_array_equal(part.valid, whole.valid[:rows])


def test_nodes_slower_than_the_noise_are_stagnant_and_not_scored(hopper):
    noisy = add_velocity_noise(hopper, absolute=0.01, seed=9)
    solution = of.solve(noisy, of.Nadler(), "implicit_linear", on_failure="mask")
    d = solution.diagnostics
    smoothed_v = kinematics_of(noisy).v
    assert d.stagnant_threshold_mm_s == pytest.approx(noisy.velocity_noise)
    np.testing.assert_array_equal(solution.stagnant, smoothed_v <= d.stagnant_threshold_mm_s)
    assert d.n_stagnant_below_noise > 0
    assert not (solution.valid & solution.stagnant).any()
    # Held: a stagnant node keeps the value of the node above it.
    rows, cols = np.nonzero(solution.stagnant[1:])
    np.testing.assert_array_equal(solution.A[rows + 1, cols], solution.A[rows, cols])
    scalars = d.scalars()
    assert scalars["gradient_method"] == "auto" and scalars["gradient_chosen"] == "gaussian"
    assert scalars["velocity_noise_fraction"] == pytest.approx(0.01, rel=0.08)
    off = of.solve(noisy, of.Nadler(), "implicit_linear", on_failure="mask", stagnant_noise=0.0)
    assert off.diagnostics.n_stagnant < d.n_stagnant


def test_noise_level_negative_v_loads_but_upward_flow_above_the_noise_is_refused(hopper):
    noisy = add_velocity_noise(hopper, absolute=0.02, seed=10)
    assert noisy.v.min() < -0.04 * noisy.v.max()  # beyond the old 1 % tolerance: accepted
    v = noisy.v.copy()
    v[60:70, 2:10] = -0.2 * hopper.v.max()  # a coherent upward jet, 10 sigma of the noise
    with pytest.raises(of.SceneError, match=r"v has 80 nodes of upward flow \(v below -"
                                            r"[0-9.]+ mm/s, the larger of 0.01 max\(v\) and 5 "
                                            r"times the estimated noise level"):
        of.Scene(x=noisy.x, y=noisy.y, u=noisy.u, v=v, r_g=noisy.r_g,
                 A_inlet=noisy.A_inlet, name="upward")
