"""The row systems of the implicit schemes, in LAPACK band storage: one place for the layout.

Every implicit step solves, for one row of ``nx`` nodes with ``m`` unknowns each,

    (blockdiag(blocks) + diag(coupling) Dx (x) I_m) x = rhs,

``blocks`` the node-local ``(nx, m, m)`` part, ``coupling`` ``(nx,)`` the factor of the
x-derivative (``theta h u / v``) and ``Dx`` the ``(nx, nx)`` matrix of d/dx the scheme
advects with.  A row's unknowns couple only the neighbours ``Dx`` reaches, so the matrix is
banded and each solve is one banded LU factorisation, O(nx).  The Newton schemes
(:mod:`orientflow.schemes.implicit`, through :class:`orientflow.schemes.problem.RowProblem`)
and the linearised ones (:mod:`orientflow.schemes.linearised`) share this class.
"""

from __future__ import annotations

from typing import Any

import numpy as np

# LU factors of one row matrix: (LAPACK's band LU, pivots, info).
Factors = tuple[np.ndarray, np.ndarray, int]


class BandedRowSolver:
    """Solves ``(blockdiag(blocks) + diag(coupling) Dx (x) I_m) x = rhs`` for one row.

    Args:
        dx_matrix: ``(nx, nx)`` matrix of d/dx (1/mm), sparse (e.g.
            :func:`orientflow.derivatives.derivative_matrix`) or dense.
        m: unknowns per node (the state space's ``m``).

    Attributes:
        kl, ku: sub- and super-diagonals of the band: ``m`` times the farthest node ``Dx``
            reaches (at least ``m - 1``, the blocks' own reach).
        nx, m, n_unknowns: nodes, unknowns per node and ``nx m``.
    """

    def __init__(self, dx_matrix: Any, m: int) -> None:
        # LAPACK's banded routines through scipy, imported by the first implicit solve:
        # scipy.linalg costs about 0.3 s of CPU that a semi-Lagrangian run does not need.
        from scipy.linalg.lapack import dgbsv, dgbtrf, dgbtrs

        self._dgbsv, self._dgbtrf, self._dgbtrs = dgbsv, dgbtrf, dgbtrs
        if hasattr(dx_matrix, "tocoo"):  # scipy sparse
            coo = dx_matrix.tocoo()
            row, col, data = coo.row, coo.col, coo.data
        else:
            dense = np.asarray(dx_matrix, dtype=float)
            row, col = np.nonzero(dense)
            data = dense[row, col]
        nx = int(dx_matrix.shape[0])
        reach = int(np.abs(row - col).max())
        self.m, self.nx = m, nx
        self.kl = self.ku = max(reach * m, m - 1)
        self.n_unknowns = n = nx * m
        offset = self.kl + self.ku
        self._band_shape = (2 * self.kl + self.ku + 1, n)
        j, p, q = np.meshgrid(np.arange(nx), np.arange(m), np.arange(m), indexing="ij")
        self._block_flat = ((offset + (j * m + p) - (j * m + q)) * n + j * m + q).ravel()
        # Dx's own diagonal (nonzero at the one-sided edge stencils) shares slots with the
        # blocks' diagonals, so it is added to them; the rest of Dx is assigned.
        on_diagonal = row == col
        self._dx_diagonal = np.zeros(nx)
        self._dx_diagonal[row[on_diagonal]] = data[on_diagonal]
        self._diagonal_flat = offset * n + np.arange(n)
        k = np.arange(m)
        rows = row[~on_diagonal][:, None] * m + k
        cols = col[~on_diagonal][:, None] * m + k
        self._off_flat = ((offset + rows - cols) * n + cols).ravel()
        self._off_rows = row[~on_diagonal]
        self._off_values = data[~on_diagonal]

    def band(self, blocks: np.ndarray, coupling: np.ndarray) -> np.ndarray:
        """LAPACK band storage ``(2 kl + ku + 1, nx m)`` of the row matrix; ``blocks``
        ``(nx, m, m)`` and ``coupling`` ``(nx,)`` are not modified."""
        ab = np.zeros(self._band_shape)
        flat = ab.reshape(-1)
        flat[self._block_flat] = blocks.reshape(-1)
        flat[self._diagonal_flat] += np.repeat(coupling * self._dx_diagonal, self.m)
        flat[self._off_flat] = np.repeat(self._off_values * coupling[self._off_rows], self.m)
        return ab

    def factorize(self, blocks: np.ndarray, coupling: np.ndarray) -> Factors:
        """LU factors of the row matrix, for :meth:`solve_factorized`."""
        lu, pivots, info = self._dgbtrf(self.band(blocks, coupling), self.kl, self.ku,
                                  overwrite_ab=True)
        return lu, pivots, int(info)

    def factorize_and_solve(self, blocks: np.ndarray, coupling: np.ndarray, rhs: np.ndarray
                            ) -> tuple[Factors, np.ndarray]:
        """:meth:`factorize` and :meth:`solve_factorized` in one LAPACK call (dgbsv): the
        factors and the solution ``(nx, m)`` (meaningless where the factors' info != 0)."""
        lu, pivots, x, info = self._dgbsv(self.kl, self.ku, self.band(blocks, coupling),
                                    rhs.reshape(-1), overwrite_ab=True)
        return (lu, pivots, int(info)), x.reshape(self.nx, self.m)

    def solve_factorized(self, factors: Factors, rhs: np.ndarray) -> np.ndarray:
        """Solve with the factors of :meth:`factorize`; rhs and result ``(nx, m)``."""
        lu, pivots, _ = factors
        x, _ = self._dgbtrs(lu, self.kl, self.ku, rhs.reshape(-1), pivots)
        return x.reshape(self.nx, self.m)

    def solve(self, blocks: np.ndarray, coupling: np.ndarray, rhs: np.ndarray
              ) -> tuple[np.ndarray, int]:
        """``(x, info)``: the solution ``(nx, m)`` and LAPACK's info (0 on success)."""
        factors, x = self.factorize_and_solve(blocks, coupling, rhs)
        return x, factors[2]
