"""Characteristics of the steady march: where a node of the new row comes from.

The steady model is transported along the characteristics ``dx/dy = u/v``.  The departure
point of a node of the new row on the start row (its *foot*) is what the semi-Lagrangian
scheme interpolates at (:mod:`orientflow.schemes.semi_lagrangian`) and what the driver's
failure policy follows downstream (:mod:`orientflow.schemes.policy`: the untrusted share of
a node is that of its foot, :func:`carried_share`; a node whose share exceeds
:data:`~orientflow.schemes.kernels.DEPENDENCE_SHARE` is marked dependent).  One computation
serves both.
"""

from __future__ import annotations

import numpy as np


# -- advection ------------------------------------------------------------------------------
def linear_at(values: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """Linear interpolation of ``values`` ``(..., n)`` along its last axis at fractional node
    indices ``xi`` ``(k,)``, extrapolation from the end intervals beyond ``[0, n - 1]``;
    shape ``(..., k)``."""
    # minimum/maximum, not np.clip: the same indices, and np.clip's checks of integer bounds
    # cost about as much as the rest of this function on a row of the thesis grid.
    left = np.minimum(np.maximum(xi.astype(np.intp), 0), values.shape[-1] - 2)
    alpha = xi - left
    low = values[..., left]
    return low + alpha * (values[..., left + 1] - low)


def departure_points(u_v_old: np.ndarray, u_v_new: np.ndarray, midpoint_guess: np.ndarray,
                     courant: float, clamp: bool = True) -> np.ndarray:
    """Departure points of the new row's nodes on the start row, as fractional node indices.

    The characteristic through node ``j`` of the new row has ``dx/dy = u/v``; its foot on
    the start row, ``h`` above, is ``x_j - delta_j`` with ``delta_j = h (u/v)(x_j - delta_j/2,
    y + h/2)``: the midpoint rule, with one correction of the first guess of the midpoint,
    ``x_j - (h/2) (u/v)(x_j, y + h)``.  ``u/v`` at the half row is the mean of both rows,
    linear in x (midpoints outside the row take the end node's value).

    Args:
        u_v_old, u_v_new: ``u / v`` on the start and end rows ``(nx,)``, 0 at stagnant nodes.
        midpoint_guess: ``(nx,)`` fractional index of the first guess of the midpoint,
            clamped to ``[0, nx - 1]`` (:func:`midpoint_guess`).
        courant: ``h / dx``.
        clamp: clamp the feet to the row (the nearest node of a foot is then a node); else
            a foot may lie beyond an end of the row, where the side boundary is an inflow
            boundary (:func:`interpolate_limited` extrapolates there).

    Returns:
        ``(nx,)`` fractional indices, in ``[0, nx - 1]`` if ``clamp``.
    """
    nx = u_v_new.shape[0]
    u_v_mid = linear_at(u_v_old + u_v_new, midpoint_guess)
    foot = np.arange(nx) - (0.5 * courant) * u_v_mid
    return np.minimum(np.maximum(foot, 0.0), nx - 1.0) if clamp else foot


def carried_share(share: np.ndarray, foot: np.ndarray) -> np.ndarray:
    """The untrusted share ``(k,)`` at departure points ``foot`` ``(k,)`` (fractional node
    indices, not clamped) of a row whose nodes have the shares ``share`` ``(nx,)``, ``nx >= 2``.

    Inside the row: linear interpolation (the share of the foot's value that the two nodes
    around it give, weighted as linear interpolation weights them).  Beyond an end of the
    row (a characteristic entering through a side edge): the larger share of the two end
    nodes, which the extrapolation reads (its weights are not a convex combination).
    """
    nx = share.shape[0]
    clamped = np.minimum(np.maximum(foot, 0.0), nx - 1.0)
    carried = linear_at(share, clamped)
    if (clamped != foot).any():  # one test per row for the usual case: no foot beyond an end
        before, after = foot < 0.0, foot > nx - 1.0
        carried[before] = max(share[0], share[1])
        carried[after] = max(share[nx - 2], share[nx - 1])
    return carried


def midpoint_guess(u_v: np.ndarray, courant: float) -> np.ndarray:
    """``x_j - (h/2) (u/v)_j`` as a fractional index clamped to the row; ``u_v`` ``(..., nx)``.
    """
    nx = u_v.shape[-1]
    return np.minimum(np.maximum(np.arange(nx) - (0.5 * courant) * u_v, 0.0), nx - 1.0)


