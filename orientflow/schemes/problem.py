"""The equations of one marching step, separate from the schemes that step them.

In steady planar flow the model reads ``dA/dy = G(A) = (F(A, L) - u dA/dx) / v`` (docs/model.md
section 3): y plays the role of time and x of space.  :class:`RowProblem` evaluates G on a
row, its Jacobian, and solves the row's linear systems.  A row's unknowns couple only
neighbouring columns (through ``dA/dx``), so its Jacobian is banded with ``2 m`` sub- and
super-diagonals (m components per node, one-sided edge stencils reaching two nodes) and each
solve is one LAPACK banded factorisation, O(nx) (:mod:`orientflow.schemes.banded`).
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from orientflow.derivatives import derivative, derivative_array, derivative_matrix
from orientflow.laws.base import Law
from orientflow.laws.inputs import FlowRow
from orientflow.schemes.banded import BandedRowSolver, Factors
from orientflow.schemes.spaces import (
    RowCoefficients,
    RowData,
    Space,
    SpaceRow,
    law_parameters_and_gradient,
    law_term_from_gradient,
)

# A law's lam or psi: a scalar (a law of r_g alone) or one value per node ``(nx,)``.
Parameters = np.ndarray | float

# Up to this many nodes per row, dA/dx is one dense matrix product (a single BLAS call beats
# half a dozen slicing operations); beyond it the O(nx^2) product would dominate.
_DENSE_DERIVATIVE_MAX_NODES = 256


class RowProblem:
    """``G(s) = inv_v (F(s) - u ds/dx)`` on rows of ``nx`` nodes spaced ``dx`` mm.

    Args:
        space: the state space (which components of A are carried).
        law: the parameter law; evaluated once if it does not depend on A.
        r_g: grain shape ratio.
        nx: nodes per row.
        dx: node spacing in x, mm.
        L: the velocity gradients ``(ny, nx, 3, 3)`` (1/s) the march uses; needed only by a
            law that reads the kinematics (``law.depends_on_flow``).
    """

    def __init__(self, space: Space, law: Law, r_g: float, nx: int, dx: float,
                 L: np.ndarray | None = None) -> None:
        self.space, self.law, self.r_g, self.nx, self.dx = space, law, r_g, nx, dx
        self.m = space.m
        self._constant_parameters: tuple[float, float] | None = None
        # The law's kinematic inputs on every grid row (computed once per solve, only for a
        # law that declared them) and at the row the current step starts from.
        self.flow: FlowRow | None = None
        self._flow_row: FlowRow | None = None
        if law.depends_on_flow:
            if L is None:
                raise ValueError(f"law {law.name} reads the kinematics; RowProblem needs L")
            self.flow = FlowRow.from_gradient(L)
            self.set_row(0, 0.0)
        elif not law.depends_on_A:
            lam, psi = law(r_g, None)
            self._constant_parameters = (float(lam), float(psi))

    @cached_property
    def _dense_dx(self) -> np.ndarray | None:
        """The dense x-derivative matrix on rows of up to ``_DENSE_DERIVATIVE_MAX_NODES``
        nodes, else None (built on first use: a compiled march never asks, 0.2 ms of a
        0.007 s compiled solve on the thesis grid)."""
        return (derivative_array(self.nx, self.dx) if self.nx <= _DENSE_DERIVATIVE_MAX_NODES
                else None)

    @cached_property
    def banded(self) -> BandedRowSolver:
        """The row systems of the implicit schemes: m unknowns per node, coupled through Dx
        (built on first use: it loads scipy's LAPACK, about 0.3 s of CPU, and an explicit
        or semi-Lagrangian march never solves one)."""
        return BandedRowSolver(self._dense_dx if self._dense_dx is not None
                               else derivative_matrix(self.nx, self.dx), self.m)

    # -- the model ---------------------------------------------------------------------
    def set_row(self, i: int, fraction: float = 0.0) -> None:
        """Take the law's kinematic inputs at fraction ``fraction`` of the interval from grid
        row ``i`` to ``i + 1`` (linear in y, as the march's coefficients): the march calls it
        before each step with the position the step starts from."""
        if self.flow is None:
            return
        self._flow_row = flow_row(self.flow, i, fraction)

    @property
    def constant_parameters(self) -> tuple[float, float] | None:
        """``(lam, psi)`` of a law that does not depend on A, else None."""
        return self._constant_parameters

    def prepare(self, row: RowCoefficients) -> SpaceRow:
        """The space's per-row coefficients (any leading axes), with a constant law folded in."""
        return self.space.prepare(row, *(self._constant_parameters or ()))

    def parameters(self, s: np.ndarray) -> tuple[Parameters, Parameters]:
        """``(lam, psi)`` at the states ``s`` of shape ``(nx, m)``."""
        if self._constant_parameters is not None:
            return self._constant_parameters
        return self.law(self.r_g, self.space.unpack(s), self._flow_row)

    def dx_derivative(self, s: np.ndarray) -> np.ndarray:
        """``ds/dx`` of a row's states ``(nx, m)`` with the kinematics' stencils, 1/mm."""
        if self._dense_dx is not None:
            return self._dense_dx @ s
        return derivative(s, self.dx, axis=0)

    def G(self, s: np.ndarray, row: RowCoefficients, prepared: RowData) -> np.ndarray:
        """``dA/dy`` at the states ``s`` ``(nx, m)`` of a row; 0 at stagnant nodes. In 1/mm."""
        lam, psi = self.parameters(s)
        return self.space.slope(s, prepared, row, lam, psi, self.dx_derivative(s))

    def G_and_jacobian(self, s: np.ndarray, row: RowCoefficients, prepared: RowData
                       ) -> tuple[np.ndarray, np.ndarray]:
        """``G(s)`` and the node-local part of ``dG/ds``, shape ``(nx, m, m)``, at a row
        whose data the state space prepared (:meth:`prepare`).

        The advection part of the Jacobian, ``-inv_v u Dx``, is applied by :meth:`solve`.
        """
        if self._constant_parameters is not None:
            lam0, psi0 = self._constant_parameters
            G = self.space.slope(s, prepared, row, lam0, psi0, self.dx_derivative(s))
            return G, self.space.slope_jacobian(s, prepared, row, lam0, psi0)
        if not isinstance(prepared, SpaceRow):
            raise TypeError(f"G_and_jacobian needs the state space's row data, got "
                            f"{type(prepared).__name__}")
        lam, psi, dlam, dpsi = law_parameters_and_gradient(self.space, self.law, self.r_g, s,
                                                           flow=self._flow_row)
        stretch, F = self.space.stretch_and_rhs(s, prepared, lam, psi)
        J = self.space.jacobian(s, prepared, lam, psi)
        J += law_term_from_gradient(self.space, s, stretch, prepared.dev_norm, dlam, dpsi)
        F -= row.u[:, None] * self.dx_derivative(s)
        F *= row.inv_v[:, None]
        J *= row.inv_v[:, None, None]
        return F, J

    # -- the linear algebra (orientflow.schemes.banded) -----------------------------------
    @property
    def kl(self) -> int:
        """Sub-diagonals of the row matrix's band."""
        return self.banded.kl

    @property
    def ku(self) -> int:
        """Super-diagonals of the row matrix's band."""
        return self.banded.ku

    def band(self, blocks: np.ndarray, coupling: np.ndarray) -> np.ndarray:
        """LAPACK band storage of ``blockdiag(blocks) + diag(coupling) Dx (x) I_m``; blocks
        ``(nx, m, m)``, coupling ``(nx,)``."""
        return self.banded.band(blocks, coupling)

    def factorize(self, blocks: np.ndarray, coupling: np.ndarray) -> Factors:
        """LU factors ``(lu, pivots, info)`` of the matrix of :meth:`solve`, for reuse."""
        return self.banded.factorize(blocks, coupling)

    def factorize_and_solve(self, blocks: np.ndarray, coupling: np.ndarray, rhs: np.ndarray
                            ) -> tuple[Factors, np.ndarray]:
        """:meth:`factorize` and :meth:`solve_factorized` in one LAPACK call (dgbsv)."""
        return self.banded.factorize_and_solve(blocks, coupling, rhs)

    def solve_factorized(self, factors: Factors, rhs: np.ndarray) -> np.ndarray:
        """Solve with the factors of :meth:`factorize`; rhs and result ``(nx, m)``."""
        return self.banded.solve_factorized(factors, rhs)

    def solve(self, blocks: np.ndarray, coupling: np.ndarray, rhs: np.ndarray
              ) -> tuple[np.ndarray, int]:
        """Solve ``(blockdiag(blocks) + diag(coupling) Dx (x) I_m) x = rhs``.

        Args:
            blocks: node-local blocks ``(nx, m, m)``.
            coupling: per-node factor of the x-derivative coupling, ``(nx,)``.
            rhs: right-hand side ``(nx, m)``.

        Returns:
            ``(x, info)``: the solution ``(nx, m)`` (NaN when the matrix is singular) and
            LAPACK's info (0 on success).
        """
        factors = self.factorize(blocks, coupling)
        if factors[2] != 0:
            return np.full((self.nx, self.m), np.nan), factors[2]
        return self.solve_factorized(factors, rhs), 0


def flow_row(flow: FlowRow, i: int, fraction: float) -> FlowRow:
    """The kinematic inputs ``(nx,)`` of fields ``flow`` ``(ny, nx)`` at fraction
    ``fraction`` of the interval from grid row ``i`` to ``i + 1``."""
    at = FlowRow(flow.strain_rate[i], flow.vorticity[i], flow.flow_type[i])
    if fraction == 0.0 or i + 1 >= flow.strain_rate.shape[0]:
        return at
    below = FlowRow(flow.strain_rate[i + 1], flow.vorticity[i + 1], flow.flow_type[i + 1])
    return at.interpolate(below, fraction)
