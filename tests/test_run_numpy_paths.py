"""The numpy code a default run uses instead of scipy (docs/speed.md, the first result)
computes what scipy's did: the noise estimate's correlation and the Gaussian smoothing
(scipy.ndimage), the divergence-free projection (a scipy.sparse solve) and the inlet
estimate's bounded search (scipy.optimize.minimize_scalar).  scipy is the reference here,
in the test process only."""

from __future__ import annotations

import math

import numpy as np
import pytest

from orientflow.derivatives import derivative_matrix
from orientflow.divergence import divergence_free_projection
from orientflow.fitting.inlet import bounded_search
from orientflow.gradients import _NOISE_MASKS, _correlate_inner, _gaussian_2d, _pad_odd


@pytest.fixture(scope="module")
def field():
    """A smooth field with noise on a grid of the packaged scenes' size (ny 30, nx 23)."""
    y, x = np.mgrid[0:30, 0:23] * 1.7
    return np.sin(x / 9.0) * np.cos(y / 13.0) + 0.01 * np.random.default_rng(3).normal(
        size=x.shape)


def test_filters_match_scipy_ndimage(field):
    from scipy import ndimage

    mask = _NOISE_MASKS[0][0]
    # The same products summed in the same order: equal up to a compiler's contraction of
    # a multiply-add (an ulp or two of the largest term).
    np.testing.assert_allclose(_correlate_inner(field, mask),
                               ndimage.correlate(field, mask, mode="nearest")[2:-2, 2:-2],
                               rtol=0, atol=1e-13)
    for sigma in (0.7, 3.0, 5.6):
        padded = _pad_odd(field, int(math.ceil(4 * sigma)))
        np.testing.assert_allclose(
            _gaussian_2d(padded, sigma),
            ndimage.gaussian_filter(padded, sigma, mode="nearest", truncate=4.0),
            rtol=0, atol=1e-14)


def _sparse_projection(u, v, Dx_row, Dy_column):
    """The projection as a sparse least-squares solve (what the numpy one replaced)."""
    from scipy import sparse
    from scipy.sparse.linalg import spsolve

    ny, nx = u.shape
    G = sparse.hstack([sparse.kron(sparse.identity(ny), Dx_row),
                       sparse.kron(Dy_column, sparse.identity(nx))]).tocsr()
    w = np.concatenate([u.ravel(), v.ravel()])
    normal = (G @ G.T).tocsc()
    shift = 1e-12 * normal.diagonal().mean()
    w = w - G.T @ spsolve(normal + shift * sparse.identity(ny * nx, format="csc"), G @ w)
    return w[:ny * nx].reshape(ny, nx), w[ny * nx:].reshape(ny, nx)


@pytest.mark.parametrize("axisymmetric", [False, True])
def test_projection_matches_the_sparse_solve(field, axisymmetric):
    from scipy import sparse

    u, v = 0.3 * field, 1.0 + field
    ny, nx = u.shape
    dx, dy = 1.7, 1.7
    Dx = derivative_matrix(nx, dx)
    radius = None
    if axisymmetric:  # the axis at column 0, as the packaged silo scenes have it
        radius = dx * np.arange(nx, dtype=float)
        axis = radius == 0.0
        hoop = sparse.diags(np.where(axis, 0.0, 1.0 / np.where(axis, 1.0, radius)))
        Dx = (Dx + hoop + sparse.diags(axis.astype(float)) @ Dx).tocsr()
    expected = _sparse_projection(u, v, Dx, derivative_matrix(ny, dy))
    projected = divergence_free_projection(u, v, dx, dy, radius)
    # Two factorisations of one well-posed least-squares problem: they agree to round-off
    # amplified by the normal equations' conditioning (about 1e3 here).
    scale = np.abs(v).max()
    for got, want in zip(projected, expected, strict=True):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-11 * scale)


@pytest.mark.parametrize("centre", [-0.2, 0.0, 0.37, 0.999, 1.4])
def test_bounded_search_evaluates_what_scipy_evaluates(centre):
    from scipy.optimize import minimize_scalar

    def function(x):
        return (x - centre) ** 2 + 0.02 * math.sin(40.0 * x)

    ours, theirs = [], []
    found = bounded_search(lambda x: ours.append(x) or function(x), 0.0, 1.0, 2e-3)
    reference = minimize_scalar(lambda x: theirs.append(float(x)) or function(float(x)),
                                bounds=(0.0, 1.0), method="bounded", options={"xatol": 2e-3})
    # The same arithmetic on the same doubles: the points agree to the last bit on one
    # machine; a tolerance of 1e-12 leaves room for another's libm.
    assert len(ours) == len(theirs)
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-12)
    assert found == pytest.approx(float(reference.x), abs=1e-12)
