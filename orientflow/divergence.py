"""The divergence-free projection of a gridded velocity field (the gradient estimators').

The discrete divergence is the kinematics' own, ``Dx u + Dy v`` with the second-order finite
differences of :mod:`orientflow.derivatives` (plus the hoop term ``u / r`` in axisymmetric
flow), and the projection is the nearest field, in (weighted) least squares, on which it is
zero.  Its normal equations are a Kronecker sum of one small matrix per axis, so they are
solved in the two axes' eigenbases with numpy: O(nx^3 + ny^3 + nx ny (nx + ny)), no sparse
factorisation (and no scipy import: docs/speed.md, the first result).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from orientflow.derivatives import derivative_array

# The normal equations G G^T are singular (G^T has a null vector, a multiplier no
# divergence reaches): a Tikhonov shift of this much of their mean diagonal makes them
# definite, as it did for the sparse solve this replaced.
SHIFT = 1e-12


def divergence_free_projection(u: np.ndarray, v: np.ndarray, dx: float, dy: float,
                               radius: np.ndarray | None = None
                               ) -> tuple[np.ndarray, np.ndarray]:
    """The nearest ``(u, v)`` (least squares over all nodes) with zero discrete divergence.

    The divergence is ``G [u; v] = Dx u + Dy v`` with the finite differences of
    :mod:`orientflow.kinematics`, plus the hoop term ``u / r`` (``Dx u`` on the axis) in
    axisymmetric flow; the projection is ``w - G^T (G G^T)^+ G w`` (a tiny Tikhonov shift
    makes ``G G^T`` definite), solved in the eigenbases of the two axes (:func:`_project`).

    A field mirrored across the axis (``radius`` symmetric about a middle column at 0, as
    :class:`orientflow.kinematics.Kinematics` builds it) is projected on its half from the
    axis, with the symmetry (``u`` odd, ``v`` even) in the axis stencil and the mirrored
    grid's node multiplicities as least-squares weights, and mirrored back.

    Args:
        u, v: ``(ny, nx)``, mm/s; dx, dy: spacings, mm.
        radius: None (planar) or the signed distance of the columns from the axis
            ``(nx,)``, mm (axisymmetric).

    Returns:
        The projected ``(u, v)``.
    """
    ny, nx = u.shape
    Dx_row = derivative_array(nx, dx)
    if radius is not None:
        radius = np.asarray(radius, dtype=float)
        middle = nx // 2
        if nx % 2 == 1 and radius[middle] == 0.0 and np.allclose(radius, -radius[::-1]):
            u_half, v_half = _project_half(0.5 * (u[:, middle:] - u[:, middle::-1]),
                                           0.5 * (v[:, middle:] + v[:, middle::-1]), dx, dy,
                                           radius[middle:])
            return (np.concatenate([-u_half[:, :0:-1], u_half], axis=1),
                    np.concatenate([v_half[:, :0:-1], v_half], axis=1))
        axis = radius == 0.0
        hoop = np.diag(np.where(axis, 0.0, 1.0 / np.where(axis, 1.0, radius)))
        Dx_row = Dx_row + hoop + np.diag(axis.astype(float)) @ Dx_row
    return _project(u, v, Dx_row, derivative_array(ny, dy), None)


def _project_half(u: np.ndarray, v: np.ndarray, dx: float, dy: float, radius: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`divergence_free_projection` of a field mirrored across the axis, on the half
    ``radius >= 0`` (``radius[0] == 0``) of an odd ``u`` and even ``v``."""
    ny, nx = u.shape
    Dx_row = derivative_array(nx, dx)
    # On the axis: du/dr = (u_1 - u_{-1}) / (2 dx) = u_1 / dx for odd u, and u/r -> du/dr.
    Dx_row[0, :] = 0.0
    Dx_row[0, 1] = 2.0 / dx
    hoop = np.zeros(nx)
    hoop[1:] = 1.0 / radius[1:]
    Dx_row = Dx_row + np.diag(hoop)
    # Each off-axis column stands for two columns of the mirrored field; u on the axis is 0
    # by symmetry and is not moved (infinite weight).
    on_axis = np.arange(nx) == 0
    weights = (np.where(on_axis, np.inf, 2.0), np.where(on_axis, 1.0, 2.0))
    return _project(u, v, Dx_row, derivative_array(ny, dy), weights)


def _dense(matrix: Any) -> np.ndarray:
    """A matrix as a dense array (a scipy sparse matrix through its ``toarray``)."""
    return np.asarray(matrix.toarray() if hasattr(matrix, "toarray") else matrix, dtype=float)


def _project(u: np.ndarray, v: np.ndarray, Dx_row: Any, Dy_column: Any,
             column_weights: tuple[np.ndarray, np.ndarray] | None
             ) -> tuple[np.ndarray, np.ndarray]:
    """Weighted least-squares projection of ``(u, v)`` on ``Dx u + Dy v = 0``.

    ``Dx`` applies ``Dx_row`` ``(nx, nx)`` to every row and ``Dy`` applies ``Dy_column``
    ``(ny, ny)`` to every column (dense or sparse).  Minimises ``sum c_u (u - u0)^2 + c_v
    (v - v0)^2`` with one weight per column for each component (``column_weights``, None:
    all 1; an infinite weight holds a value).

    With ``P`` the multiplier ``(ny, nx)`` and ``Wu, Wv`` the inverse weights (diagonal),
    the normal equations read ``P A + B P Wv = R``, ``A = Dx_row Wu Dx_row^T``,
    ``B = Dy_column Dy_column^T``, ``R`` the divergence of ``(u0, v0)``.  With
    ``P = Q Wv^(-1/2)`` they become the Kronecker sum ``Q A' + B Q = R Wv^(-1/2)``,
    ``A' = Wv^(-1/2) A Wv^(-1/2)``, which is diagonal in the eigenbases of ``A'`` and ``B``.
    """
    Dx_row, Dy_column = _dense(Dx_row), _dense(Dy_column)
    nx = Dx_row.shape[0]
    inverse_u, inverse_v = ((np.ones(nx), np.ones(nx)) if column_weights is None
                            else (1.0 / column_weights[0], 1.0 / column_weights[1]))
    root_v = np.sqrt(inverse_v)
    A = (Dx_row * inverse_u) @ Dx_row.T
    B = Dy_column @ Dy_column.T
    a, Ua = np.linalg.eigh(A / root_v[:, None] / root_v[None, :])
    b, Ub = np.linalg.eigh(B)
    # The shift of the normal matrix I (x) A + B (x) Wv, by its mean diagonal.
    shift = SHIFT * (np.mean(np.diag(A)) + np.mean(np.diag(B)) * np.mean(inverse_v))
    divergence = u @ Dx_row.T + Dy_column @ v
    transformed = Ub.T @ (divergence / root_v) @ Ua
    Q = Ub @ (transformed / (b[:, None] + a[None, :] + shift / inverse_v.mean())) @ Ua.T
    P = Q / root_v
    return u - (P @ Dx_row) * inverse_u, v - (Dy_column.T @ P) * inverse_v
