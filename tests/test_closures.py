"""Each closure against fiberoripy's on random realisable A and random symmetric D."""

import numpy as np
import pytest
from fiberoripy import closures as fiberoripy_closures

from orientflow.closures import CLOSURES, closure_named, closure_rate, fourth_moment, quadratic
from orientflow.tensors import rate, sym

FIBERORIPY = {"quadratic": "QUADRATIC", "linear": "LINEAR", "hybrid": "HYBRID", "ibof": "IBOF",
              "orf": "ORF"}


@pytest.mark.parametrize("name", sorted(CLOSURES))
def test_closure_matches_fiberoripy(name, random_A):
    rng = np.random.default_rng(3)
    A = random_A(rng, (50,))
    D = sym(rng.normal(size=(50, 3, 3)))
    reference = fiberoripy_closures.compute_closure(A, FIBERORIPY[name])
    mine = CLOSURES[name](A, D)
    # Both sum O(10) products of O(1) terms; IBOF's polynomial has coefficients up to 1e10
    # on invariants <= 1/3 and 1/27, which costs a few digits of cancellation.
    tolerance = 1e-9 if name == "ibof" else 1e-13
    np.testing.assert_allclose(mine, np.einsum("nijkl,nkl->nij", reference, D),
                               atol=tolerance)
    np.testing.assert_allclose(fourth_moment(CLOSURES[name], A), reference, atol=tolerance)


@pytest.mark.parametrize("name", sorted(CLOSURES))
def test_closures_are_exact_for_the_isotropic_state(name):
    # <p p (p.D p)> over the sphere is (tr D I + 2 D) / 15 for every closure but quadratic.
    D = sym(np.random.default_rng(0).normal(size=(3, 3)))
    A4_D = CLOSURES[name](np.eye(3) / 3, D)
    exact = (np.trace(D) * np.eye(3) + 2 * D) / 15
    if name == "quadratic":
        assert np.abs(A4_D - exact).max() > 0.01
    else:
        # IBOF and ORF are fits: exact only to their fits' accuracy at isotropy.
        np.testing.assert_allclose(A4_D, exact, atol=1e-13 if name in ("linear", "hybrid")
                                   else 2e-3)


def test_closure_rate_is_eq_2_12_for_the_quadratic_closure(random_A):
    rng = np.random.default_rng(1)
    A, L = random_A(rng, (4,)), rng.normal(size=(4, 3, 3))
    np.testing.assert_allclose(closure_rate(A, L, 0.7, 0.2, quadratic), rate(A, L, 0.7, 0.2),
                               atol=1e-15)
    ibof_rate = closure_rate(A, L, 0.7, 0.2, closure_named("ibof"))
    np.testing.assert_allclose(np.trace(ibof_rate, axis1=-2, axis2=-1), 0, atol=1e-9)
    with pytest.raises(ValueError, match="unknown closure"):
        closure_named("cubic")
