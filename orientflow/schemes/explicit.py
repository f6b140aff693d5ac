"""Forward Euler in y with central differences in x (thesis eq. 3.8), and Heun's method."""

from __future__ import annotations

import numpy as np

from orientflow.schemes.base import StatelessScheme, StepResult
from orientflow.schemes.problem import RowProblem
from orientflow.schemes.spaces import PreparedRow


class Explicit(StatelessScheme):
    """``s_new = s_old + h G(s_old)``: the thesis's explicit march (FTCS for the advection).

    First order in y; unstable for advection-dominated rows unless the psi term damps enough.
    """

    name = "explicit"
    order = 1
    kernel = "explicit"

    def step(self, problem: RowProblem, s_old: np.ndarray, old: PreparedRow,
             new: PreparedRow, h: float, state: None) -> tuple[StepResult, None]:
        return StepResult(s_old + h * problem.G(s_old, *old)), None


class Heun(StatelessScheme):
    """Explicit trapezoidal rule (RK2): predictor Euler, corrector averages both slopes.

    Second order in y; its stability region covers part of the imaginary axis, unlike
    forward Euler, so it tolerates small Courant numbers without relying on psi's damping.
    """

    name = "heun"
    order = 2

    def step(self, problem: RowProblem, s_old: np.ndarray, old: PreparedRow,
             new: PreparedRow, h: float, state: None) -> tuple[StepResult, None]:
        slope_old = problem.G(s_old, *old)
        predicted = s_old + h * slope_old
        return StepResult(s_old + 0.5 * h * (slope_old + problem.G(predicted, *new))), None
