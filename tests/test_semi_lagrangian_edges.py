"""Inflow side edges of the semi-Lagrangian march (docs/model.md section 3.1).

A characteristic that enters the window through a side edge has its foot beyond the end of
the start row; the scheme takes the linear extrapolation of the row's two end nodes there.
Two checks, each failing for a closure the other lets through.  The closure is exact for
data it can reproduce (a tensor field linear in x carried by a uniform flow); the end
node's value alone (constant extrapolation) misses that by the whole advection across the
edge (0.19 here), although it self-converges, to its own wrong limit.  And on a hopper
window with inflow at both edges and no stagnant node, every column self-converges at
first order under refinement; a one-sided quadratic extrapolation is exact for more data
but unstable there (order -0.59: its changes grow under refinement).
"""

from __future__ import annotations

import numpy as np
import pytest

import orientflow as of
from orientflow.schemes import kernels

PATHS = [False, pytest.param(True, marks=pytest.mark.skipif(
    not kernels.enabled(), reason="numba absent or disabled"))]


def _linear_field(position: np.ndarray) -> np.ndarray:
    """Planar tensors ``(..., 3, 3)`` linear in ``position`` (mm): a convex combination of
    two realisable tensors for positions in [-12, 13] mm, so realisable there."""
    share = (position[..., None, None] + 12.0) / 25.0
    first = np.array([[0.6, 0.1, 0.0], [0.1, 0.25, 0.0], [0.0, 0.0, 0.15]])
    second = np.array([[0.2, -0.05, 0.0], [-0.05, 0.55, 0.0], [0.0, 0.0, 0.25]])
    return first + share * (second - first)


@pytest.mark.parametrize("compiled", PATHS)
@pytest.mark.parametrize("u_over_v", [0.4, -0.4])
def test_inflow_edge_is_exact_for_linear_data_in_uniform_flow(compiled, u_over_v):
    """Uniform flow (no velocity gradient, so no reaction): A is carried unchanged along
    straight characteristics, ``A(x, y) = A_inlet(x - (u/v) y)``, with the inlet extended
    linearly beyond the window for the nodes fed through the inflow edge (the left edge for
    u > 0, the right one for u < 0; nearly the whole window here).  Interpolation and
    extrapolation of linear data are exact, so every node agrees to round-off."""
    nx, ny = 12, 30
    x, y = np.arange(nx, dtype=float), np.arange(ny, dtype=float)
    scene = of.Scene(x=x, y=y, u=np.full((ny, nx), u_over_v), v=np.ones((ny, nx)),
                     r_g=0.6, A_inlet=_linear_field(x), grad_exact=np.zeros((ny, nx, 3, 3)))
    with kernels.forced(compiled):
        solution = of.solve(scene, of.Nadler(), "semi_lagrangian", exact_gradient=True)
    exact = _linear_field(x[None, :] - u_over_v * y[:, None])
    assert solution.valid.all()
    # Round-off of the cubic weights and the end-node differences, over 29 steps.
    np.testing.assert_allclose(solution.A, exact, rtol=0, atol=1e-12)


def test_every_column_self_converges_at_first_order_with_inflow_edges():
    """A window 78 mm wide of a 130 mm hopper, 40 mm and more above the outlet (no stagnant
    node): u points into it at both side edges.  The max over rows of ``|A_r - A_2r|`` per
    column between successive refinements falls at least at order 0.9 on every column,
    edge columns included (the edge closure is first order: measured 1.09 at the edge
    columns, 1.59-3.39 elsewhere; one refinement more gives 0.92 and 0.81-2.48, so the
    bound is not tight at x8; benchmarks/semi_lagrangian.py --edges measures a larger
    window)."""
    geometry = {"width": 130.0, "outlet_width": 12.0, "B": 2.2, "window": None,
                "height_above_outlet": 40.0}
    nx, ny, spacing = 27, 11, 3.0
    coarse = []
    for r in (1, 2, 4):
        scene = of.kinematic_hopper(nx=(nx - 1) * r + 1, ny=(ny - 1) * r + 1,
                                    spacing=spacing / r, **geometry)
        if r == 1:
            assert (scene.u[:, 0] > 0).all() and (scene.u[:, -1] < 0).all()  # inflow edges
        with kernels.forced(False):
            solution = of.solve(scene, of.Nadler(), "semi_lagrangian", exact_gradient=True)
        assert solution.valid.all()
        coarse.append(solution.A[::r, ::r])
    changes = np.array([np.linalg.norm(fine - rough, axis=(-1, -2)).max(axis=0)
                        for rough, fine in zip(coarse[:-1], coarse[1:], strict=True)])
    orders = np.log2(changes[0] / changes[1])
    assert orders.min() >= 0.9, orders
