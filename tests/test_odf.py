"""The closure-free orientation distribution (orientflow.odf, homogeneous.odf_solution)."""

import numpy as np
import pytest

from orientflow.closures import closure_rate, linear
from orientflow.homogeneous import homogeneous, initial_distribution, odf_solution
from orientflow.odf import SphericalHarmonics, bingham_density, jeffery_ensemble
from orientflow.tensors import ISOTROPIC, deviatoric_norm, skew, sym

SHEAR = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])  # du/dy = 1 /s
EXTENSION = np.diag([0.5, -0.5, 0.0])  # the same |D'| = 0.707 /s as SHEAR
TIMES = [0.5, 2.0, 6.0]


def test_jeffery_ensemble_is_exact_for_a_uniaxial_stretch():
    # L = diag(1, 0, 0), lam = 1: B = diag(b, 1, 1), b = e^t, and with x = p0_1 uniform on
    # [-1, 1], A_11 = int_0^1 b^2 x^2 / (1 + k^2 x^2) dx = (b/k)^2 (1 - atan(k) / k),
    # k^2 = b^2 - 1.
    t = np.array([0.5, 2.0])
    b = np.exp(t)
    k = np.sqrt(b**2 - 1)
    A = jeffery_ensemble(np.diag([1.0, 0.0, 0.0]), 1.0, t, n_polar=100)
    np.testing.assert_allclose(A[:, 0, 0], (b / k) ** 2 * (1 - np.arctan(k) / k), atol=1e-12)
    np.testing.assert_allclose(A[:, 1, 1], (1 - A[:, 0, 0]) / 2, atol=1e-12)


@pytest.mark.parametrize("L, lam", [(SHEAR, 0.9), (EXTENSION, 0.634)], ids=["shear", "ext"])
def test_odf_matches_the_jeffery_ensemble(L, lam):
    exact = jeffery_ensemble(L, lam, TIMES)
    # The quadrature of the exact ensemble has converged far below the tolerance.
    assert np.abs(exact - jeffery_ensemble(L, lam, TIMES, n_polar=120)).max() < 1e-5
    A = odf_solution(L, lam, 0.0, TIMES)
    assert np.abs(A - exact).max() < 2e-3
    # The flow orders the grains well beyond the tolerance.
    assert np.abs(exact[-1] - ISOTROPIC).max() > 0.2


def test_pure_diffusion_relaxes_at_the_rate_of_the_equation():
    # lam = 0 and W = 0: no drift; each degree-l mode decays as exp(-l (l + 1) D_r t),
    # D_r = psi |D'| / 6, so A - I/3 (degree 2) decays as exp(-psi |D'| t).
    L, psi, t = np.diag([1.0, -0.4, -0.6]), 0.8, np.array([0.0, 0.3, 1.5])
    A0 = np.diag([0.7, 0.2, 0.1])
    A, c, basis = odf_solution(L, 0.0, psi, t, A0=A0, degree=8, return_distribution=True)
    decay = np.exp(-psi * deviatoric_norm(L) * t)
    # The projected Bingham start has second moment A0 to the quadrature's accuracy.
    np.testing.assert_allclose(A, ISOTROPIC + decay[:, None, None] * (A[0] - ISOTROPIC),
                               atol=1e-13)
    np.testing.assert_allclose(A[0], A0, atol=1e-4)
    rotary_diffusivity = psi * deviatoric_norm(L) / 6
    degree_4 = basis.ell == 4
    np.testing.assert_allclose(c[2, degree_4], c[0, degree_4]
                               * np.exp(-20 * rotary_diffusivity * t[2]), atol=1e-14)


def test_second_moment_obeys_eq_2_12_with_the_distributions_fourth_moment():
    rng = np.random.default_rng(4)
    L, lam, psi = rng.normal(size=(3, 3)), 0.7, 0.3
    basis = SphericalHarmonics(8)
    c = initial_distribution(basis, np.diag([0.5, 0.3, 0.2]))
    density = c @ basis.values.T
    p, D = basis.p, sym(L)
    # <p p (p.D p)> by the basis' quadrature, exact for the degree-12 integrand.
    A4_D = np.einsum("q,qi,qj,q->ij", basis.weights * density, p, p,
                     np.einsum("qa,ab,qb->q", p, D, p))
    A = basis.second_moment(c)
    exact_rate = (skew(L) @ A - A @ skew(L) + lam * (D @ A + A @ D - 2 * A4_D)
                  - psi * deviatoric_norm(D) * (A - ISOTROPIC))
    np.testing.assert_allclose(basis.second_moment(basis.operator(L, lam, psi) @ c),
                               exact_rate, atol=1e-12)


