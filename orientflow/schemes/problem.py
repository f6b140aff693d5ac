"""The equations of one marching step, separate from the schemes that step them.

In steady planar flow the model reads ``dA/dy = G(A) = (F(A, L) - u dA/dx) / v`` (science.md
section 3): y plays the role of time and x of space.  :class:`RowProblem` evaluates G on a
row, its Jacobian, and solves the row's linear systems.  A row's unknowns couple only
neighbouring columns (through ``dA/dx``), so its Jacobian is banded with ``2 m`` sub- and
super-diagonals (m components per node, one-sided edge stencils reaching two nodes) and each
solve is one LAPACK banded factorisation, O(nx).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg.lapack import dgbsv

from orientflow.kinematics import derivative, derivative_matrix
from orientflow.laws import Law
from orientflow.schemes.spaces import RowCoefficients, Space, law_jacobian_term


class RowProblem:
    """``G(s) = inv_v (F(s) - u ds/dx)`` on rows of ``nx`` nodes spaced ``dx`` mm.

    Args:
        space: the state space (which components of A are carried).
        law: the parameter law; evaluated once if it does not depend on A.
        r_g: grain shape ratio.
        nx: nodes per row.
        dx: node spacing in x, mm.
    """

    def __init__(self, space: Space, law: Law, r_g: float, nx: int, dx: float) -> None:
        self.space, self.law, self.r_g, self.nx, self.dx = space, law, r_g, nx, dx
        self.m = space.m
        self._constant_parameters = None
        if not law.depends_on_A:
            lam, psi = law(r_g, space.unpack(space.isotropic))
            self._constant_parameters = (float(lam), float(psi))
        self._build_band_layout()

    # -- the model ---------------------------------------------------------------------
    def parameters(self, s: np.ndarray) -> tuple[np.ndarray | float, np.ndarray | float]:
        """``(lam, psi)`` at the states ``s`` of shape ``(nx, m)``."""
        if self._constant_parameters is not None:
            return self._constant_parameters
        return self.law(self.r_g, self.space.unpack(s))

    def G(self, s: np.ndarray, row: RowCoefficients, prepared: object) -> np.ndarray:
        """``dA/dy`` at the states ``s`` ``(nx, m)`` of a row; 0 at stagnant nodes. In 1/mm."""
        lam, psi = self.parameters(s)
        _, F = self.space.stretch_and_rhs(s, prepared, lam, psi)
        return row.inv_v[:, None] * (F - row.u[:, None] * derivative(s, self.dx, axis=0))

    def G_and_jacobian(self, s: np.ndarray, row: RowCoefficients, prepared: object
                       ) -> tuple[np.ndarray, np.ndarray]:
        """``G(s)`` and the node-local part of ``dG/ds``, shape ``(nx, m, m)``.

        The advection part of the Jacobian, ``-inv_v u Dx``, is applied by :meth:`solve`.
        """
        lam, psi = self.parameters(s)
        stretch, F = self.space.stretch_and_rhs(s, prepared, lam, psi)
        J = self.space.jacobian(s, prepared, lam, psi)
        if self._constant_parameters is None:
            J = J + law_jacobian_term(self.space, self.law, self.r_g, s, stretch,
                                      prepared.dev_norm, lam, psi)
        G = row.inv_v[:, None] * (F - row.u[:, None] * derivative(s, self.dx, axis=0))
        return G, row.inv_v[:, None, None] * J

    # -- the linear algebra ------------------------------------------------------------
    def _build_band_layout(self) -> None:
        m, nx = self.m, self.nx
        self.kl = self.ku = 2 * m
        self.n_unknowns = n = nx * m
        band_rows = 2 * self.kl + self.ku + 1
        offset = self.kl + self.ku
        j, p, q = np.meshgrid(np.arange(nx), np.arange(m), np.arange(m), indexing="ij")
        row, col = j * m + p, j * m + q
        self._block_flat = ((offset + row - col) * n + col).ravel()
        dx_matrix = derivative_matrix(nx, self.dx).tocoo()
        diagonal = dx_matrix.row == dx_matrix.col
        self._dx_diagonal = np.zeros(nx)
        self._dx_diagonal[dx_matrix.row[diagonal]] = dx_matrix.data[diagonal]
        r, c, values = (dx_matrix.row[~diagonal], dx_matrix.col[~diagonal],
                        dx_matrix.data[~diagonal])
        k = np.arange(m)
        grow, gcol = (r[:, None] * m + k), (c[:, None] * m + k)
        self._off_flat = ((offset + grow - gcol) * n + gcol).ravel()
        self._off_rows, self._off_values = r, values
        self._band_shape = (band_rows, n)

    def solve(self, blocks: np.ndarray, coupling: np.ndarray, rhs: np.ndarray
              ) -> tuple[np.ndarray, int]:
        """Solve ``(blockdiag(blocks) + diag(coupling) Dx (x) I_m) x = rhs``.

        Args:
            blocks: node-local blocks ``(nx, m, m)``.
            coupling: per-node factor of the x-derivative coupling, ``(nx,)``.
            rhs: right-hand side ``(nx, m)``.

        Returns:
            ``(x, info)``: the solution ``(nx, m)`` and LAPACK's info (0 on success).
        """
        blocks = blocks.copy()
        diagonal = np.arange(self.m)
        blocks[:, diagonal, diagonal] += (coupling * self._dx_diagonal)[:, None]
        ab = np.zeros(self._band_shape)
        ab.flat[self._block_flat] = blocks.ravel()
        off = self._off_values * coupling[self._off_rows]
        ab.flat[self._off_flat] = np.repeat(off, self.m)
        _, _, x, info = dgbsv(self.kl, self.ku, ab, rhs.reshape(-1), overwrite_ab=True,
                              overwrite_b=False)
        return x.reshape(self.nx, self.m), int(info)
