"""The step contract every marching scheme follows.

A scheme advances the packed state of one row by a step ``h`` (mm) in y, from the
coefficients of the row it starts on to those of the row it lands on.  It knows nothing of
scenes, masks or failure policy: the driver (:mod:`orientflow.schemes.march`) owns those.

What a scheme carries from one step to the next is passed explicitly, as in diffrax: the
driver calls ``state = scheme.init(problem, h)`` when a march starts and then
``result, state = scheme.step(problem, s_old, old, new, h, state)`` for every step, so a
scheme instance holds only its settings and can serve any number of solves (a fit shares
one).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar, Generic, TypeVar

import numpy as np

from orientflow.schemes import kernels
from orientflow.schemes.problem import RowProblem
from orientflow.schemes.spaces import PreparedRow, RowCoefficients, RowData

StateT = TypeVar("StateT")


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


class Scheme(ABC, Generic[StateT]):
    """Abstract base class of a marching scheme; ``StateT`` is what it carries between steps.

    To write a scheme, subclass :class:`StatelessScheme` (nothing carried from step to step)
    or ``Scheme[YourState]`` and set or implement:

    - ``name``: the name ``scheme=...`` selects it by (add the class to
      :data:`orientflow.schemes.registry.SCHEMES`); ``order`` (in y) and ``implicit``.
    - :meth:`step` ``(problem, s_old, old, new, h, state) -> (StepResult, state)``: the new
      state ``(nx, m)`` of the row ``new`` from ``s_old`` on the row ``old``, ``h`` mm above.
      ``old`` and ``new`` are :class:`~orientflow.schemes.spaces.PreparedRow` pairs
      ``(coefficients, data)``, ``data`` what :meth:`prepare` returned for that row;
      ``problem`` (:class:`~orientflow.schemes.problem.RowProblem`) evaluates the model
      (``problem.G(s, *row)``, its Jacobian, the law's parameters) and solves banded row
      systems.  Return a :class:`StepResult` with ``converged=False`` (and a message)
      rather than raising when a nonlinear solve fails: the driver applies the failure policy.
    - :meth:`init` ``(problem, h) -> state`` (not for a :class:`StatelessScheme`): the state
      the first step of a march receives, e.g. the row matrices' layout or what a predictor
      remembers.  The driver passes each step's returned state to the next step.
    - optionally :meth:`restart` (what to keep when the next step starts on re-prepared row
      data), :meth:`prepare` (per-row data other than the state space's), :meth:`options`
      (settings recorded in artifacts); :attr:`kernel` names compiled code, if any.

    The constructor takes the scheme's options as keyword arguments (``scheme.<option>=...``).
    """

    name: ClassVar[str] = ""
    order: ClassVar[int] = 1
    implicit: ClassVar[bool] = False
    # The module of orientflow.schemes.kernels with this scheme's compiled step on the planar
    # space (its STAGES and FUSED), or None: the driver then marches with ``step``.
    kernel: ClassVar[str | None] = None

    def __init_subclass__(cls, **class_attributes: Any) -> None:
        """``class Implicit(Theta, name="implicit", order=1, theta=1.0)`` sets those class
        attributes, each one the bases declare (a variant of a scheme in one line)."""
        unknown = sorted(key for key in class_attributes if not hasattr(cls, key))
        if unknown:
            raise TypeError(f"scheme {cls.__name__}: its bases declare no {unknown}")
        super().__init_subclass__()
        for key, value in class_attributes.items():
            setattr(cls, key, value)

    def prepare(self, problem: RowProblem, row: RowCoefficients, h: float) -> RowData:
        """Per-row data that ``step`` receives in ``old.data`` and ``new.data``; default the
        state space's (:meth:`RowProblem.prepare`).

        Vectorised over any leading axes of the row's arrays (the driver prepares many rows
        in one call); ``h`` is the step in y, mm.  Every array attribute of the result must
        have those leading axes (the driver slices them per row).
        """
        return problem.prepare(row)

    @abstractmethod
    def init(self, problem: RowProblem, h: float) -> StateT:
        """The state the first step of a march on ``problem`` with steps ``h`` (mm) gets."""

    @abstractmethod
    def step(self, problem: RowProblem, s_old: np.ndarray, old: PreparedRow,
             new: PreparedRow, h: float, state: StateT) -> tuple[StepResult, StateT]:
        """One step from ``s_old`` ``(nx, m)`` on row ``old`` to row ``new``, ``h`` mm below:
        the :class:`StepResult` and the state the next step receives."""

    def restart(self, problem: RowProblem, h: float, state: StateT) -> StateT:
        """The state for a step whose start row is the row the last step landed on, with its
        data prepared afresh (with ``substeps > 1`` the driver prepares each grid interval's
        rows together, so this happens at every grid row); default ``state`` unchanged."""
        return state

    def options(self) -> dict[str, Any]:
        """The scheme's settings, for artifacts."""
        return {}

    def compiled_step(self) -> kernels.CompiledStep | None:
        """The compiled batch step named by :attr:`kernel`, or None (no kernel, numba absent
        or switched off): then the driver marches with ``step``.  See
        :mod:`orientflow.schemes.kernels`."""
        if self.kernel is None or not kernels.enabled():
            return None
        return kernels.load(self.kernel)


class StatelessScheme(Scheme[None]):
    """A scheme that carries nothing from one step to the next: implement :meth:`step`
    (its ``state`` is None, and it returns None as the next one)."""

    def init(self, problem: RowProblem, h: float) -> None:
        return None
