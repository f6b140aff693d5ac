"""What a fit returns (:class:`FitResult`), the status codes of its evaluations, and the
Markdown cells the fitting layer's tables share."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

# The history's status codes are part of a FitResult's meaning: re-exported from here.
from orientflow.fitting.status import (
    CONSTRAINT_VIOLATED,
    LAW_REJECTED,
    NON_FINITE,
    NON_REALISABLE,
    OK,
    SOLVER_FAILED,
    STATUS_NAMES,
)
from orientflow.laws.base import Law

if TYPE_CHECKING:
    from orientflow.fitting.uncertainty.bootstrap import Bootstrap
    from orientflow.fitting.uncertainty.local import LocalUncertainty
    from orientflow.fitting.uncertainty.profiles import Profile

__all__ = ["CONSTRAINT_VIOLATED", "LAW_REJECTED", "NON_FINITE", "NON_REALISABLE", "OK",
           "SOLVER_FAILED", "STATUS_NAMES", "FitResult", "markdown_row", "parameter_cells"]




@dataclass
class FitResult:
    """The outcome of :func:`fit`.

    Attributes:
        best_law: the law at the best evaluated parameters.
        best_value: its objective.
        history: one row per evaluation, in evaluation order: ``"parameters"``
            ``(n_eval, n_par)`` (all of the law's parameters, ``parameter_names`` order),
            ``"objective"`` ``(n_eval,)`` (penalties included), ``"per_scene"``
            ``(n_eval, n_scenes)`` the objective per scene (NaN where that scene failed),
            ``"scene_status"`` ``(n_eval, n_scenes)``, ``"status"`` ``(n_eval,)`` int (0 ok,
            else the first failing scene's code, see ``STATUS_NAMES``), ``"time_s"``
            ``(n_eval,)`` solve + score time summed over scenes (s), ``"best_objective"``
            ``(n_eval,)`` running minimum, ``"constraint_violation"`` ``(n_eval,)``.
        parameter_names: the law's parameter names.
        free_parameters: the names that were fitted (the others were held).
        n_evaluations, n_failures: evaluations made and how many had a non-zero status.
        wall_time_s: fit wall time, s.
        optimizer_name, optimizer_options: what minimised.
        objective, reduce, constraints: the objective's definition.
        scene_names: the scenes fitted, ``per_scene`` column order.
        start_value: objective at the start point.
        stop_reason: why the optimizer stopped.
        failures: log lines of failed evaluations (the first 100).
        status_names: meaning of the status codes in the history.
        uncertainty: the local uncertainty at the best point (None: not computed).
        profiles, bootstrap: the global checks run after the fit, if any.
        inlet_fraction: how the inlets' out-of-plane fractions were treated (``"fit"``,
            ``"fixed"``, ``"profile"``); ``inlet_fractions``: the fitted ones by scene name
            (their standard errors are in ``uncertainty``, as ``f_inlet[<scene>]``, and in
            ``inlet_fraction_standard_errors`` by scene name).
        optimizer_report: what the optimizer reports beyond ``stop_reason`` (least squares:
            iterations, Jacobian evaluations, termination, local fits, distinct minima).
        n_solves: scene solves made (remembered solves are not repeated).
        warnings: what a user must know about the fit (e.g. a fraction at its bound).
    """

    best_law: Law
    best_value: float
    history: dict[str, np.ndarray]
    parameter_names: list[str]
    free_parameters: list[str]
    n_evaluations: int
    n_failures: int
    wall_time_s: float
    optimizer_name: str
    optimizer_options: dict[str, Any] = field(default_factory=dict)
    objective: str = "err"
    reduce: str = "mean"
    constraints: str = "none"
    scene_names: list[str] = field(default_factory=list)
    start_value: float = float("nan")
    stop_reason: str = ""
    failures: list[str] = field(default_factory=list)
    status_names: dict[int, str] = field(default_factory=lambda: dict(STATUS_NAMES))
    uncertainty: LocalUncertainty | None = None
    # The global checks run after the fit (orientflow.fitting.uncertainty): profiles, bootstrap.
    profiles: list[Profile] = field(default_factory=list)
    bootstrap: Bootstrap | None = None
    inlet_fraction: str = "fixed"
    inlet_fractions: dict[str, float] = field(default_factory=dict)
    inlet_fraction_standard_errors: dict[str, float] = field(default_factory=dict)
    optimizer_report: dict[str, Any] = field(default_factory=dict)
    n_solves: int = 0
    warnings: list[str] = field(default_factory=list)

    @property
    def best_parameters(self) -> dict[str, float]:
        return dict(self.best_law.values)

    @property
    def best_violation(self) -> float:
        """The eq. 3.20 violation of the best evaluation (0: inside, or not recorded), so
        that its ``best_value`` can be read as penalised or not."""
        objective = np.asarray(self.history.get("objective", ()))
        rows = np.flatnonzero(objective == self.best_value)
        violation = np.asarray(self.history.get("constraint_violation", ()))
        return float(violation[rows[0]]) if rows.size and rows[0] < violation.size else 0.0

    def scalars(self) -> dict[str, float | int | str]:
        """Flat summary for the run's scalars: ``fit_<name>`` for every fitted parameter."""
        out: dict[str, float | int | str] = {
            "fit_best_value": self.best_value, "fit_start_value": self.start_value,
            "fit_n_evaluations": self.n_evaluations, "fit_n_failures": self.n_failures,
            "fit_wall_time_s": self.wall_time_s, "fit_optimizer": self.optimizer_name,
            "fit_objective": f"{self.reduce} {self.objective}", "fit_stop_reason":
            self.stop_reason,
        }
        out.update({f"fit_{name}": value for name, value in self.best_law.values.items()})
        out.update({f"fit_inlet_fraction[{name}]": value
                    for name, value in self.inlet_fractions.items()})
        return out


def markdown_row(title: str, cells: Sequence[str]) -> str:
    """One row of a Markdown table: ``| title | cell | ... |``."""
    return f"| {title} | " + " | ".join(cells) + " |"


def parameter_cells(values: Mapping[str, float], names: Sequence[str]) -> list[str]:
    """A law's parameter values in ``names`` order, to 5 significant digits (table cells)."""
    return [f"{values[name]:.5g}" for name in names]
