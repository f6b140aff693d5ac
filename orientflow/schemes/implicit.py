"""Theta-method marches solved by Newton's method with banded linear solves.

``s_new - s_old = h [theta G(s_new) + (1 - theta) G(s_old)]``: theta = 1 is backward Euler
(the thesis's implicit scheme, eq. 3.9), theta = 1/2 is the trapezoidal rule
(Crank-Nicolson, second order in y).  Each Newton iteration uses the exact Jacobian of the
quadratic model (plus one-sided differences of the law where it depends on A) and one banded
solve; iterations start from the forward-Euler predictor.
"""

from __future__ import annotations

import numpy as np

from orientflow.schemes.base import Scheme, StepResult


class Theta(Scheme):
    """Theta-method with Newton iterations; see the module docstring.

    Args:
        tol: Newton stops when the largest update is below ``tol`` (A is O(1)).
        max_iterations: Newton iterations before the step is declared not converged.
    """

    theta: float = 1.0
    implicit = True

    def __init__(self, tol: float = 1e-10, max_iterations: int = 20) -> None:
        self.tol, self.max_iterations = float(tol), int(max_iterations)

    def options(self) -> dict:
        return {"tol": self.tol, "max_iterations": self.max_iterations, "theta": self.theta}

    def step(self, problem, s_old, old, new, h):
        slope_old = problem.G(s_old, *old)
        explicit_part = s_old + (1.0 - self.theta) * h * slope_old
        s = s_old + h * slope_old
        if not np.all(np.isfinite(s)):
            s = s_old.copy()
        row, _ = new
        identity = np.eye(problem.m)
        coupling = self.theta * h * row.u * row.inv_v
        for iteration in range(1, self.max_iterations + 1):
            slope, jacobian = problem.G_and_jacobian(s, *new)
            residual = s - explicit_part - self.theta * h * slope
            update, info = problem.solve(identity - self.theta * h * jacobian, coupling, residual)
            if info != 0 or not np.all(np.isfinite(update)):
                return StepResult(s, iteration, False, f"singular Newton system (info {info})")
            s = s - update
            if np.abs(update).max() <= self.tol:
                return StepResult(s, iteration)
        return StepResult(s, self.max_iterations, False,
                          f"Newton did not converge in {self.max_iterations} iterations "
                          f"(last update {np.abs(update).max():.2e})")


class Implicit(Theta):
    """Backward Euler in y (thesis eq. 3.9), first order, L-stable."""

    name = "implicit"
    order = 1
    theta = 1.0


class CrankNicolson(Theta):
    """Trapezoidal rule in y (Crank-Nicolson), second order, A-stable."""

    name = "crank_nicolson"
    order = 2
    theta = 0.5
