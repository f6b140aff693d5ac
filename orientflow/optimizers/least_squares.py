"""Least squares on the residual vector (scipy's trust-region reflective), with an optional
global phase: a Latin hypercube of starts, local fits from the best few, and a report of the
distinct minima found."""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from orientflow.errors import ConfigError
from orientflow.optimizers.base import Box, Evaluations, Optimizer, StopOptimization
from orientflow.optimizers.cma import CMA

log = logging.getLogger(__name__)

# scipy.optimize.least_squares' status codes that mean convergence, by the test that passed.
CONVERGED = {1: "gradient", 2: "cost", 3: "step", 4: "cost and step"}


class LeastSquares(Optimizer):
    """Bounded nonlinear least squares, ``scipy.optimize.least_squares(method="trf")``.

    Minimises half the sum of squares of the objective's residual vector (for Err: the
    angle / (2 pi) and ordering differences of every scored node, whose absolute values sum
    to Err; the same minimum as Err's on data the model can reproduce, and a smooth one).
    ``x_scale`` is each parameter's range (:class:`~orientflow.optimizers.base.Box`).  The
    Jacobian is a forward difference of step ``diff_step`` times that range (pointing into
    the box), all its perturbed points evaluated as one batch, so a fit's solves of one
    Jacobian march together.  It stops when the gradient, the step or the relative
    reduction of the cost falls below its tolerance.

    Rank-one updates (``broyden > 0``): between two finite-difference Jacobians, up to
    ``broyden`` Jacobians are Broyden's update of the last one along the step just taken
    (in the box's scaled coordinates), which costs no solve.  A fit that converges on an
    updated Jacobian is confirmed: scipy runs once more from its end with finite
    differences only, so the test that stops it is always taken on a fresh Jacobian.

    Global phase (``starts > 0``): the start point and ``starts`` Latin-hypercube points in
    the box (parameters with an infinite bound stay at the start) are evaluated as one batch,
    local fits run from the best ``refine`` of them, and the end points are grouped into
    distinct minima (apart by more than ``distinct`` of a range in some parameter).  When
    the fit from the start point ends above the best minimum, a warning says so.

    Exploration (``explore > 0``): a short CMA-ES run of that many evaluations from the start
    (nevergrad, seeded; see :class:`~orientflow.optimizers.CMA`) comes first and the local fit
    starts from its best point, for starts far from the answer whose nearest minimum is
    local.

    Args:
        gtol: gradient tolerance (scipy's ``gtol``).
        diff_step: forward-difference step, a fraction of each parameter's range.
        starts: Latin-hypercube points of the global phase (0: a local fit from the start).
        refine: local fits from the best this many of the start and the starts.
        distinct: end points further apart than this fraction of a range are distinct.
        explore: evaluations of the CMA-ES exploration before the local fits (0: none).
        broyden: rank-one Jacobian updates between finite-difference ones (0: none).
        budget, time_limit_s, seed: see :class:`Optimizer` (seed: the Latin hypercube's);
            ``tol`` is scipy's ``ftol`` (relative reduction of the cost) and ``xtol`` its
            ``xtol`` (step relative to the point).

    The result is the evaluated point with the lowest sum of squares (``best_by =
    "cost"``), the function minimised; its Err is reported beside it, and a Nelder-Mead fit
    of the same data may end at a lower Err (a different estimator).

    Report (``self.report``): ``iterations`` and ``jacobian_evaluations`` (the finite-
    difference ones) summed over the local fits, ``termination`` (the test that stopped the
    best one, or what stopped it), ``local_fits`` (start, end, objective and ``cost`` = half
    the sum of squares there, iterations, Broyden updates, confirmations, termination of
    each) and ``minima`` (distinct end points, lowest cost
    first), ``warnings``.
    """

    name = "least_squares"
    needs_residuals = True
    # The result is the evaluation with the lowest sum of squares, the function minimised,
    # not the lowest Err (often a Jacobian's perturbed point, or one the trust region
    # rejected): the point the estimator and its local uncertainty are about.
    best_by = "cost"

    def __init__(self, gtol: float = 1e-8, diff_step: float = 1e-3, starts: int = 0,
                 refine: int = 1, distinct: float = 0.02, explore: int = 0,
                 broyden: int = 0, **options: Any) -> None:
        super().__init__(**options)
        # scipy.optimize is imported by the constructor, not with the module: it costs about
        # 0.2 s of CPU, which a run that does not fit need not pay (docs/speed.md), and an
        # import inside the search would count against its time limit.
        import scipy.optimize  # noqa: F401
        if int(explore) < 0:
            raise ConfigError(f"least_squares explore must be >= 0 evaluations, got {explore!r}")
        self.explore = int(explore)
        if int(broyden) < 0:
            raise ConfigError(f"least_squares broyden must be >= 0 (rank-one updates between "
                             f"finite-difference Jacobians), got {broyden!r}")
        self.broyden = int(broyden)
        if not float(gtol) >= 0:
            raise ConfigError(f"least_squares gtol must be >= 0, got {gtol!r}")
        if not 0 < float(diff_step) < 0.5:
            raise ConfigError(f"least_squares diff_step must be in (0, 0.5) (a fraction of "
                             f"each parameter's range), got {diff_step!r}")
        if int(starts) < 0 or int(refine) < 1:
            raise ConfigError(f"least_squares starts must be >= 0 and refine >= 1, got "
                             f"{starts!r} and {refine!r}")
        if not float(distinct) > 0:
            raise ConfigError(f"least_squares distinct must be positive, got {distinct!r}")
        if max(self.tol, self.xtol, float(gtol)) <= np.finfo(float).eps:
            raise ConfigError("least_squares stops by tolerance only: one of tol, xtol and "
                              "gtol must be above machine epsilon")
        self.gtol, self.diff_step = float(gtol), float(diff_step)
        self.starts, self.refine, self.distinct = int(starts), int(refine), float(distinct)

    def options(self) -> dict:
        return {**super().options(), "gtol": self.gtol, "diff_step": self.diff_step,
                "starts": self.starts, "refine": self.refine, "distinct": self.distinct,
                "explore": self.explore, "broyden": self.broyden}

    def _run(self, evaluations: Evaluations, x0, lower, upper) -> str:
        box = Box(x0, lower, upper)
        self.report.update(iterations=0, jacobian_evaluations=0, local_fits=[], minima=[],
                           warnings=[])
        starts = [x0]
        if self.explore:
            starts = [self._explore(evaluations, x0, lower, upper)]
        if self.starts:
            # Imported here: scipy.stats costs about 0.55 s of CPU on top of the scipy
            # modules every run imports (20 % of `import orientflow.app`), for multi-starts.
            from scipy.stats import qmc

            unit = qmc.LatinHypercube(d=x0.size, seed=self.seed).random(self.starts)
            finite = np.isfinite(lower) & np.isfinite(upper)
            width = np.where(finite, upper - lower, 0.0)
            points = np.where(finite, np.where(finite, lower, 0.0) + unit * width, x0)
            candidates = np.vstack([x0, points])
            values = evaluations.batch(candidates)
            order = np.argsort(values, kind="stable")[:self.refine]
            starts = [candidates[i] for i in order]
        try:
            for start in starts:
                self._local(evaluations, start, lower, upper, box)
        finally:
            self._summarise(box, x0)
        fits = self.report["local_fits"]
        best = min(fits, key=lambda run: run["cost"])
        self.report["termination"] = best["termination"]
        return "tolerance" if best["converged"] else best["termination"]

    def _explore(self, evaluations: Evaluations, x0: np.ndarray, lower: np.ndarray,
                 upper: np.ndarray) -> np.ndarray:
        """A short CMA-ES run of ``explore`` evaluations (of the budget) from ``x0``; returns
        its best point, where the local fit starts (``x0`` if CMA found nothing better)."""
        budget = min(self.explore, evaluations.remaining)
        phase = Evaluations(evaluations.objective, budget, evaluations.time_limit_s, x0.size)
        try:
            CMA(budget=budget, tol=0.0, xtol=0.0, seed=self.seed)._run(phase, x0, lower, upper)
        except StopOptimization:
            pass
        # The phase's evaluations count against the fit's budget and are in its record.
        evaluations._keep(np.array(phase.points).reshape(-1, x0.size), np.array(phase.values))
        self.report["explore"] = {"evaluations": len(phase.values),
                                  "best": phase.best_x.tolist(),
                                  "objective": float(phase.best_value)}
        return phase.best_x.copy() if np.isfinite(phase.best_value) else x0

    def _local(self, evaluations: Evaluations, start: np.ndarray, lower: np.ndarray,
               upper: np.ndarray, box: Box) -> None:
        """One trust-region fit from ``start``; appends its record to the report (also when
        the budget or time limit stops it, then re-raising)."""
        # (imported by __init__, so the time limit does not pay for it)
        from scipy.optimize import least_squares

        last: dict[str, np.ndarray] = {}
        counts = {"fun": 0, "jac": 0, "broyden": 0, "confirmations": 0}
        first = len(evaluations.values)

        def residuals(x: np.ndarray) -> np.ndarray:
            r = evaluations.residuals(x[None, :])
            counts["fun"] += 1
            last["x"], last["r"] = x.copy(), r[0]
            return r[0]

        # The last Jacobian and where it was taken, for the rank-one updates.
        known: dict[str, Any] = {"updates": 0, "broyden": self.broyden > 0}

        def jacobian(x: np.ndarray) -> np.ndarray:
            center = last["r"] if "x" in last and np.array_equal(last["x"], x) \
                else residuals(x)
            if known["broyden"] and "J" in known and known["updates"] < self.broyden:
                # Broyden's rank-one update in the box's scaled coordinates: the smallest
                # change of the last Jacobian (in units of each range) that maps the step
                # onto the residuals' change along it.  No solve.
                scaled = (x - known["x"]) / box.scale
                if scaled @ scaled > 0:
                    change = evaluations.difference(center, known["r"])
                    update = change - known["J"] @ (x - known["x"])
                    known["J"] = known["J"] + np.outer(update, scaled / box.scale) / (
                        scaled @ scaled)
                    known.update(x=x.copy(), r=center.copy(), updates=known["updates"] + 1)
                    counts["broyden"] += 1
                    return known["J"]
            step = self.diff_step * box.scale
            step = np.where(x + step <= upper, step, -step)
            perturbed = evaluations.residuals(x[None, :] + np.diag(step))
            if len(perturbed) < x.size:  # the budget cut the batch: no Jacobian from it
                evaluations.stop_reason = "budget"
                raise StopOptimization("budget")
            counts["jac"] += 1
            known.update(J=(evaluations.difference(perturbed, center[None, :])
                            / step[:, None]).T, x=x.copy(), r=center.copy(), updates=0)
            return known["J"]

        record: dict[str, Any] = {"start": start.tolist()}
        try:
            found = least_squares(residuals, start, jac=jacobian, bounds=(lower, upper),
                                  method="trf", x_scale=box.scale, ftol=self.tol or None,
                                  xtol=self.xtol or None, gtol=self.gtol or None,
                                  max_nfev=10 * self.budget)
            if found.status in CONVERGED and known["updates"] > 0:
                # Converged on an updated Jacobian, which may be stale: a small gradient or
                # step can be its error.  Confirm from the end with finite differences only.
                known.update(broyden=False, updates=0)
                counts["confirmations"] += 1
                found = least_squares(residuals, found.x, jac=jacobian,
                                      bounds=(lower, upper), method="trf",
                                      x_scale=box.scale, ftol=self.tol or None,
                                      xtol=self.xtol or None, gtol=self.gtol or None,
                                      max_nfev=10 * self.budget)
            converged = found.status in CONVERGED
            record.update(termination=(f"tolerance ({CONVERGED[found.status]})" if converged
                                       else str(found.message)), converged=converged)
        except StopOptimization:
            record.update(termination=evaluations.stop_reason or "budget", converged=False)
            raise
        finally:
            values = np.array(evaluations.values[first:])
            costs = np.array(evaluations.costs[first:])
            points = np.array(evaluations.points[first:]).reshape(-1, start.size)
            # The fit's end: its lowest sum of squares, the function it minimises.
            best = int(np.nanargmin(costs)) if np.isfinite(costs).any() else -1
            record.update(end=(points[best] if best >= 0 else start).tolist(),
                          objective=float(values[best]) if best >= 0 else float("inf"),
                          cost=float(costs[best]) if best >= 0 else float("inf"),
                          iterations=counts["jac"] + counts["broyden"],
                          jacobian_evaluations=counts["jac"],
                          broyden_updates=counts["broyden"],
                          confirmations=counts["confirmations"],
                          residual_evaluations=counts["fun"],
                          evaluations=int(values.size))
            record.setdefault("termination", "interrupted")
            record.setdefault("converged", False)
            self.report["local_fits"].append(record)
            self.report["iterations"] += counts["jac"] + counts["broyden"]
            self.report["jacobian_evaluations"] += counts["jac"]

    def _summarise(self, box: Box, x0: np.ndarray) -> None:
        """Group the local fits' end points into distinct minima; warn when the fit from
        the start point is not the best one."""
        fits = sorted(self.report["local_fits"], key=lambda run: run["cost"])
        minima: list[dict[str, Any]] = []
        for run in fits:
            end = np.array(run["end"])
            for minimum in minima:
                if np.max(np.abs(box.to_z(end) - box.to_z(np.array(minimum["x"])))) \
                        <= self.distinct:
                    minimum["count"] += 1
                    break
            else:
                minima.append({"x": run["end"], "objective": run["objective"],
                               "cost": run["cost"], "count": 1})
        self.report["minima"] = minima
        if len(minima) > 1:
            log.info("least_squares: %d local fits found %d distinct minima, cost %s",
                     len(fits), len(minima), ", ".join(f"{m['cost']:.6g}" for m in minima))
        from_start = [run for run in self.report["local_fits"]
                      if np.array_equal(np.array(run["start"]), x0)]
        if from_start and minima and from_start[0]["cost"] > minima[0]["cost"] * (
                1.0 + max(self.tol, 1e-9)) + 1e-12:
            warning = (f"the local fit from the start point ended in a local minimum (sum of "
                       f"squares / 2 {from_start[0]['cost']:.6g}, objective "
                       f"{from_start[0]['objective']:.6g}) above the best of {len(minima)} "
                       f"distinct minima found ({minima[0]['cost']:.6g}, objective "
                       f"{minima[0]['objective']:.6g})")
            self.report["warnings"].append(warning)
            log.warning("least_squares: %s", warning)
