"""Theta-method marches solved by Newton's method with banded linear solves.

``s_new - s_old = h [theta G(s_new) + (1 - theta) G(s_old)]``: theta = 1 is backward Euler
(the thesis's implicit scheme, eq. 3.9), theta = 1/2 is the trapezoidal rule
(Crank-Nicolson, second order in y).  Each row's system is solved by a simplified Newton
iteration: the Jacobian (exact for the quadratic model, plus one-sided differences of the
law where it depends on A) is factorised once per step at the forward-Euler predictor and
reused, and refreshed only if the iteration contracts slowly.  Iteration stops when the
estimated remaining error ``rate / (1 - rate) |update|`` (rate = ratio of successive updates,
the classical estimate for a linearly convergent iteration) is below ``tol``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from orientflow.errors import ConfigError
from orientflow.schemes.banded import Factors
from orientflow.schemes.base import Scheme, StepResult
from orientflow.schemes.problem import RowProblem
from orientflow.schemes.spaces import PreparedRow

# A contraction rate above this means the frozen Jacobian is too far from the current one.
_REFRESH_RATE = 0.1


def _worst_column(update: np.ndarray) -> int:
    """Column of the largest (or first non-finite) Newton update of a row ``(nx, m)``."""
    return int(np.argmax(np.nan_to_num(np.abs(update), nan=np.inf).max(axis=1)))


@dataclass(frozen=True)
class NewtonMemory:
    """What a converged theta step leaves the next one, for its predictor (1/mm each).

    Attributes:
        slope: ``G`` at the state the step returned, ``(nx, m)``: for backward Euler exactly
            ``(s_new - s_old) / h``, free; None for other theta (computed when needed).
        start_slope: ``G`` at the step's start state, ``(nx, m)``.
    """

    slope: np.ndarray | None
    start_slope: np.ndarray


class Theta(Scheme[NewtonMemory | None]):
    """Theta-method with simplified-Newton iterations; see the module docstring.

    Its state is the :class:`NewtonMemory` of the last step when that step converged, else
    None: the two slopes extrapolate the next step's predictor.

    Args:
        tol: bound on the estimated error of the row's solution in each component of A
            (A is O(1); the schemes' discretisation errors are ~1e-4 to 1e-6 on thesis grids).
        max_iterations: Newton iterations before the step is declared not converged.
    """

    theta: ClassVar[float] = 1.0
    implicit = True

    def __init__(self, tol: float = 1e-10, max_iterations: int = 20) -> None:
        # A tolerance <= 0 or no iteration would fail every step and mask the whole scene.
        if not (isinstance(tol, (int, float)) and np.isfinite(tol) and tol > 0):
            raise ConfigError(f"scheme tol must be a finite number > 0, got {tol!r}")
        if not (isinstance(max_iterations, (int, float)) and np.isfinite(max_iterations)
                and max_iterations == int(max_iterations) and 1 <= max_iterations <= 10_000):
            raise ConfigError(f"scheme max_iterations must be an integer in [1, 10000], got "
                              f"{max_iterations!r}")
        self.tol, self.max_iterations = float(tol), int(max_iterations)

    def options(self) -> dict[str, float]:
        return {"tol": self.tol, "max_iterations": self.max_iterations, "theta": self.theta}

    def init(self, problem: RowProblem, h: float) -> NewtonMemory | None:
        return None

    def restart(self, problem: RowProblem, h: float, state: NewtonMemory | None
                ) -> NewtonMemory | None:
        """None: the predictor starts again from forward Euler (as it always has at the
        grid rows of a march with substeps; carrying the memory over would be as valid, and
        would change results in their last digits)."""
        return None

    def step(self, problem: RowProblem, s_old: np.ndarray, old: PreparedRow,
             new: PreparedRow, h: float, state: NewtonMemory | None
             ) -> tuple[StepResult, NewtonMemory | None]:
        result, memory = self._newton(problem, s_old, old, new, h, state, predict=True)
        if result.converged and np.abs(result.s).max() <= 1.0 + 1e-9:
            return result, memory
        # Where h |G| is large (rows just above the outlet, extreme r_g) the extrapolated
        # predictor can start Newton in the basin of a spurious root (|A| >> 1) or of
        # divergence; the start row's state is a safe start (stress matrix, issue 6).  It
        # reuses the memory of the step before only if the first attempt left none.
        retry, retry_memory = self._newton(problem, s_old, old, new, h,
                                           None if result.converged else state, predict=False)
        retry.iterations += result.iterations
        return (retry, retry_memory) if retry.converged else (result, memory)

    def _newton(self, problem: RowProblem, s_old: np.ndarray, old: PreparedRow,
                new: PreparedRow, h: float, memory: NewtonMemory | None, predict: bool
                ) -> tuple[StepResult, NewtonMemory | None]:
        """One Newton solve of the step, and the memory it leaves (None unless converged)."""
        theta_h = self.theta * h
        slope_old = memory.slope if memory is not None else None
        slope_before = memory.start_slope if memory is not None else None
        if slope_old is None:
            slope_old = problem.G(s_old, *old)
        explicit_part = s_old + (h - theta_h) * slope_old if self.theta < 1.0 else s_old
        # Predictor: the scheme with G(s_new) extrapolated linearly from the last two rows
        # (third-order accurate locally), or forward Euler on the first step.
        if not predict:
            s = s_old.copy()
        elif slope_before is None:
            s = s_old + h * slope_old
        else:
            s = s_old + h * ((1.0 + self.theta) * slope_old - self.theta * slope_before)
        if not np.all(np.isfinite(s)):
            s = s_old.copy()
        row = new.coefficients
        coupling = theta_h * row.u * row.inv_v
        identity = np.eye(problem.m)
        factors: Factors | None = None
        previous = np.inf
        size = np.inf
        update = np.zeros_like(s)
        for iteration in range(1, self.max_iterations + 1):
            if factors is None:
                slope, jacobian = problem.G_and_jacobian(s, *new)
                residual = s - explicit_part - theta_h * slope
                factors, update = problem.factorize_and_solve(
                    identity - theta_h * jacobian, coupling, residual)
                if factors[2] != 0:
                    return StepResult(s, iteration, False,
                                      f"singular Newton system (LAPACK info {factors[2]})",
                                      max(int(factors[2]) - 1, -1) // problem.m), None
                previous = np.inf
            else:
                slope = problem.G(s, *new)
                residual = s - explicit_part - theta_h * slope
                update = problem.solve_factorized(factors, residual)
            s = s - update
            size = float(np.abs(update).max())
            if not np.isfinite(size):
                return StepResult(s, iteration, False, "non-finite Newton update",
                                  _worst_column(update)), None
            if size <= self.tol:
                return self._converged(s, s_old, h, slope_old, iteration)
            if np.isfinite(previous):
                rate = size / previous
                if rate < 1.0 and rate / (1.0 - rate) * size <= self.tol:
                    return self._converged(s, s_old, h, slope_old, iteration)
                if rate > _REFRESH_RATE:
                    factors = None
            previous = size
        return StepResult(s, self.max_iterations, False,
                          f"Newton did not converge in {self.max_iterations} iterations "
                          f"(last update {size:.2e})", _worst_column(update)), None

    def _converged(self, s: np.ndarray, s_old: np.ndarray, h: float, slope_old: np.ndarray,
                   iteration: int) -> tuple[StepResult, NewtonMemory]:
        slope_new = (s - s_old) / h if self.theta == 1.0 else None
        return StepResult(s, iteration), NewtonMemory(slope_new, slope_old)


class Implicit(Theta, name="implicit", order=1, theta=1.0):
    """Backward Euler in y (thesis eq. 3.9), first order, L-stable."""


class CrankNicolson(Theta, name="crank_nicolson", order=2, theta=0.5):
    """Trapezoidal rule in y (Crank-Nicolson), second order, A-stable."""
