"""Second-order finite differences on a uniform grid: the values and the matrix.

Central inside, one-sided at the first and last node (thesis eqs. 3.10-3.12 with the
erratum in docs/model.md section 9: the forward formula is ``(-3 f_j + 4 f_{j+1} - f_{j+2})
/ (2 dx)`` and the spacing is the spacing of the axis differentiated).  The same three
stencils build the matrix the implicit schemes and the divergence-free projection of the
gradient estimators use, so the field and the march differentiate alike.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from numpy.typing import ArrayLike  # for annotations only: numpy.typing costs 1.2 ms
    from scipy import sparse

# Weights of f_{j-1}, f_j, f_{j+1} (interior), f_j, f_{j+1}, f_{j+2} (first node) and
# f_{j-2}, f_{j-1}, f_j (last node), all to be divided by the spacing.
CENTRAL = np.array([-0.5, 0.0, 0.5])
FORWARD = np.array([-1.5, 2.0, -0.5])
BACKWARD = np.array([0.5, -2.0, 1.5])


def derivative(values: np.ndarray, spacing: float, axis: int = -1) -> np.ndarray:
    """Second-order derivative of ``values`` along ``axis`` on a uniform grid.

    Args:
        values: samples, any shape, at least 3 along ``axis``.
        spacing: node spacing along ``axis`` (mm, giving 1/mm times the unit of values).
        axis: the axis differentiated.

    Returns:
        The derivative, same shape as ``values``.
    """
    f = np.moveaxis(np.asarray(values, dtype=float), axis, -1)
    if f.shape[-1] < 3:
        raise ValueError(f"a derivative needs at least 3 nodes along the axis, got {f.shape[-1]}")
    out = np.empty_like(f)
    out[..., 1:-1] = CENTRAL[0] * f[..., :-2] + CENTRAL[2] * f[..., 2:]
    out[..., 0] = FORWARD @ np.moveaxis(f[..., :3], -1, 0)
    out[..., -1] = BACKWARD @ np.moveaxis(f[..., -3:], -1, 0)
    return np.moveaxis(out / spacing, -1, axis)


def _matrix_entries(n: int, spacing: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(values, rows, columns)`` of the nonzero entries of :func:`derivative`'s matrix."""
    rows: list[ArrayLike] = [np.repeat(np.arange(1, n - 1), 2), [0, 0, 0], [n - 1, n - 1, n - 1]]
    cols: list[ArrayLike] = [np.column_stack([np.arange(0, n - 2), np.arange(2, n)]).ravel(),
                             [0, 1, 2], [n - 3, n - 2, n - 1]]
    vals: list[ArrayLike] = [np.tile(CENTRAL[[0, 2]], n - 2), FORWARD, BACKWARD]
    return np.concatenate(vals) / spacing, np.concatenate(rows), np.concatenate(cols)


def derivative_array(n: int, spacing: float) -> np.ndarray:
    """The ``(n, n)`` dense matrix of :func:`derivative` along one axis of ``n`` nodes
    (the entries of :func:`derivative_matrix`, without importing scipy.sparse)."""
    values, rows, cols = _matrix_entries(n, spacing)
    matrix = np.zeros((n, n))
    matrix[rows, cols] = values
    return matrix


def derivative_matrix(n: int, spacing: float) -> sparse.csr_matrix:
    """The ``(n, n)`` sparse matrix of :func:`derivative` along one axis of ``n`` nodes."""
    # scipy.sparse is imported on use: about 0.3 s of CPU that a default run does not need.
    from scipy import sparse

    values, rows, cols = _matrix_entries(n, spacing)
    return sparse.coo_matrix((values, (rows, cols)), shape=(n, n)).tocsr()