def test_the_linear_closure_is_exact_at_isotropy_and_homogeneous_takes_a_closure(fixed_law):
    L = np.random.default_rng(2).normal(size=(3, 3))
    basis = SphericalHarmonics(4)
    odf_rate = basis.second_moment(basis.operator(L, 0.8, 0.0) @ basis.isotropic())
    np.testing.assert_allclose(closure_rate(ISOTROPIC, L, 0.8, 0.0, linear), odf_rate,
                               atol=1e-13)
    law, t = fixed_law(lam=0.8, psi=0.1), [0.0, 0.3]
    quadratic = homogeneous(ISOTROPIC, L, law, 0.5, t)
    np.testing.assert_array_equal(homogeneous(ISOTROPIC, L, law, 0.5, t, closure="quadratic"),
                                  quadratic)
    assert np.abs(homogeneous(ISOTROPIC, L, law, 0.5, t, closure="ibof") - quadratic).max() > 1e-3


def test_bingham_start_has_the_requested_second_moment():
    A0 = np.array([[0.6, 0.1, 0.0], [0.1, 0.3, 0.05], [0.0, 0.05, 0.1]])
    basis = SphericalHarmonics(4)
    density = bingham_density(A0, basis.p)  # not of degree 4: use a finer rule below
    assert density.min() > 0
    from orientflow.odf import sphere_quadrature

    p, w, _, _ = sphere_quadrature(80, 160)
    fine = bingham_density(A0, p)
    np.testing.assert_allclose(np.einsum("q,qi,qj->ij", w * fine, p, p), A0, atol=1e-9)
    with pytest.raises(ValueError, match="positive definite"):
        bingham_density(np.diag([1.0, 0.0, 0.0]), p)


def test_streamline_march_in_a_uniform_flow_is_the_homogeneous_solution(fixed_law):
    # v = 2 mm/s everywhere, u = 0 and a constant L: along a streamline t = y / v, so the
    # march must reproduce the homogeneous solutions with each closure and the distribution.
    from orientflow.closures import CLOSURES
    from orientflow.odf import streamline_march

    L = np.array([[0.3, 0.8, 0.0], [-0.2, -0.3, 0.0], [0.0, 0.0, 0.0]])

    def field(x, y):
        return np.zeros_like(x), np.full_like(x, 2.0), np.broadcast_to(L, (*x.shape, 3, 3))

    A0 = np.diag([0.5, 0.3, 0.2])
    law, y = fixed_law(lam=0.8, psi=0.2), np.array([0.0, 1.0, 4.0])
    march = streamline_march(field, np.array([1.0, 2.0]), y, np.stack([A0, A0]), law, 0.5,
                             {"ibof": CLOSURES["ibof"], "orf": CLOSURES["orf"]},
                             basis=SphericalHarmonics(8), rtol=1e-10)
    # The tolerance is the integrators' (rtol 1e-10 here, 1e-12 in homogeneous).
    np.testing.assert_allclose(march.A["ibof"][:, 1], homogeneous(A0, L, law, 0.5, y / 2,
                                                                  closure="ibof"), atol=1e-8)
    # ORF (not smooth) is marched by fixed Runge-Kutta steps of 0.1 mm = 0.05 s here; a step
    # across a crossing of two eigenvalues of A, where ORF's rate jumps (by ~1e-3 /s), is
    # first order: an error of about 0.05 s x 1e-3 /s (7e-6 measured).
    np.testing.assert_allclose(march.A["orf"][:, 1], homogeneous(A0, L, law, 0.5, y / 2,
                                                                 closure="orf"), atol=3e-5)
    alone = streamline_march(field, np.array([2.0]), y, A0[None], law, 0.5,
                             {"orf": CLOSURES["orf"]})  # no closure in the shared march
    np.testing.assert_allclose(alone.A["orf"][:, 0], march.A["orf"][:, 1], atol=1e-12)
    np.testing.assert_allclose(march.A["odf"][:, 0], odf_solution(L, 0.8, 0.2, y / 2, A0=A0,
                                                                  degree=8), atol=1e-8)
    np.testing.assert_allclose(march.x, np.ones((3, 1)) * [1.0, 2.0], atol=0)
    assert not march.slow.any()
