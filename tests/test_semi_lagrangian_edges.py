"""Inflow side edges of the semi-Lagrangian march (docs/model.md section 3.1).

A characteristic that enters the window through a side edge has its foot beyond the end of
the start row; the scheme takes the linear extrapolation of the row's two end nodes there.
Two checks, each failing for a closure the other lets through.  The closure is exact for
data it can reproduce (a tensor field linear in x carried by a uniform flow); the end
node's value alone (constant extrapolation) misses that by the whole advection across the
edge (0.19 here), although it self-converges, to its own wrong limit.  And on a hopper
window with inflow at both edges and no stagnant node, every column self-converges at
first order under refinement; a one-sided quadratic extrapolation is exact for more data
but unstable there (order -0.59: its changes grow under refinement).  Beside a dead zone
whose characteristics leave it at a shallow angle, the failure policy marks the nodes that
take more than 5 % of their value from the zone (docs/model.md section 3.2), numpy and
compiled alike.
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


def _shares_along_feet(u_v: np.ndarray, stagnant: np.ndarray, courant: float) -> np.ndarray:
    """The untrusted share of every node, node by node: 1 at stagnant nodes; a flowing node
    takes the linear interpolation of the row above's shares at its midpoint-rule foot
    (``u/v`` 0 at stagnant nodes, as the march has it; no foot leaves this row)."""
    ny, nx = u_v.shape
    share = stagnant.astype(float)
    for i in range(1, ny):
        for j in np.flatnonzero(~stagnant[i]):
            guess = min(max(j - 0.5 * courant * u_v[i, j], 0.0), nx - 1.0)
            left = min(int(guess), nx - 2)
            mean = u_v[i - 1] + u_v[i]
            foot = j - 0.5 * courant * (mean[left] + (guess - left) * (mean[left + 1]
                                                                      - mean[left]))
            assert 0.0 <= foot <= nx - 1.0
            low = min(int(foot), nx - 2)
            share[i, j] = share[i - 1, low] + (foot - low) * (share[i - 1, low + 1]
                                                              - share[i - 1, low])
    return share


@pytest.mark.parametrize("compiled", PATHS)
def test_nodes_fed_by_a_stagnant_zone_at_a_shallow_angle_are_dependent(compiled):
    """A dead zone beside a flow that leaves it at a shallow angle (one column per 3 rows):
    no foot is ever nearest a stagnant node, but each flowing node beside the zone takes a
    quarter of its value from it at every step, and its neighbours downstream take that on.
    A node is dependent exactly where more than 5 % of its value comes from the zone
    (shares computed here node by node), which marks every node on a characteristic out
    of the zone and does not spread sideways with the stencil: the columns far from the
    zone stay valid.  The numpy and compiled paths mark the same nodes."""
    nx, ny = 16, 14
    v = np.full((ny, nx), 2.0)
    v[:, :3] = 0.0  # the dead zone: stagnant, held at the value above
    u = np.full((ny, nx), 2.0 / 3.0)
    inlet = np.tile(np.diag([0.5, 0.3, 0.2]), (nx, 1, 1))
    scene = of.Scene(x=np.arange(nx, dtype=float), y=np.arange(ny, dtype=float), u=u, v=v,
                     r_g=0.5, A_inlet=inlet, name="dead_zone")
    with kernels.forced(compiled):
        solution = of.solve(scene, of.Nadler(), "semi_lagrangian", on_failure="raise",
                            gradient=None, stagnant_noise=0.0)
    assert solution.stagnant[:, :3].all() and not solution.stagnant[:, 3:].any()
    share = _shares_along_feet(np.where(solution.stagnant, 0.0, u / np.maximum(v, 1e-300)),
                               solution.stagnant, courant=1.0)
    dependent = ~solution.valid & ~solution.stagnant
    np.testing.assert_array_equal(dependent,
                                  (share > kernels.DEPENDENCE_SHARE) & ~solution.stagnant)
    assert solution.diagnostics.dependent_nodes == dependent.sum()
    # Every node whose characteristic (one column per 3 rows) comes out of the zone.
    rows, columns = np.indices((ny, nx))
    assert dependent[(columns >= 3) & (columns <= 2 + rows / 3.0)].all()
    assert solution.valid[:, 11:].all()
