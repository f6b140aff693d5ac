"""The semi-Lagrangian scheme is realisable by construction: its pieces, and whole marches
through random noisy velocity fields at any Courant number (hypothesis)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
from conftest import FixedLaw, random_orientation
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import orientflow as of
from orientflow.homogeneous import homogeneous
from orientflow.schemes import kernels
from orientflow.schemes.semi_lagrangian import (
    departure_points,
    exponential,
    general_operator,
    interpolate_limited,
    midpoint_guess,
    planar_operator,
    planar_psd_fraction,
    react,
)
from orientflow.schemes.spaces import GeneralSpace, PlanarSpace

PLANAR, GENERAL = PlanarSpace(), GeneralSpace()
SETTINGS = settings(max_examples=40, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])
# Realisable to round-off: the tolerance of the driver's test is 1e-8, this is far below it.
ROUND_OFF = 1e-12


def _planar_states(rng: np.random.Generator, n: int, aligned: float = 0.0) -> np.ndarray:
    """Component-major planar states ``(4, n)``; ``aligned`` of them rank one (zeta = 1)."""
    A = random_orientation(rng, (n,))
    A[..., 0:2, 2] = A[..., 2, 0:2] = 0.0
    A /= np.trace(A, axis1=-2, axis2=-1)[:, None, None]
    rank_one = rng.random(n) < aligned
    angle = rng.uniform(0, np.pi, n)
    p = np.stack([np.cos(angle), np.sin(angle), np.zeros(n)], axis=-1)
    A[rank_one] = (p[:, :, None] * p[:, None, :])[rank_one]
    return PLANAR.pack(A).T


def _min_eigenvalue(space, s_component_major: np.ndarray) -> float:
    return float(space.eigenvalue_range(np.ascontiguousarray(s_component_major.T))[0].min())


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 12), aligned=st.floats(0, 1))
def test_limited_interpolation_of_realisable_rows_is_realisable(seed, n, aligned):
    rng = np.random.default_rng(seed)
    s = _planar_states(rng, n, aligned)
    xi = rng.uniform(0, n - 1, n)
    xi[: n // 3] = np.round(xi[: n // 3])  # some exactly at nodes
    values = interpolate_limited(s, xi, planar=True)
    assert _min_eigenvalue(PLANAR, values) >= -ROUND_OFF
    np.testing.assert_allclose(values[0] + values[2] + values[3], 1.0, atol=1e-14)
    general = GENERAL.pack(PLANAR.unpack(s.T)).T
    values_3d = interpolate_limited(general, xi, planar=False)
    assert _min_eigenvalue(GENERAL, values_3d) >= -ROUND_OFF


def test_limiter_is_inactive_on_smooth_fields_and_interpolation_is_cubic():
    x = np.linspace(0.0, 1.0, 12)
    angle = 0.7 * x
    A = np.zeros((12, 3, 3))
    A[:, 0, 0], A[:, 1, 1] = 0.4 + 0.2 * np.cos(2 * angle), 0.4 - 0.2 * np.cos(2 * angle)
    A[:, 0, 1] = A[:, 1, 0] = 0.2 * np.sin(2 * angle)
    A[:, 2, 2] = 0.2
    s = PLANAR.pack(A).T
    cubic = 1.0 + x + x**2 - 2 * x**3  # reproduced exactly by four-point Lagrange stencils
    s[3] = 0.2 * cubic / cubic.max()
    xi = np.array([0.0, 0.3, 2.5, 5.25, 10.9, 11.0])
    values = interpolate_limited(s, xi, planar=True)
    at = xi / 11.0
    expected = 1.0 + at + at**2 - 2 * at**3
    np.testing.assert_allclose(values[3], 0.2 * expected / cubic.max(), rtol=0, atol=1e-14)


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 30))
def test_psd_fraction_is_the_largest_feasible_blend(seed, n):
    rng = np.random.default_rng(seed)
    low = _planar_states(rng, n, aligned=0.3)
    high = low + rng.normal(scale=rng.uniform(0.01, 2.0), size=low.shape)
    high[3] = 1.0 - high[0] - high[2]  # trace 1
    theta = planar_psd_fraction(low, high)
    assert np.all((theta >= 0) & (theta <= 1))
    blend = low + theta * (high - low)
    assert _min_eigenvalue(PLANAR, blend) >= -ROUND_OFF
    # Maximal: where theta < 1, a little more of the cubic value leaves the cone.
    more = low + np.minimum(theta + 1e-6, 1.0) * (high - low)
    smallest = PLANAR.eigenvalue_range(np.ascontiguousarray(more.T))[0]
    limited = theta < 1.0 - 1e-6
    assert np.all(smallest[limited] < 1e-9), (theta[limited], smallest[limited])


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), scale=st.floats(1e-6, 1e3), size=st.sampled_from([4, 6]))
def test_exponential_is_expm_up_to_a_scalar(seed, scale, size):
    rng = np.random.default_rng(seed)
    # One batch mixing tiny and large norms: each matrix takes its own squarings.
    X = rng.normal(size=(3, size, size)) * np.array([scale, 1e-6, 1.0])[:, None, None]
    E = exponential(X)
    assert np.all(np.isfinite(E))
    for k in range(3):
        if np.abs(X[k]).sum(axis=1).max() > 50:  # scipy's expm would overflow
            continue
        exact = scipy.linalg.expm(X[k])
        where = np.unravel_index(np.abs(exact).argmax(), exact.shape)
        np.testing.assert_allclose(E[k] * (exact[where] / E[k][where]), exact, rtol=1e-9,
                                   atol=1e-11 * np.abs(exact).max())


# Step lengths up to 1e2 (|L| t up to a few hundred). Beyond that the propagator, rescaled to
# its largest entry, can underflow a block that decays e^-700 against the dominant one (an
# aligned in-plane state under a strong hoop rate gives tr B = 0, so NaN, which the failure
# policy masks), and rounding grows with the squarings (2.5e-10 at |L| t ~ 1e6): both found
# by this test in CI with the range up to 1e12.
@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 20), aligned=st.floats(0, 1),
       log_t=st.floats(-6, 2), lam=st.floats(-5, 5), psi=st.floats(0, 10))
def test_reaction_step_of_realisable_states_is_realisable(seed, n, aligned, log_t, lam, psi):
    """Any velocity gradient (with hoop rate), any step length up to 1e2 s, any lam and
    psi >= 0: the exact step maps realisable states to realisable ones, planar and general,
    and (planar) the compiled step agrees."""
    rng = np.random.default_rng(seed)
    s = _planar_states(rng, n, aligned)
    t = 10.0**log_t * rng.uniform(0.5, 1.0, n)
    gradient_t = rng.normal(size=(5, n)) * t
    dev_t = np.abs(rng.normal(size=n)) * t
    propagator = np.moveaxis(exponential(planar_operator(gradient_t, lam, psi * dev_t)), 0, -1)
    values = react(s.copy(), propagator, True, True)
    assert _min_eigenvalue(PLANAR, values) >= -ROUND_OFF
    # Before the final clamp the computed step is already realisable to round-off (the
    # exact one is): at most -6e-12 measured over random gradients and step lengths.
    unclamped = react(s.copy(), propagator, True, False)
    assert _min_eigenvalue(PLANAR, unclamped) >= -1e-10
    np.testing.assert_allclose(unclamped, values, rtol=0, atol=1e-10)
    np.testing.assert_allclose(values[0] + values[2] + values[3], 1.0, atol=1e-13)
    if kernels.enabled():
        from orientflow.schemes.kernels.semi_lagrangian import react as compiled_react

        work = np.empty((6, 4, 4))
        ours = np.array([compiled_react(*s[:, k], lam, psi, *gradient_t[:, k], dev_t[k], work)
                         for k in range(n)]).T
        assert _min_eigenvalue(PLANAR, ours) >= -ROUND_OFF
    L = rng.normal(size=(n, 3, 3)) * t[:, None, None]
    D = 0.5 * (L + np.swapaxes(L, -1, -2))
    general = GENERAL.pack(PLANAR.unpack(s.T)).T
    propagator = np.moveaxis(exponential(general_operator(L - D + lam * D, psi * dev_t)), 0,
                             -1)
    values_3d = react(general, propagator, False, True)
    assert _min_eigenvalue(GENERAL, values_3d) >= -ROUND_OFF


def test_departure_points_follow_uniform_and_sheared_flow():
    nx, h, dx = 9, 1.0, 1.0
    uniform = np.full(nx, 0.5)
    foot = departure_points(uniform, uniform, midpoint_guess(uniform, h / dx), h / dx)
    np.testing.assert_allclose(foot[1:], np.arange(1, nx) - 0.5)
    assert foot[0] == 0.0  # clamped to the row
    # u/v linear in x: dx/dy = a x has foot x e^{-a h}; the midpoint rule is second order.
    a = 0.2
    x = np.arange(nx, dtype=float)
    u_v = a * x
    foot = departure_points(u_v, u_v, midpoint_guess(u_v, h / dx), h / dx)
    np.testing.assert_allclose(foot, x * np.exp(-a * h), rtol=0, atol=2e-3 * x.max())


def test_linear_flow_matches_the_exact_solution_along_characteristics(random_A):
    """A linear velocity field (constant gradient L) and a uniform inlet: every node holds
    the homogeneous-flow solution for the time its grain took from the inlet.  The march
    converges to it at second order in y (Strang splitting of two exact parts)."""
    L = np.array([[0.05, 0.1, 0.0], [-0.02, -0.05, 0.0], [0.0, 0.0, 0.0]])
    nx, ny = 41, 21
    x, y = np.arange(nx) * 1.0, np.linspace(0.0, 20.0, ny)

    def velocity(px, py):
        return 0.05 * (px - 20.0) + 0.1 * py, 3.5 - 0.02 * (px - 20.0) - 0.05 * py

    u, v = velocity(*np.meshgrid(x, y))
    A0 = random_A(np.random.default_rng(3))
    A0[0:2, 2] = A0[2, 0:2] = 0.0
    A0 /= np.trace(A0)
    scene = of.Scene(x=x, y=y, u=u, v=v, r_g=0.5, A_inlet=np.broadcast_to(A0, (nx, 3, 3)),
                     name="linear_flow", grad_exact=np.broadcast_to(L, (ny, nx, 3, 3)))
    law = FixedLaw(lam=0.7, psi=0.4)
    column = 30
    # Travel time from the inlet row to (x[column], y[-1]), backwards along the streamline.
    back = scipy.integrate.solve_ivp(lambda t, p: -np.array(velocity(*p)), (0.0, 100.0),
                                     [x[column], y[-1]], events=lambda t, p: p[1],
                                     rtol=1e-12, atol=1e-12)
    exact = homogeneous(A0, L, law, 0.5, np.array([0.0, back.t_events[0][0]]))[-1]
    errors = np.array([np.abs(of.solve(scene, law, substeps=k, exact_gradient=True)
                              .A[-1, column] - exact).max() for k in (1, 2, 4)])
    assert errors[0] < 1e-3
    assert np.log2(errors[1] / errors[2]) > 1.7, errors


def _noisy_scene(seed: int, nx: int, ny: int, noise: float, courant: float,
                 planar: bool) -> of.Scene:
    """A random velocity field with additive noise of ``noise`` times max v on u and v
    (v clipped at -1 % of max v, as scenes accept), lateral velocity scaled to reach
    Courant number ``courant``, and a random realisable inlet."""
    rng = np.random.default_rng(seed)
    spacing = 1.5
    x, y = np.arange(nx) * spacing, np.arange(ny) * spacing
    X = (x - x.mean()) / (np.ptp(x) / 2)
    v = 1.0 + 3.0 * np.exp(-4 * X**2)[None, :] * (1 + 0.3 * y[:, None] / y.max())
    u = -courant * np.sin(np.pi * X)[None, :] * v
    u = u + noise * v.max() * rng.standard_normal(u.shape) * max(courant, 1.0)
    v = v + noise * v.max() * rng.standard_normal(v.shape)
    v = np.maximum(v, -0.01 * v.max() + 1e-12)
    A = random_orientation(rng, (nx,))
    if planar:
        A[..., 0:2, 2] = A[..., 2, 0:2] = 0.0
        A /= np.trace(A, axis1=-2, axis2=-1)[:, None, None]
    return of.Scene(x=x, y=y, u=u, v=v, r_g=float(rng.uniform(-0.9, 0.9)), A_inlet=A,
                    name=f"noisy{seed}")


LAWS = st.one_of(
    st.builds(lambda lam, psi: FixedLaw(lam=lam, psi=psi), st.floats(-1, 1), st.floats(0, 10)),
    st.just(of.Nadler()),
    st.builds(lambda a, b, pa, pb, pc: of.LinearZeta(lam_a=a, lam_b=b, psi_a=pa, psi_b=pb,
                                                     psi_c=pc),
              st.floats(-5, 5), st.floats(-5, 5), st.floats(0, 5), st.floats(0, 5),
              st.floats(0, 5)),
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), nx=st.integers(4, 14), ny=st.integers(3, 12),
       noise=st.sampled_from([0.0, 0.005, 0.02, 0.05, 0.2]),
       courant=st.sampled_from([0.0, 0.5, 3.0, 30.0]), planar=st.booleans(),
       substeps=st.sampled_from([1, 2]), law=LAWS)
def test_semi_lagrangian_is_realisable_on_any_noisy_field(seed, nx, ny, noise, courant,
                                                          planar, substeps, law):
    scene = _noisy_scene(seed, nx, ny, noise, courant, planar)
    # Raw velocities (no smoothing, no below-noise stagnation): the hardest input.
    solution = of.solve(scene, law, "semi_lagrangian", substeps=substeps, on_failure="raise",
                        gradient=None, stagnant_noise=0.0)
    d = solution.diagnostics
    assert d.space == ("planar" if planar else "general")
    assert np.isfinite(solution.A).all()
    assert d.non_realisable_nodes == 0 and d.diverged_nodes == 0 and d.failed_rows == []
    # Every node, valid or not, to round-off (held nodes hold realisable values).
    check = of.check_realisable(solution.A, tol=ROUND_OFF)
    assert check.ok, str(check)


@pytest.mark.parametrize("planar", [True, False])
def test_large_courant_numbers_need_no_limit(planar):
    scene = _noisy_scene(7, 12, 10, 0.05, 200.0, planar)
    solution = of.solve(scene, of.Nadler(), "semi_lagrangian", gradient=None,
                        stagnant_noise=0.0)
    assert solution.diagnostics.max_courant > 100
    assert of.check_realisable(solution.A, tol=ROUND_OFF).ok
