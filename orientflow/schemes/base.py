"""The step contract every marching scheme follows.

A scheme advances the packed state of one row by a step ``h`` (mm) in y, from the
coefficients of the row it starts on to those of the row it lands on.  It knows nothing of
scenes, masks or failure policy: the driver (:mod:`orientflow.schemes.march`) owns those.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from orientflow.schemes.problem import RowProblem
from orientflow.schemes.spaces import RowCoefficients


@dataclass
class StepResult:
    """What one step returns.

    Attributes:
        s: new state ``(nx, m)``.
        iterations: nonlinear iterations used (0 for explicit schemes).
        converged: False if the nonlinear solve did not meet its tolerance.
        message: why it did not converge, if it did not.
        column: the column where the failed solve was worst (-1 if unknown).
    """

    s: np.ndarray
    iterations: int = 0
    converged: bool = True
    message: str = ""
    column: int = -1


class Scheme:
    """Base class: ``step(problem, s_old, old, new, h) -> StepResult``.

    ``old`` and ``new`` are ``(RowCoefficients, prepared)`` pairs of the start and end rows,
    ``prepared`` being what :meth:`prepare` returned for that row.
    """

    name: ClassVar[str] = ""
    order: ClassVar[int] = 1
    implicit: ClassVar[bool] = False

    def prepare(self, problem: RowProblem, row: RowCoefficients, h: float) -> object:
        """Per-row quantities that ``step`` receives as ``prepared``; default the problem's.

        Vectorised over any leading axes of the row's arrays (the driver prepares many rows
        in one call); ``h`` is the step in y, mm.  Every array attribute of the result must
        have those leading axes (the driver slices them per row).
        """
        return problem.prepare(row)

    def step(self, problem: RowProblem, s_old: np.ndarray,
             old: tuple[RowCoefficients, object], new: tuple[RowCoefficients, object],
             h: float) -> StepResult:
        raise NotImplementedError

    def options(self) -> dict:
        """The scheme's settings, for artifacts."""
        return {}

    def compiled_step(self) -> tuple | None:
        """The compiled batch step of this scheme on the planar space, or None: then the
        driver marches with ``step``.

        A tuple of stage kernels with the signature of
        :func:`orientflow.schemes.kernels_explicit.explicit_step` (the last stage returns the
        count of diverged problems, the others 0); the driver evaluates a law that depends on
        A before each stage at that stage's input states.  See
        :mod:`orientflow.schemes.kernels`.
        """
        return None
