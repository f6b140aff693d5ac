"""Linearised theta-method marches: one banded linear solve per step, no Newton iterations.

For a law whose (lam, psi) do not depend on A the model is exactly linearised by
``A = B / tr(B)`` (docs/model.md section 6): along streamlines

    dB/dt = M B + B M^T + c tr(B) I,   M = W + lam D,   c = psi |D'| / 3,

so in steady flow ``u dB/dx + v dB/dy = Op(B)`` is linear in B.  Starting each step from
``B = A`` (any scaling of B that is constant along streamlines is allowed, and at the start of
a step every scaling is), the theta-method step

    (I - theta h G_new) B_new = (I + (1 - theta) h G_old) A_old,   G = inv_v (Op - u Dx)

is one block-banded solve, and ``A_new = B_new / tr(B_new)``.  theta = 1 is backward Euler
(first order in y), theta = 1/2 Crank-Nicolson (second order).  Both conserve trace by
construction and need no nonlinear solve.  Backward Euler adds a per-node scalar to the
operator (which leaves A unchanged) that keeps tr B near 1 and keeps the step away from its
pole (see ``LinearisedTheta._shift``); Crank-Nicolson, which is not L-stable, redoes a step
that produced a non-realisable tensor with that backward-Euler step (rows just above the
outlet, where h times the decay rates is large).

With a closure other than the quadratic one (``SolveOptions.closure``) the B form is not
linear; the closure's term, frozen at the same predicted state as a law's parameters below,
joins the operator (docs/model.md section 11).

For a law that depends on A, (lam, psi) are frozen per node at a predicted state for the
step: the start state for theta = 1 (first order, like backward Euler), the forward-Euler
midpoint ``A_old + h/2 G(A_old)`` for theta = 1/2 (keeping second order).  This is a
linearly implicit scheme, not the exact Newton solve of the implicit schemes; the
work-precision benchmark measures what it costs in accuracy.

``x_order = 4`` replaces the second-order central difference of ``dB/dx`` by the fourth-order
one ``(f_{j-2} - 8 f_{j-1} + 8 f_{j+1} - f_{j+2}) / (12 dx)`` at interior nodes (the two
nodes next to each edge keep the second-order stencils of :mod:`orientflow.kinematics`).
The velocity gradient still comes from the scene's kinematics.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from orientflow.derivatives import derivative_matrix
from orientflow.errors import ConfigError, SceneError
from orientflow.kinematics import PlanarRates
from orientflow.schemes.banded import BandedRowSolver
from orientflow.schemes.base import Scheme, StepResult
from orientflow.schemes.closure_space import closed, frozen_operator
from orientflow.schemes.problem import Parameters, RowProblem
from orientflow.schemes.spaces import PlanarSpace, PreparedRow, RowCoefficients
from orientflow.tensors import deviatoric_norm, sym

if TYPE_CHECKING:
    from scipy import sparse

FOURTH_ORDER_CENTRAL = np.array([1.0, -8.0, 0.0, 8.0, -1.0]) / 12.0


def x_derivative_matrix(n: int, spacing: float, order: int) -> sparse.csr_matrix:
    """``(n, n)`` matrix of d/dx on ``n`` nodes spaced ``spacing`` mm, order 2 or 4.

    Order 4 uses the five-point central stencil where it fits (nodes 2 .. n-3) and the
    second-order stencils of :func:`orientflow.derivatives.derivative_matrix` elsewhere.
    """
    second = derivative_matrix(n, spacing)
    if order == 2:
        return second
    if order != 4:
        raise ConfigError(f"x_order must be 2 or 4, got {order!r}")
    if n < 5:
        raise SceneError(f"the scene is {n} nodes wide, too narrow for x_order=4 (needs at "
                         "least 5 columns); use the second-order stencil (scheme.x_order=2)",
                         field="x")
    # scipy.sparse on use, as derivative_matrix imports it: not on a default run's path.
    from scipy import sparse

    interior = np.arange(2, n - 2)
    offsets = np.array([-2, -1, 1, 2])
    rows = np.repeat(interior, 4)
    cols = (interior[:, None] + offsets).ravel()
    values = np.tile(FOURTH_ORDER_CENTRAL[[0, 1, 3, 4]], interior.size) / spacing
    fourth = sparse.coo_matrix((values, (rows, cols)), shape=(n, n)).tocsr()
    keep = np.zeros(n)
    keep[[0, 1, n - 2, n - 1]] = 1.0
    return (sparse.diags(keep) @ second + fourth).tocsr()


def planar_operator(L: np.ndarray, lam, psi) -> np.ndarray:
    """``Op`` of the planar space ``(B11, B12, B22, B33)``, blocks ``(nx, 4, 4)``, 1/s.

    The same operator as the generic construction of :meth:`LinearisedTheta._operator`
    (tested against it), written out entry by entry because it is on the hot path.
    """
    rates = PlanarRates.of(L)  # D33: the hoop rate (zero in planar flow)
    d11, d12, d22, d33, w = rates.d11, rates.d12, rates.d22, rates.d33, rates.w
    c = psi * rates.dev_norm / 3.0
    blocks = np.zeros((L.shape[0], 4, 4))
    blocks[:, 0, 0] = 2 * lam * d11
    blocks[:, 0, 1] = 2 * lam * d12 + 2 * w
    blocks[:, 1, 0] = lam * d12 - w
    blocks[:, 1, 1] = lam * (d11 + d22)
    blocks[:, 1, 2] = lam * d12 + w
    blocks[:, 2, 1] = 2 * lam * d12 - 2 * w
    blocks[:, 2, 2] = 2 * lam * d22
    blocks[:, 3, 3] = 2 * lam * d33
    trace_rows = np.array([0, 2, 3])
    blocks[:, trace_rows[:, None], trace_rows[None, :]] += c[:, None, None]
    return blocks


def planar_growth_bound(L: np.ndarray, lam, psi) -> np.ndarray:
    """Bound ``(nx,)``, 1/s, of the real parts of the eigenvalues of the planar ``Op``.

    The logarithmic norm: ``2 lambda_max(lam D)`` (over the in-plane eigenvalues of D and
    the out-of-plane D33) for ``B -> M B + B M^T``, plus ``max(3 c, 0)`` for the trace term.
    """
    rates = PlanarRates.of(L)
    d11, d12, d22, d33 = rates.d11, rates.d12, rates.d22, rates.d33
    half_trace = 0.5 * (d11 + d22)
    radius = np.sqrt((0.5 * (d11 - d22)) ** 2 + d12**2)
    dev_norm = rates.dev_norm
    extreme = np.maximum(np.maximum(lam * (half_trace + radius), lam * (half_trace - radius)),
                         lam * d33)
    return 2.0 * np.maximum(extreme, 0.0) + np.maximum(psi * dev_norm, 0.0)


@dataclass(frozen=True)
class LinearisedState:
    """What a linearised march keeps from step to step (:meth:`LinearisedTheta.init`).

    Attributes:
        dx: ``(nx, nx)`` matrix of the advection's d/dx, 1/mm (order ``x_order``).
        solver: the row systems' banded solver.
        basis: ``(m, 3, 3)`` tensors of the space's unit states; trace_weights: ``(m,)``
            their traces (``tr A = s . trace_weights``).
        planar: the planar space (closed-form operators).
        end_operator: for a law that does not depend on A, ``((lam, psi), blocks)`` with the
            operator ``inv_v Op`` ``(nx, m, m)`` of the row the last step landed on, which is
            the next step's start row; None otherwise.
    """

    dx: sparse.csr_matrix
    solver: BandedRowSolver
    basis: np.ndarray
    trace_weights: np.ndarray
    planar: bool
    end_operator: tuple[tuple[float, float], np.ndarray] | None = None


class LinearisedTheta(Scheme[LinearisedState]):
    """Theta-method on the linearised variable ``B``; see the module docstring.

    Args:
        x_order: order of the x-derivative of the advection term, 2 or 4.
    """

    theta: ClassVar[float] = 1.0
    implicit = True

    def __init__(self, x_order: int = 2) -> None:
        if x_order not in (2, 4):
            raise ConfigError(f"x_order must be 2 or 4, got {x_order!r}")
        self.x_order = int(x_order)

    def options(self) -> dict[str, float]:
        return {"theta": self.theta, "x_order": self.x_order}

    def init(self, problem: RowProblem, h: float) -> LinearisedState:
        space = problem.space
        dx = x_derivative_matrix(problem.nx, problem.dx, self.x_order)
        basis = space.unpack(np.eye(space.m))
        return LinearisedState(dx=dx, solver=BandedRowSolver(dx, space.m), basis=basis,
                               trace_weights=np.trace(basis, axis1=-2, axis2=-1),
                               planar=isinstance(space, PlanarSpace))

    def _operator(self, state: LinearisedState, problem: RowProblem, row: RowCoefficients,
                  lam: Parameters, psi: Parameters, frozen: np.ndarray | None = None
                  ) -> np.ndarray:
        """``inv_v Op`` as node blocks ``(nx, m, m)`` (output, input component), 1/mm;
        with another closure than the quadratic one, its term frozen at the states
        ``frozen`` ``(nx, m)`` joins Op
        (:func:`~orientflow.schemes.closure_space.frozen_operator`)."""
        if state.planar:
            blocks = planar_operator(row.L, np.asarray(lam, float), np.asarray(psi, float))
            blocks *= row.inv_v[:, None, None]
        else:
            blocks = self._generic_operator(state, problem, row, lam, psi)
        closed_space = closed(problem.space)
        if closed_space is not None and frozen is not None:
            blocks += (frozen_operator(closed_space, frozen, sym(row.L), lam)
                       * row.inv_v[:, None, None])
        return blocks

    @staticmethod
    def _generic_operator(state: LinearisedState, problem: RowProblem, row: RowCoefficients,
                          lam: Parameters, psi: Parameters) -> np.ndarray:
        """``inv_v Op`` for any space, from the images of the space's basis tensors."""
        L = row.L
        D = sym(L)
        lam = np.asarray(lam, float)
        psi = np.asarray(psi, float)
        lam_nodes = lam[..., None, None] if lam.ndim else lam
        M = L - D + lam_nodes * D  # W + lam D
        c = psi * deviatoric_norm(D) / 3.0
        ME = np.einsum("nab,kbc->nkac", M * row.inv_v[:, None, None], state.basis)
        images = ME + np.swapaxes(ME, -1, -2)
        diagonal = np.arange(3)
        images[..., diagonal, diagonal] += ((c * row.inv_v)[:, None]
                                            * state.trace_weights)[..., None]
        return np.swapaxes(problem.space.pack(images), -1, -2)

    def _theta_step(self, state: LinearisedState, s_old: np.ndarray, row_old: RowCoefficients,
                    row_new: RowCoefficients, h: float, operator_old: np.ndarray,
                    operator_new: np.ndarray) -> tuple[np.ndarray, int]:
        """``(A_new, LAPACK info)`` of one unshifted theta step in B (see ``_normalised``)."""
        theta = self.theta
        advection = (row_old.u * row_old.inv_v)[:, None] * (state.dx @ s_old)
        slope = np.einsum("npq,nq->np", operator_old, s_old) - advection
        rhs = s_old + (1.0 - theta) * h * slope
        blocks = np.eye(s_old.shape[1]) - theta * h * operator_new
        coupling = theta * h * row_new.u * row_new.inv_v
        B, info = state.solver.solve(blocks, coupling, rhs)
        return self._normalised(state, B), info

    def _backward_euler_step(self, state: LinearisedState, s_old: np.ndarray,
                             row_new: RowCoefficients, h: float, operator: np.ndarray,
                             lam: Parameters, psi: Parameters) -> tuple[np.ndarray, int]:
        """``(A_new, LAPACK info)`` of the shifted backward-Euler step (see ``_shift``)."""
        sigma = self._shift(state, operator, s_old, row_new, h, lam, psi)
        m = s_old.shape[1]
        blocks = np.eye(m) - h * operator
        diagonal = np.arange(m)
        blocks[:, diagonal, diagonal] -= h * sigma[:, None]
        B, info = state.solver.solve(blocks, h * row_new.u * row_new.inv_v, s_old)
        return self._normalised(state, B), info

    def _shift(self, state: LinearisedState, operator: np.ndarray, s_old: np.ndarray,
               row: RowCoefficients, h: float, lam: Parameters, psi: Parameters
               ) -> np.ndarray:
        """Per-node scalar ``sigma`` (1/mm) added to the operator of a backward-Euler step.

        A scalar field added to the operator rescales B along streamlines and leaves A
        unchanged, so sigma is free.  It is ``-d tr(B)/dy`` at ``B = A_old`` (B's trace then
        stays near 1, and the step matches backward Euler on A to leading order), capped so
        that ``h`` times the bound of the shifted operator's growth rate stays at or below
        1/2: backward Euler's amplification ``1 / (1 - h rate)`` then stays positive and
        at most 2 (unshifted it flips the sign of B once ``h`` times the rate reaches 1, as
        it did just above the outlet).
        """
        trace_rate = np.einsum("npq,nq->np", operator, s_old) @ state.trace_weights
        bound = self._growth_bound(state, row, lam, psi) * row.inv_v
        return np.minimum(-trace_rate, 0.5 / h - bound)

    @staticmethod
    def _growth_bound(state: LinearisedState, row: RowCoefficients, lam: Parameters,
                      psi: Parameters) -> np.ndarray:
        lam, psi = np.asarray(lam, float), np.asarray(psi, float)
        if state.planar:
            return planar_growth_bound(row.L, lam, psi)
        D = sym(row.L)
        lam_nodes = lam[..., None, None] if lam.ndim else lam
        return (2.0 * np.maximum(np.linalg.eigvalsh(lam_nodes * D)[..., -1], 0.0)
                + np.maximum(psi * deviatoric_norm(D), 0.0))

    @staticmethod
    def _normalised(state: LinearisedState, B: np.ndarray) -> np.ndarray:
        """``A = B / tr B``; NaN rows where ``tr B <= 0``."""
        trace = B @ state.trace_weights
        # A non-positive trace means B left the cone of realisable tensors: report it as a
        # non-finite state, which the driver treats as divergence.
        scale = np.where(trace > 0.0, 1.0 / np.where(trace > 0.0, trace, 1.0), np.nan)
        return B * scale[:, None]

    def step(self, problem: RowProblem, s_old: np.ndarray, old: PreparedRow,
             new: PreparedRow, h: float, state: LinearisedState
             ) -> tuple[StepResult, LinearisedState]:
        row_old, row_new = old.coefficients, new.coefficients
        # A law that depends on A, and another closure's term (section 11 of
        # docs/model.md), are frozen at the start (backward Euler) or at the forward-Euler
        # midpoint (Crank-Nicolson); with a closure the operator depends on the step.
        closure_frozen = closed(problem.space) is not None
        predicted = s_old
        if self.theta != 1.0 and (problem.law.depends_on_A or closure_frozen):
            predicted = s_old + 0.5 * h * problem.G(s_old, *old)
        lam, psi = problem.parameters(predicted if problem.law.depends_on_A else s_old)
        frozen = predicted if closure_frozen else None
        constant = np.ndim(lam) == 0 and np.ndim(psi) == 0 and frozen is None
        key = (float(lam), float(psi)) if constant else None
        operator_new = self._operator(state, problem, row_new, lam, psi, frozen)
        solves = 1
        if self.theta == 1.0:
            s, info = self._backward_euler_step(state, s_old, row_new, h, operator_new, lam,
                                                psi)
        else:
            # The start row is the row the last step landed on: reuse its operator.
            remembered = state.end_operator
            operator_old = (remembered[1] if remembered is not None and remembered[0] == key
                            else self._operator(state, problem, row_old, lam, psi, frozen))
            s, info = self._theta_step(state, s_old, row_old, row_new, h, operator_old,
                                       operator_new)
            if info != 0 or not self._realisable(state, problem, s):
                # Crank-Nicolson is not L-stable: where h times a decay rate is large (rows
                # just above the outlet) its amplification tends to -1 and can flip a
                # component of B.  Such a step is redone with the shifted backward Euler.
                s, info = self._backward_euler_step(state, s_old, row_new, h, operator_new,
                                                    lam, psi)
                solves = 2
        state = replace(state, end_operator=(key, operator_new) if key is not None else None)
        if info != 0:
            return (StepResult(s_old.copy(), solves, False,
                               f"singular linear system (info {info})"), state)
        return StepResult(s, solves), state

    @staticmethod
    def _realisable(state: LinearisedState, problem: RowProblem, s: np.ndarray) -> bool:
        """All of the row's tensors have non-negative eigenvalues (and are finite).

        Any negative eigenvalue triggers the fallback, even where the start state already
        had one (a law with psi < 0 drives the model itself out of the cone): the stress
        matrix showed that exempting such nodes lets Crank-Nicolson diverge there.
        """
        if not np.all(np.isfinite(s)):
            return False
        if state.planar:
            a, b, c, e = s.T
            in_plane_min = 0.5 * (a + c) - np.sqrt((0.5 * (a - c)) ** 2 + b**2)
            return bool(min(in_plane_min.min(), e.min()) >= -1e-12)
        return bool(np.linalg.eigvalsh(problem.space.unpack(s))[:, 0].min() >= -1e-12)


class ImplicitLinear(LinearisedTheta, name="implicit_linear", order=1, theta=1.0):
    """Backward Euler on the linearised variable B: one banded solve per step."""


class CrankNicolsonLinear(LinearisedTheta, name="crank_nicolson_linear", order=2, theta=0.5):
    """Crank-Nicolson on the linearised variable B: one banded solve per step, second order."""
