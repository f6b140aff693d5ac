"""The contract every optimizer follows, and the bookkeeping they share.

An optimizer minimises ``objective(x) -> float`` over the box ``lower <= x <= upper`` from a
start point ``x0``.  It never calls the objective directly: it goes through an
:class:`Evaluations` record, which enforces the evaluation budget and the time limit, keeps
every evaluated point and value in order, and tracks the best one.  So every optimizer returns
the best point it *evaluated* (never an unevaluated mean or simplex centre), and its history is
complete.

Candidates are evaluated in batches: an objective with an ``evaluate_batch(X) -> values``
method (``X`` of shape ``(k, n)``) receives whole batches, which it may evaluate in parallel;
any other callable is called once per point.  Batches are what the algorithm asks for, never
sized by the number of workers, so results do not depend on how many processes evaluate them.

An optimizer that works on the residuals behind the objective (least squares) says so with
``needs_residuals = True``; its objective must then also offer
``evaluate_residuals(X) -> (values, residuals)`` (``residuals`` of shape ``(k, m)``), and may
offer ``residual_difference(a, b)`` for a difference of residual vectors that is not
``a - b`` (an angle modulo its period).
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from orientflow.errors import ConfigError


@dataclass
class OptimizationResult:
    """What an optimizer returns.

    Attributes:
        best_x: the best evaluated point, shape ``(n,)``.
        best_value: the objective there.
        history: ``"x"`` ``(n_eval, n)`` every evaluated point in evaluation order, and
            ``"value"`` ``(n_eval,)`` its objective.
        stop_reason: why the optimizer stopped ("budget", "time limit", "tolerance", or the
            underlying library's message).
        report: what else the optimizer reports (JSON-ready; e.g. iterations, Jacobian
            evaluations, the minima a global phase found).
        best_index: the row of ``history`` that is ``best_x``: the lowest objective value,
            or for an optimizer that minimises another function of the evaluations (least
            squares: the sum of squared residuals, ``Optimizer.best_by = "cost"``) its
            lowest; -1 when nothing was evaluated.
    """

    best_x: np.ndarray
    best_value: float
    history: dict[str, np.ndarray]
    stop_reason: str = ""
    report: dict[str, Any] = field(default_factory=dict)
    best_index: int = -1

    @property
    def n_evaluations(self) -> int:
        return int(self.history["value"].shape[0])


class StopOptimization(Exception):
    """Raised by :class:`Evaluations` when the budget or the time limit is used up."""


class Evaluations:
    """The record of one optimization: budget, time limit, history and best point.

    Args:
        objective: ``f(x) -> float``, optionally with ``evaluate_batch(X) -> values``.
        budget: maximum number of evaluations.
        time_limit_s: no new batch starts after this many seconds (None: no limit).
        n: dimension of x.

    ``costs`` holds, per evaluation, half the sum of squared residuals where the residuals
    were asked for (:meth:`residuals`), NaN elsewhere.
    """

    def __init__(self, objective: Callable[[np.ndarray], float], budget: int,
                 time_limit_s: float | None, n: int) -> None:
        self.objective, self.budget, self.time_limit_s = objective, int(budget), time_limit_s
        self.points: list[np.ndarray] = []
        self.values: list[float] = []
        self.costs: list[float] = []
        self.best_x = np.full(n, np.nan)
        self.best_value = np.inf
        self.start = time.perf_counter()
        self.stop_reason = ""

    @property
    def remaining(self) -> int:
        return self.budget - len(self.values)

    def _admit(self, X: np.ndarray) -> np.ndarray:
        """``X`` as a ``(k, n)`` array cut to the remaining budget; raises
        :class:`StopOptimization` when nothing of the budget or time is left."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        if self.remaining <= 0:
            self.stop_reason = self.stop_reason or "budget"
            raise StopOptimization(self.stop_reason)
        if self.time_limit_s is not None and time.perf_counter() - self.start > self.time_limit_s:
            self.stop_reason = self.stop_reason or "time limit"
            raise StopOptimization(self.stop_reason)
        return X[: self.remaining]

    def _keep(self, X: np.ndarray, values: np.ndarray, costs: np.ndarray | None = None
              ) -> np.ndarray:
        # A non-finite value would poison comparisons; objectives should penalise, not NaN.
        values = np.where(np.isfinite(values), values, np.finfo(float).max)
        costs = np.full(len(values), np.nan) if costs is None else costs
        for x, value, cost in zip(X, values, costs, strict=True):
            self.points.append(x.copy())
            self.values.append(float(value))
            self.costs.append(float(cost))
            if value < self.best_value:
                self.best_x, self.best_value = x.copy(), float(value)
        return values

    def batch(self, X: np.ndarray) -> np.ndarray:
        """Evaluate the rows of ``X`` ``(k, n)`` in order; raises :class:`StopOptimization`
        instead of starting when nothing of the budget or time is left.  A batch larger than
        the remaining budget is cut to it (the caller sees fewer values than rows)."""
        X = self._admit(X)
        batch_evaluate = getattr(self.objective, "evaluate_batch", None)
        if batch_evaluate is not None:
            values = np.asarray(batch_evaluate(X), dtype=float).reshape(len(X))
        else:
            values = np.array([float(self.objective(x)) for x in X])
        return self._keep(X, values)

    def residuals(self, X: np.ndarray) -> np.ndarray:
        """The residual vectors ``(k, m)`` of the rows of ``X`` ``(k, n)``, each evaluation
        recorded with its objective value as by :meth:`batch` (and cut to the budget alike)."""
        X = self._admit(X)
        values, residuals = self.objective.evaluate_residuals(X)  # type: ignore[attr-defined]
        residuals = np.asarray(residuals, dtype=float).reshape(len(X), -1)
        costs = 0.5 * np.sum(residuals ** 2, axis=1)
        self._keep(X, np.asarray(values, dtype=float).reshape(len(X)),
                   np.where(np.isfinite(costs), costs, np.finfo(float).max))
        return residuals

    def difference(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """``a - b`` of residual vectors as the objective defines it."""
        difference = getattr(self.objective, "residual_difference", None)
        return np.asarray(a) - np.asarray(b) if difference is None else difference(a, b)

    def one(self, x: np.ndarray) -> float:
        """Evaluate one point (see :meth:`batch`)."""
        return float(self.batch(np.asarray(x, dtype=float)[None, :])[0])

    def best_index(self, best_by: str = "value") -> int:
        """The evaluation with the lowest objective value (``best_by="value"``) or the
        lowest cost among those with residuals (``"cost"``; the lowest value when none has
        them); -1 when nothing was evaluated."""
        if not self.values:
            return -1
        costs = np.array(self.costs)
        if best_by == "cost" and np.isfinite(costs).any():
            return int(np.nanargmin(costs))
        return int(np.argmin(self.values))

    def result(self, stop_reason: str = "", report: dict[str, Any] | None = None,
               best_by: str = "value") -> OptimizationResult:
        n = self.best_x.shape[0]
        best = self.best_index(best_by)
        return OptimizationResult(
            best_x=self.points[best].copy() if best >= 0 else self.best_x.copy(),
            best_value=float(self.values[best]) if best >= 0 else float(self.best_value),
            history={"x": np.array(self.points).reshape(-1, n), "value": np.array(self.values),
                     "cost": np.array(self.costs)},
            stop_reason=self.stop_reason or stop_reason, report=dict(report or {}),
            best_index=best,
        )


@dataclass
class Box:
    """Map between a parameter box and well-scaled coordinates ``z = (x - x0) / scale``.

    ``scale`` is the box width where both bounds are finite and ``max(|x0|, 1)`` elsewhere,
    so tolerances and step sizes in z are fractions of the parameter ranges.
    """

    x0: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    scale: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        width = self.upper - self.lower
        self.scale = np.where(np.isfinite(width), width, np.maximum(np.abs(self.x0), 1.0))

    def to_z(self, x: np.ndarray) -> np.ndarray:
        return (np.asarray(x) - self.x0) / self.scale

    def to_x(self, z: np.ndarray) -> np.ndarray:
        return np.clip(self.x0 + np.asarray(z) * self.scale, self.lower, self.upper)

    @property
    def z_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.to_z(self.lower), self.to_z(self.upper)


def check_problem(x0: np.ndarray, lower: np.ndarray, upper: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validate a start point and box; returns them as float arrays of shape ``(n,)``."""
    x0, lower, upper = (np.atleast_1d(np.asarray(a, dtype=float)) for a in (x0, lower, upper))
    if not (x0.ndim == 1 and x0.shape == lower.shape == upper.shape and x0.size > 0):
        raise ValueError(f"x0, lower and upper must be 1-D arrays of one length, got shapes "
                         f"{x0.shape}, {lower.shape}, {upper.shape}")
    if not np.all(np.isfinite(x0)):
        raise ValueError(f"the start point x0 must be finite, got {x0}")
    if np.any(lower >= upper) or np.any(np.isnan(lower) | np.isnan(upper)):
        raise ValueError(f"every lower bound must be below its upper bound, got lower={lower}, "
                         f"upper={upper}")
    if np.any(x0 < lower) or np.any(x0 > upper):
        raise ValueError(f"the start point x0={x0} lies outside the bounds [{lower}, {upper}]")
    return x0, lower, upper


class Optimizer(ABC):
    """Base class: ``optimize(objective, x0, lower, upper) -> OptimizationResult``.

    To add an optimizer, subclass it and implement:

    * ``name``: a class attribute, the name of its config (``conf/optimizer/<name>.yaml``,
      whose ``_target_`` is the class) and of ``OPTIMIZERS``;
    * :meth:`_run`: the search.  It asks for objective values only through the
      :class:`Evaluations` it is given (``evaluations.batch(X)`` for a ``(k, n)`` batch,
      which may raise :class:`StopOptimization` when the budget or time limit is used up:
      let it escape), and returns why it stopped;
    * optionally ``__init__`` with its own keyword options (passing the common ones to
      ``super().__init__``) and :meth:`options` returning them too, for the artifacts;
    * optionally ``needs_residuals = True`` to work on residual vectors
      (``evaluations.residuals(X)``, see the module docstring), and anything it wants to
      report beyond the stop reason in ``self.report`` (a dict, reset before each run).

    :meth:`optimize` checks the problem, keeps the history and returns the best evaluated
    point (by ``best_by``); a subclass does not override it.

    Args:
        budget: maximum number of objective evaluations (the start point counts).
        time_limit_s: wall-clock limit in s; checked before each batch (None: none).
        tol: stop when the objective values of the current simplex or population differ by
            at most this much (objective units) ...
        xtol: ... and their points by at most this fraction of each parameter's range.
        seed: random seed (stochastic optimizers only).
        name: accepted so that a config's ``name`` key can be passed through; must be the
            class's own name.
    """

    name: ClassVar[str] = ""
    needs_residuals: ClassVar[bool] = False
    # Which evaluation is the result: the lowest objective value, or ("cost") the lowest
    # half sum of squared residuals, for an optimizer that minimises that instead.
    best_by: ClassVar[str] = "value"

    def __init__(self, budget: int = 300, time_limit_s: float | None = None, tol: float = 1e-4,
                 xtol: float = 1e-4, seed: int = 0, name: str | None = None) -> None:
        if name is not None and name != self.name:
            raise ConfigError(f"optimizer name {name!r} does not match {type(self).__name__}, "
                             f"whose name is {self.name!r}")
        if int(budget) < 1:
            raise ConfigError(f"optimizer budget must be a positive number of evaluations, "
                             f"got {budget!r}")
        if time_limit_s is not None and not float(time_limit_s) > 0:
            raise ConfigError(f"optimizer time_limit_s must be positive or None, got "
                             f"{time_limit_s!r}")
        if not (float(tol) >= 0 and float(xtol) >= 0):
            raise ConfigError(f"optimizer tol and xtol must be >= 0, got {tol!r} and {xtol!r}")
        self.budget = int(budget)
        self.time_limit_s = None if time_limit_s is None else float(time_limit_s)
        self.tol, self.xtol, self.seed = float(tol), float(xtol), int(seed)
        self.report: dict[str, Any] = {}

    def optimize(self, objective: Callable[[np.ndarray], float], x0: np.ndarray,
                 lower: np.ndarray, upper: np.ndarray) -> OptimizationResult:
        """Minimise ``objective`` over ``lower <= x <= upper`` starting from ``x0``.

        Args:
            objective: ``f(x) -> float`` for x of shape ``(n,)``; may also provide
                ``evaluate_batch(X) -> values`` for ``X`` of shape ``(k, n)``.
            x0, lower, upper: start point and bounds, shape ``(n,)``; bounds may be infinite
                where the optimizer allows it.

        Returns:
            The :class:`OptimizationResult` with the best evaluated point.
        """
        x0, lower, upper = check_problem(x0, lower, upper)
        if self.needs_residuals and not hasattr(objective, "evaluate_residuals"):
            raise ConfigError(f"optimizer {self.name} fits residuals, and this objective has "
                             "no evaluate_residuals method")
        evaluations = Evaluations(objective, self.budget, self.time_limit_s, x0.size)
        self.report = {}
        try:
            reason = self._run(evaluations, x0, lower, upper)
        except StopOptimization:
            reason = evaluations.stop_reason
        return evaluations.result(reason, self.report, self.best_by)

    @abstractmethod
    def _run(self, evaluations: Evaluations, x0: np.ndarray, lower: np.ndarray,
             upper: np.ndarray) -> str:
        """Drive ``evaluations`` from ``x0`` within ``lower <= x <= upper`` (each ``(n,)``);
        return the stop reason (or let :class:`StopOptimization` escape)."""

    def options(self) -> dict[str, Any]:
        """The optimizer's settings, for artifacts."""
        return {"name": self.name, "budget": self.budget, "time_limit_s": self.time_limit_s,
                "tol": self.tol, "xtol": self.xtol, "seed": self.seed}

    def __repr__(self) -> str:
        inner = ", ".join(f"{k}={v!r}" for k, v in self.options().items() if k != "name")
        return f"{type(self).__name__}({inner})"
