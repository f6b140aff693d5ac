"""Homogeneous flows against exact solutions and against fiberoripy."""

import numpy as np
import pytest
from fiberoripy.closures import quadratic_closure
from fiberoripy.orientation import folgar_tucker_ode
from scipy.integrate import solve_ivp

from orientflow import (
    LinearZeta,
    Nadler,
    homogeneous,
    homogeneous_linearised,
    homogeneous_steady_state,
    rate,
)
from orientflow.tensors import skew, sym

RICE, LENTIL = 0.634, -0.475


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("r_g", [RICE, LENTIL])
def test_homogeneous_matches_the_exact_linearised_solution(seed, r_g, random_A):
    rng = np.random.default_rng(seed)
    L = rng.normal(size=(3, 3))
    L -= np.trace(L) / 3 * np.eye(3)
    A0 = random_A(rng)
    law = Nadler()
    lam, psi = law(r_g, A0)
    t = np.linspace(0.0, 4.0, 9)
    A = homogeneous(A0, L, law, r_g, t)
    exact = homogeneous_linearised(A0, L, lam, psi, t)
    assert A.shape == (9, 3, 3)
    np.testing.assert_allclose(A[0], A0, atol=1e-15)
    assert np.abs(A - exact).max() < 1e-8
    # The flow does something: A moves by O(0.1) or more over the interval.
    assert np.abs(A[-1] - A0).max() > 0.05


def test_linearised_solution_solves_eq_2_12(random_A):
    rng = np.random.default_rng(11)
    L = rng.normal(size=(3, 3))
    A0 = random_A(rng, (2,))
    lam, psi, t0, dt = 0.7, 0.4, 0.8, 1e-5
    A = homogeneous_linearised(A0, L, lam, psi, [t0 - dt, t0, t0 + dt])
    central = (A[2] - A[0]) / (2 * dt)
    np.testing.assert_allclose(central, rate(A[1], L, lam, psi), atol=1e-8)


def test_batched_initial_states_are_integrated_independently(random_A):
    rng = np.random.default_rng(5)
    A0 = random_A(rng, (3,))
    L = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    t = [0.0, 1.0, 2.5]
    batch = homogeneous(A0, L, LinearZeta(), RICE, t)
    for k in range(3):
        np.testing.assert_allclose(batch[:, k], homogeneous(A0[k], L, LinearZeta(), RICE, t),
                                   atol=1e-10)
    assert np.abs(np.trace(batch, axis1=-2, axis2=-1) - 1).max() < 1e-10


def _fiberoripy(A0, L, xi, Ci, t):
    D, W = sym(L), skew(L)

    def rhs(_t, a):
        a = a.reshape(3, 3)
        return folgar_tucker_ode(a, quadratic_closure(a), D, W, xi, Ci).ravel()

    result = solve_ivp(rhs, (0.0, t[-1]), A0.ravel(), method="DOP853", t_eval=t,
                       rtol=1e-12, atol=1e-14)
    return result.y.T.reshape(len(t), 3, 3)


SHEAR = np.array([[0.0, 2.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])  # du/dy = 2 /s
PLANAR_EXTENSION = np.diag([1.5, -1.5, 0.0])


@pytest.mark.parametrize("L", [SHEAR, PLANAR_EXTENSION], ids=["shear", "planar_extension"])
@pytest.mark.parametrize("r_g", [RICE, LENTIL])
def test_homogeneous_matches_fiberoripy_folgar_tucker_with_quadratic_closure(L, r_g, random_A):
    A0 = random_A(np.random.default_rng(7))
    law = Nadler()
    lam, psi = law(r_g, A0)
    t = np.linspace(0.0, 5.0, 11)
    ours = homogeneous(A0, L, law, r_g, t)
    theirs = _fiberoripy(A0, L, xi=float(lam), Ci=float(psi) / (6 * np.sqrt(2)), t=t)
    assert np.abs(ours - theirs).max() < 1e-9
    assert np.abs(ours[-1] - A0).max() > 0.05


def test_jeffery_orbit_returns_after_its_period(fixed_law):
    r_e, gamma_dot = 3.0, 2.0
    lam = (r_e**2 - 1) / (r_e**2 + 1)
    period = np.pi * (r_e + 1 / r_e) / gamma_dot
    L = np.zeros((3, 3))
    L[0, 1] = gamma_dot
    law = fixed_law(lam=lam, psi=0.0)
    t = np.array([0.0, 0.25, 0.5, 1.0, 2.0]) * period
    in_plane = np.array([np.cos(0.3), np.sin(0.3), 0.0])
    A = homogeneous(np.outer(in_plane, in_plane), L, law, 0.0, t)
    assert np.abs(A[3] - A[0]).max() < 1e-9
    # ... and not before: a quarter and half period on, the grain points elsewhere.
    assert np.abs(A[1] - A[0]).max() > 0.1 and np.abs(A[2] - A[0]).max() > 0.1
    # A single grain stays a single grain (rank one: eigenvalues 0, 0, 1).
    assert np.allclose(np.linalg.eigvalsh(A[1]), [0, 0, 1], atol=1e-9)
    # Out of the shear plane, p returns as (-p1, -p2, p3) after one period: the in-plane
    # block and A33 are back, A13 and A23 have flipped sign and need a second period.
    tilted = np.array([np.cos(0.3) * 0.8, np.sin(0.3) * 0.8, 0.6])
    A = homogeneous(np.outer(tilted, tilted), L, law, 0.0, t)
    planar = np.ix_([0, 1], [0, 1])
    assert np.abs(A[3][planar] - A[0][planar]).max() < 1e-9
    assert np.isclose(A[3][2, 2], A[0][2, 2], atol=1e-9)
    assert np.allclose(A[3][0:2, 2], -A[0][0:2, 2], atol=1e-9)
    assert np.abs(A[4] - A[0]).max() < 1e-9


@pytest.mark.parametrize("L", [SHEAR, PLANAR_EXTENSION], ids=["shear", "planar_extension"])
def test_steady_state_is_the_long_time_limit_and_a_fixed_point(L, random_A):
    lam, psi = Nadler()(RICE, np.eye(3) / 3)
    steady = homogeneous_steady_state(L, lam, psi)
    assert np.abs(rate(steady, L, lam, psi)).max() < 1e-12
    assert np.isclose(np.trace(steady), 1.0)
    eigenvalues = np.linalg.eigvalsh(steady)
    assert eigenvalues.min() > 0 and eigenvalues.max() < 1
    late = homogeneous_linearised(random_A(np.random.default_rng(2)), L, lam, psi, [200.0])
    np.testing.assert_allclose(late[0], steady, atol=1e-10)


def test_jeffery_orbits_have_no_steady_state():
    with pytest.raises(ValueError, match="no steady orientation"):
        homogeneous_steady_state(SHEAR, 0.8, 0.0)


def test_bad_inputs_are_named():
    with pytest.raises(ValueError, match="L must be"):
        homogeneous(np.eye(3) / 3, np.zeros((2, 2)), Nadler(), RICE, [1.0])
    with pytest.raises(ValueError, match="t must be"):
        homogeneous(np.eye(3) / 3, SHEAR, Nadler(), RICE, [1.0, 0.5])
