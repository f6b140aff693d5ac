"""The record of a fit's local uncertainty (:class:`LocalUncertainty`), what it tells a user
(warnings, tables, summary) and what ``result.h5`` stores of it.  The method that fills it
is :mod:`orientflow.fitting.uncertainty.local`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from orientflow.fitting.uncertainty.directions import name_direction

FLAT_RTOL = 1e-4          # singular value / largest below this: a flat direction
# Distance (standard errors) from the minimum of the local model beyond which the fit stopped
# short: the covariance describes a minimum the fit did not reach.
STALL_DISTANCE = 1.0


@dataclass
class LocalUncertainty:
    """Local uncertainty of a fit at its best point (see
    :mod:`orientflow.fitting.uncertainty.local`).

    Attributes:
        parameter_names: the free parameters, in the order of every array here.
        estimate: their fitted values ``(p,)``.
        objective: ``"err"`` or ``"e_a"``; ``residual_kinds`` names the two residuals.
        estimator: whose covariance and Newton step these are: ``"objective"`` (the
            minimiser of ``objective``) or ``"least_squares"`` (of the residuals' sum of
            squares, as a least-squares fit minimises).
        ok: False when the residuals could not be computed (``message`` says why).
        n_nodes, n_residuals: scored nodes used (on all scenes) and residuals (2 per node).
        n_effective: residuals counted as independent after the spatial correlation,
            ``n_residuals / inflation``.
        bandwidth_nodes: neighbourhood (in nodes, each way) over which residual correlation
            is summed in ``B``; ``correlation_lag1``: residual correlation of neighbours.
        noise: absolute noise of the residuals (difference table), ``step`` ``(p,)`` the
            central-difference steps (parameter units), ``n_evaluations`` solves-worth of
            law evaluations made (each solves every scene), ``wall_time_s``.
        jacobian: ``(n_residuals, p)`` d residual / d parameter.
        residual_sd: ``(2,)`` root mean square residual of each kind.
        singular_values: ``(p,)`` of the whitened Jacobian, descending;
            ``singular_vectors`` ``(p, p)``, column k the direction of value k.
        rank: determined combinations (singular value above ``flat_rtol`` times the
            largest); ``flat_directions``: the others as ``{"name", "vector",
            "singular_value"}`` (canonical basis, first coefficient 1).
        suggest_fix: parameters to hold to remove the flat directions (one per direction),
            ``alternatives``: for each, every parameter it involves.
        covariance_gauss_newton, covariance: ``(p, p)``, the least-squares covariance and
            the fitted estimator's (sandwich); flat directions are excluded (pseudo-inverse
            on the determined subspace).  ``hessian_inverse``: the sandwich's bread, the
            inverse expected Hessian of the objective (objective units; for the
            least-squares estimator ``(sum_s w_s J_s^T J_s)^-1``, units of half the sum of
            squares).
        standard_errors: ``(p,)`` from ``covariance``, ``inf`` for a parameter involved in
            a flat direction; ``correlation`` ``(p, p)`` (NaN for those).
        level, interval: confidence level and ``(p, 2)`` intervals ``estimate -+ z se``,
            clipped to the fit bounds and to thesis eq. 3.20 (``clipped``: parameter name ->
            ``"bound"`` or ``"eq. 3.20"`` where an end was moved).
        at_bound: names of parameters within one step of a bound (the local analysis does
            not hold for them).
        failing_side: ``(p,)`` +1 (-1) where the model fails to solve one difference step
            above (below) the estimate, 0 elsewhere: the fit ended at the edge of the region
            where the model solves; that parameter is differenced on the other side, and
            ``solve_edge`` names it.
        eq320_violation: :meth:`~orientflow.laws.Law.eq320_violation` of the fitted law on
            the fit's shape ratios (0: it satisfies eq. 3.20); ``at_constraint``: True when
            the fitted law lies beyond the eq. 3.20 boundary, within one step of it, or an
            interval crosses it; ``constraint_gradient`` ``(p,)``: the outward gradient of
            the violation on the boundary (at the estimate, where the Newton step crosses
            it, or at the nearest crossing of an interval; zeros when not at it).
            ``constraint_in_estimator``: the eq. 3.20 penalty entered the estimator as the
            fit's residuals: a least-squares fit with ``constraints=penalty`` whose law lies
            beyond the boundary, where its residuals (``constraint_scale`` times each part
            of eq. 3.20 on each sample, as in the fit's residual vector) are smooth (on the
            admissible side the penalty is a one-sided wall, and the boundary is taken as a
            bound: intervals clipped, the Newton step kept inside).  A law's own penalty
            (a spline's smoothness) enters both estimators wherever it is positive.
        newton_step: ``(p,)`` the step ``-H^-1 g`` (g: the estimator's gradient from the
            same Jacobian, ``J^T r`` for least squares) to the minimum of the local model,
            restricted to the feasible side of the active bounds (and of eq. 3.20 when the
            fit was constrained), so that a fit resting on a constraint is not taken for a
            stalled one; ``distance_to_minimum`` its length in standard errors
            (Mahalanobis, ``covariance``): about 0 at a minimum, above 1 when the optimizer
            stopped short (warned, and the standard errors are then flagged as not valid:
            ``standard_errors_valid``).
        log_likelihood: Gaussian residual log-likelihood (MLE variance per kind) scaled by
            ``n_effective / n_residuals`` (``log_likelihood_independent``: unscaled);
            ``aic``, ``bic`` from it with ``rank + 2`` parameters (the determined
            combinations and the two variances).
    """

    parameter_names: list[str]
    estimate: np.ndarray
    objective: str
    estimator: str = "objective"
    ok: bool = True
    message: str = ""
    residual_kinds: tuple[str, str] = ("", "")
    n_nodes: int = 0
    n_residuals: int = 0
    n_effective: float = float("nan")
    bandwidth_nodes: int = 0
    correlation_lag1: float = float("nan")
    noise: float = float("nan")
    step: np.ndarray = field(default_factory=lambda: np.zeros(0))
    n_evaluations: int = 0
    wall_time_s: float = 0.0
    jacobian: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)), repr=False)
    residual_sd: np.ndarray = field(default_factory=lambda: np.zeros(2))
    singular_values: np.ndarray = field(default_factory=lambda: np.zeros(0))
    singular_vectors: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    flat_rtol: float = FLAT_RTOL
    rank: int = 0
    flat_directions: list[dict[str, Any]] = field(default_factory=list)
    suggest_fix: list[str] = field(default_factory=list)
    alternatives: list[list[str]] = field(default_factory=list)
    covariance_gauss_newton: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    covariance: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    hessian_inverse: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    standard_errors: np.ndarray = field(default_factory=lambda: np.zeros(0))
    correlation: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    level: float = 0.95
    interval: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    at_bound: list[str] = field(default_factory=list)
    failing_side: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    clipped: dict[str, str] = field(default_factory=dict)
    eq320_violation: float = 0.0
    at_constraint: bool = False
    constraint_gradient: np.ndarray = field(default_factory=lambda: np.zeros(0))
    constraint_in_estimator: bool = False
    newton_step: np.ndarray = field(default_factory=lambda: np.zeros(0))
    distance_to_minimum: float = float("nan")
    log_likelihood: float = float("nan")
    log_likelihood_independent: float = float("nan")
    aic: float = float("nan")
    bic: float = float("nan")

    @property
    def flat(self) -> bool:
        return bool(self.flat_directions)

    @property
    def solve_edge(self) -> list[str]:
        """Parameters with a side on which the model fails to solve within one step."""
        return [n for n, side in zip(self.parameter_names, self.failing_side, strict=False)
                if side]

    @property
    def standard_errors_valid(self) -> bool:
        """False when the fit stopped more than ``STALL_DISTANCE`` standard errors from the
        minimum of its local model: the covariance then describes a point the fit did not
        reach, and its standard errors, intervals and correlations must not be used."""
        return self.ok and not self.distance_to_minimum > STALL_DISTANCE

    def direction_names(self) -> list[str]:
        """Every singular direction named, strongest first, with its standard error."""
        out = []
        for k, value in enumerate(self.singular_values):
            name = name_direction(self.singular_vectors[:, k], self.parameter_names)
            se = 1.0 / value if value > 0 else math.inf
            out.append(f"{name} (singular value {value:.3g}, s.e. {se:.3g})")
        return out

    def warnings(self) -> list[str]:
        """What a user must know: flat directions with the fix, bounds, failures."""
        out = []
        if not self.ok:
            return [f"local uncertainty not computed: {self.message}"]
        for direction, fix, others in zip(self.flat_directions, self.suggest_fix,
                                          self.alternatives, strict=True):
            free = [n for n in self.parameter_names if n != fix]
            out.append(f"the fitted parameters are not all determined by these scenes: "
                       f"{direction['name']} is flat (singular value "
                       f"{direction['singular_value']:.2g} of the largest); hold one of "
                       f"{', '.join(others)}, e.g. fit.free=[{','.join(free)}], or fit "
                       "scenes that tell them apart")
        if not self.standard_errors_valid:
            step = ", ".join(f"{n} {d:+.3g}" for n, d in zip(self.parameter_names,
                                                               self.newton_step, strict=True))
            out.append(f"the fit stopped {self.distance_to_minimum:.1f} standard errors from "
                       f"the minimum of its local model (Newton step {step}): the optimizer "
                       "probably stopped short, and the standard errors and intervals are NOT "
                       "VALID (they describe a minimum the fit did not reach); refit from "
                       "there or with a smaller optimizer.tol")
        if self.at_bound:
            out.append(f"parameters {self.at_bound} ended at a fit bound: their standard "
                       "errors assume an interior optimum and do not hold there")
        if self.solve_edge:
            sides = ", ".join(f"{n} {'above' if side > 0 else 'below'}" for n, side in zip(
                self.parameter_names, self.failing_side, strict=True) if side)
            out.append(f"the fit ended at the edge of the region where the model solves (one "
                       f"step {sides} fails): the minimum there is shaped by the failure "
                       "penalty, and the standard errors assume an interior optimum")
        if self.eq320_violation > 0:
            out.append(f"the fitted law violates thesis eq. 3.20 by {self.eq320_violation:.3g} "
                       "(in units of lam and psi) on these scenes' shape ratios")
        elif self.at_constraint:
            out.append("the fitted law lies at or near (within its intervals) the thesis eq. "
                       "3.20 boundary: the standard errors assume an interior optimum and "
                       "describe a spread that the boundary cuts off")
        crossing = sorted(n for n, why in self.clipped.items() if "eq. 3.20" in why)
        if crossing:
            out.append(f"the {100 * self.level:.0f} % intervals of {crossing} reach into the "
                       "region thesis eq. 3.20 forbids; they are clipped at its boundary")
        return out

    def table_markdown(self) -> str:
        """Parameter table: estimate, s.e., interval, and the correlation matrix."""
        if not self.ok:
            return f"local uncertainty not computed: {self.message}\n"
        z = normal_quantile(self.level)
        lines = []
        if not self.standard_errors_valid:
            lines += [f"**Standard errors NOT VALID: the fit stopped "
                      f"{self.distance_to_minimum:.1f} standard errors from the minimum of its "
                      "local model.**", ""]
        lines += [f"| parameter | estimate | s.e. | {100 * self.level:.0f} % interval "
                  "(estimate -+ " f"{z:.2f} s.e.) | s.e. Gauss-Newton |", "|---|---|---|---|---|"]
        gn = np.sqrt(np.clip(np.diag(self.covariance_gauss_newton), 0, None))
        for j, name in enumerate(self.parameter_names):
            se = self.standard_errors[j]
            interval = ("unbounded (flat)" if not np.isfinite(se) else
                        f"[{self.interval[j, 0]:.4g}, {self.interval[j, 1]:.4g}]")
            if name in self.clipped:
                interval += f" (clipped at {self.clipped[name]})"
            lines.append(f"| {name} | {self.estimate[j]:.5g} | {se:.3g} | {interval} | "
                         f"{gn[j] if np.isfinite(se) else math.inf:.3g} |")
        lines += ["", "| correlation | " + " | ".join(self.parameter_names) + " |",
                  "|---" * (len(self.parameter_names) + 1) + "|"]
        for j, name in enumerate(self.parameter_names):
            lines.append(f"| {name} | " + " | ".join(
                "" if not np.isfinite(c) else f"{c:.2f}" for c in self.correlation[j]) + " |")
        return "\n".join(lines) + "\n"

    def summary(self) -> str:
        """A few lines for the log."""
        if not self.ok:
            return f"local uncertainty not computed: {self.message}"
        se = ", ".join(f"{n} {e:.5g} +- {s:.2g}" for n, e, s in zip(
            self.parameter_names, self.estimate, self.standard_errors, strict=True))
        if not self.standard_errors_valid:
            se += (f" (NOT VALID: the fit stopped {self.distance_to_minimum:.1f} standard "
                   "errors from the minimum of its local model)")
        lines = [f"local uncertainty ({self.objective}, {self.estimator} estimator, "
                 f"{self.n_nodes} nodes, "
                 f"{self.n_effective:.0f} effective residuals of {self.n_residuals}, "
                 f"correlation bandwidth {self.bandwidth_nodes} nodes): {se}",
                 f"determined combinations: {self.rank} of {len(self.parameter_names)}; "
                 f"condition number {self.condition_number:.3g}; weakest determined: "
                 + (self.direction_names()[self.rank - 1] if self.rank else "none")]
        lines += [f"flat: {d['name']}" for d in self.flat_directions]
        if self.clipped:
            lines.append("intervals clipped: " + ", ".join(
                f"{name} (at {why})" for name, why in self.clipped.items()))
        return "\n".join(lines)

    @property
    def condition_number(self) -> float:
        s = self.singular_values
        return float(s[0] / s[-1]) if s.size and s[-1] > 0 else math.inf

    def scalars(self) -> dict[str, Any]:
        """Attributes for ``result.h5`` (``/fit/uncertainty``)."""
        return {
            "ok": self.ok, "message": self.message, "objective": self.objective,
            "estimator": self.estimator,
            "parameter_names": self.parameter_names, "residual_kinds": list(
                self.residual_kinds), "n_nodes": self.n_nodes,
            "n_residuals": self.n_residuals, "n_effective": self.n_effective,
            "bandwidth_nodes": self.bandwidth_nodes,
            "correlation_lag1": self.correlation_lag1, "noise": self.noise,
            "n_evaluations": self.n_evaluations, "wall_time_s": self.wall_time_s,
            "flat_rtol": self.flat_rtol, "rank": self.rank, "flat": self.flat,
            "flat_directions": [d["name"] for d in self.flat_directions],
            "suggest_fix": self.suggest_fix, "alternatives": self.alternatives,
            "level": self.level, "at_bound": self.at_bound, "solve_edge": self.solve_edge,
            "clipped": [f"{name}: {why}" for name, why in self.clipped.items()],
            "eq320_violation": self.eq320_violation, "at_constraint": self.at_constraint,
            "constraint_in_estimator": self.constraint_in_estimator,
            "standard_errors_valid": self.standard_errors_valid,
            "distance_to_minimum": self.distance_to_minimum,
            "condition_number": self.condition_number,
            "log_likelihood": self.log_likelihood, "aic": self.aic, "bic": self.bic,
            "log_likelihood_independent": self.log_likelihood_independent,
            "direction_names": self.direction_names() if self.ok else [],
            "warnings": self.warnings(),
        }

    def arrays(self) -> dict[str, np.ndarray]:
        """Datasets for ``result.h5`` (``/fit/uncertainty``)."""
        return {"estimate": self.estimate, "step": self.step, "jacobian": self.jacobian,
                "residual_sd": self.residual_sd, "singular_values": self.singular_values,
                "singular_vectors": self.singular_vectors,
                "flat_vectors": np.array([d["vector"] for d in self.flat_directions]).reshape(
                    -1, len(self.parameter_names)),
                "covariance_gauss_newton": self.covariance_gauss_newton,
                "covariance": self.covariance, "hessian_inverse": self.hessian_inverse,
                "newton_step": self.newton_step,
                "constraint_gradient": self.constraint_gradient,
                "failing_side": self.failing_side,
                "standard_errors": self.standard_errors,
                "correlation": self.correlation, "interval": self.interval}


def normal_quantile(level: float) -> float:
    """The two-sided standard normal quantile of ``level`` (1.96 for 0.95)."""
    from scipy.stats import norm

    return float(norm.ppf(0.5 + level / 2.0))
