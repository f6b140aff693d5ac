"""Local uncertainty (after every fit, :func:`local_uncertainty`).

The per-node residuals behind the objective (:mod:`orientflow.fitting.residuals`: two per
node, the angle and ordering differences of Err, or the two components of the tensor
difference of E_A), their Jacobian at the optimum by central differences (step from the
measured noise of the residuals, all perturbed laws solved as one batch through the fit's
worker pool), and from it

* the singular directions of the whitened Jacobian: which combinations of the parameters the
  data determine and which are flat, named as combinations of the law's parameters, with the
  parameters to hold to remove the flat ones;
* the Gauss-Newton covariance ``(sum_k J_k^T J_k / s_k^2)^-1`` (``s_k^2``: the residual
  variance of kind k), which is the covariance of a least-squares fit under independent
  Gaussian residuals;
* the covariance of the estimator actually used (a sandwich ``H^-1 B H^-1``): Err is a sum
  of absolute values (an L1 fit, whose variance is pi/2 times the least-squares one under
  Gaussian noise), E_A a mean of Euclidean norms (4/pi times).  ``H`` is the expected Hessian
  of the objective (a kernel estimate of the residual density at zero for Err, the Gaussian
  expectation for E_A), ``B`` the variance of its gradient, summed over neighbouring nodes
  within a bandwidth estimated from the residuals' spatial correlation (a Bartlett-kernel,
  Conley-type estimate), because neighbouring nodes of a measured field are not independent.
  Standard errors, confidence intervals and correlations come from this covariance.

For a least-squares fit (``estimator="least_squares"``) the estimator is that fit's: the
minimiser of half the (per-scene weighted) sum of squares of the same residuals.  Its
sandwich has the Gauss-Newton bread ``H = J^T J`` and ``B`` from the gradient terms
``J_k^T r_k`` summed within the same bandwidth, and the Newton step is ``-H^-1 J^T r``: the
Gauss-Newton step, so a converged least-squares fit is judged against its own minimum, not
against Err's L1 one.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from orientflow.fitting.residuals import RESIDUAL_KINDS, residual_difference, scene_residual_map

if TYPE_CHECKING:
    from orientflow.fitting.objective import FitObjective

# Variance of the estimator over that of least squares, for Gaussian residuals (reported).
EFFICIENCY_FACTOR = {"err": math.pi / 2.0, "e_a": 4.0 / math.pi}
FLAT_RTOL = 1e-4          # singular value / largest below this: a flat direction
COMPONENT_TOL = 1e-3      # |coefficient| below this is left out of a direction's name
MAX_BANDWIDTH = 10        # nodes, cap of the automatic correlation bandwidth
NOISE_PROBE_STEP = 1e-4   # relative step of the noise probe (ECnoise-style difference table)
# Distance (standard errors) from the minimum of the local model beyond which the fit stopped
# short: the covariance describes a minimum the fit did not reach.
STALL_DISTANCE = 1.0
BOUNDARY_BISECTIONS = 40  # halvings locating the eq. 3.20 boundary along a parameter
# "objective": the fit's objective (Err's L1, E_A's norms); "least_squares": least squares on
# the same residuals (optimizer=least_squares).
ESTIMATORS = ("objective", "least_squares")


def _noise_level(values: np.ndarray) -> float:
    """Noise of a function sampled at equally spaced points ``(n_points, m)``: the median
    over difference orders 2..n-1 of ``sqrt(gamma_k mean((Delta^k f)^2))`` with
    ``gamma_k = (k!)^2 / (2k)!`` (Moré and Wild's ECnoise, without its acceptance tests)."""
    estimates = []
    table = values
    for k in range(1, len(values)):
        table = np.diff(table, axis=0)
        if k >= 2:
            gamma = math.factorial(k) ** 2 / math.factorial(2 * k)
            estimates.append(math.sqrt(gamma * float(np.mean(table ** 2))))
    return float(np.median(estimates))


def _rref_directions(basis: np.ndarray) -> tuple[np.ndarray, list[int]]:
    """Reduced row echelon form of the rows of ``basis`` ``(k, p)`` (partial pivoting over
    columns, preferring the first column of large coefficient) and the pivot columns."""
    R = np.array(basis, dtype=float)
    pivots: list[int] = []
    row = 0
    for col in range(R.shape[1]):
        if row >= R.shape[0]:
            break
        candidates = np.abs(R[row:, col])
        if candidates.max() < 0.1 * np.abs(R[row:]).max():
            continue
        best = row + int(np.argmax(candidates))
        R[[row, best]] = R[[best, row]]
        R[row] /= R[row, col]
        for other in range(R.shape[0]):
            if other != row:
                R[other] -= R[other, col] * R[row]
        pivots.append(col)
        row += 1
    return R[:len(pivots)], pivots


def name_direction(vector: np.ndarray, names: Sequence[str], digits: int = 3) -> str:
    """A direction in parameter space as a combination, e.g. ``"psi_a + psi_b - 0.634
    psi_c"`` for ``(0, 0, 1, 1, -0.634)`` (scaled so its first large coefficient is 1)."""
    v = np.asarray(vector, dtype=float)
    large = np.flatnonzero(np.abs(v) >= 0.1 * np.abs(v).max())
    v = v / v[large[0]]
    terms = []
    for coefficient, name in zip(v, names, strict=True):
        if abs(coefficient) < COMPONENT_TOL:
            continue
        sign = "-" if coefficient < 0 else "+"
        size = abs(coefficient)
        text = name if abs(size - 1.0) < 10 ** -digits else f"{size:.{digits}g} {name}"
        terms.append((sign, text))
    out = ("-" if terms[0][0] == "-" else "") + terms[0][1]
    return out + "".join(f" {sign} {text}" for sign, text in terms[1:])


@dataclass
class LocalUncertainty:
    """Local uncertainty of a fit at its best point (see the module docstring).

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


def _autocorrelation(maps: list[np.ndarray], max_lag: int) -> np.ndarray:
    """Residual correlation at lags 1..max_lag along y (rows) and x (columns), ``(2, L)``,
    pooled over scenes and both residual kinds (NaN nodes left out)."""
    out = np.zeros((2, max_lag))
    for axis in (0, 1):
        for lag in range(1, max_lag + 1):
            num = den = 0.0
            for r in maps:
                a = r[lag:] if axis == 0 else r[:, lag:]
                b = r[:-lag] if axis == 0 else r[:, :-lag]
                both = np.isfinite(a) & np.isfinite(b)
                num += float(np.sum(a[both] * b[both]))
                den += 0.5 * float(np.sum(a[both] ** 2) + np.sum(b[both] ** 2))
            out[axis, lag - 1] = num / den if den > 0 else 0.0
    return out


def _kernel_weights(bandwidth: int) -> np.ndarray:
    """Product Bartlett kernel over 2D lags ``(2b + 1, 2b + 1)`` (positive semi-definite)."""
    lags = np.arange(-bandwidth, bandwidth + 1)
    one = 1.0 - np.abs(lags) / (bandwidth + 1.0)
    return one[:, None] * one[None, :]


def _hac_sum(g_map: np.ndarray, bandwidth: int) -> np.ndarray:
    """``sum_{i, j} K(i - j) g_i g_j^T`` of a map of score contributions ``(ny, nx, p)``
    (zero off the scored nodes) with the product Bartlett kernel of ``bandwidth``."""
    weights = _kernel_weights(bandwidth)
    ny, nx, p = g_map.shape
    total = np.zeros((p, p))
    for dy in range(-bandwidth, bandwidth + 1):
        for dx in range(-bandwidth, bandwidth + 1):
            a = g_map[max(dy, 0):ny + min(dy, 0), max(dx, 0):nx + min(dx, 0)]
            b = g_map[max(-dy, 0):ny + min(-dy, 0), max(-dx, 0):nx + min(-dx, 0)]
            total += weights[dy + bandwidth, dx + bandwidth] * np.einsum("yxi,yxj->ij", a, b)
    return 0.5 * (total + total.T)


def local_uncertainty(fit_objective: FitObjective, z: np.ndarray, lower: np.ndarray,
                      upper: np.ndarray, *, flat_rtol: float = FLAT_RTOL,
                      bandwidth: int | None = None, level: float = 0.95,
                      estimator: str = "objective") -> LocalUncertainty:
    """The local uncertainty of a fit at its best free-parameter vector ``z`` ``(p,)``.

    Args:
        fit_objective: the fit's :class:`~orientflow.fitting.FitObjective` (its scenes,
            solve options, objective, reduction and worker pool are used; nothing is added
            to its history).
        z, lower, upper: best point and fit bounds of the free parameters, ``(p,)``.
        flat_rtol: a singular direction whose singular value is below this times the
            largest is flat.
        bandwidth: nodes (each way) over which residual correlation enters the covariance;
            None estimates it: the first lag where the residual correlation along rows and
            columns drops below ``max(0.1, 2 / sqrt(n_nodes))``, at most 10.
        level: confidence level of the intervals.
        estimator: ``"objective"``: the covariance and Newton step of the minimiser of the
            fit's objective (Err, E_A); ``"least_squares"``: of the residuals' sum of
            squares, for a fit made with ``optimizer=least_squares``.

    Returns:
        The :class:`LocalUncertainty` (``ok`` False, with a message, when the residuals
        cannot be computed at or next to the best point).
    """
    if estimator not in ESTIMATORS:
        raise ValueError(f"local_uncertainty estimator must be one of {ESTIMATORS}, got "
                         f"{estimator!r}")
    start = time.perf_counter()
    objective = fit_objective.objective
    # The fit's free vector: the law's free parameters, then any inlet fractions.
    names = list(fit_objective.free_names)
    z = np.asarray(z, dtype=float)
    p = z.size
    result = LocalUncertainty(parameter_names=names, estimate=z.copy(), objective=objective,
                              estimator=estimator, residual_kinds=RESIDUAL_KINDS[objective],
                              level=level, flat_rtol=flat_rtol)
    typical = np.maximum(np.abs(z), 1.0)

    # Noise probe: 7 points along a fixed random direction, one batch; one-sided when a bound
    # or a failing solve lies within reach on one side (a fit often ends at the edge of the
    # region where the model solves: the failure penalty is a wall the optimizer leans on).
    direction = np.random.default_rng(20261214).standard_normal(p)
    direction *= typical / np.linalg.norm(direction)
    reach = 3 * NOISE_PROBE_STEP * np.abs(direction)
    candidates = [np.arange(0, 7), -np.arange(0, 7)]
    if np.all(z + reach <= upper) and np.all(z - reach >= lower):
        candidates.insert(0, np.arange(-3, 4))
    for offsets in candidates:
        probe = np.clip(z[None, :] + NOISE_PROBE_STEP * offsets[:, None] * direction[None, :],
                        lower, upper)
        probe_maps = fit_objective.map_scenes(scene_residual_map, probe)
        result.n_evaluations += len(probe)
        if not any(m is None for row in probe_maps for m in row):
            break
    else:
        result.ok, result.message = False, ("the model fails to solve at or next to the best "
                                            "point, on both sides")
        result.wall_time_s = time.perf_counter() - start
        return result
    center = probe_maps[int(np.flatnonzero(offsets == 0)[0])]
    masks = [np.all([np.isfinite(row[s]).all(-1) for row in probe_maps], axis=0)
             for s in range(len(center))]
    if estimator == "least_squares":
        # The nodes a least-squares fit's residual vector holds (FitObjective.scored_masks),
        # so that the estimator is the one the fit minimised.
        masks = [mask & scored for mask, scored in zip(masks, fit_objective.scored_masks,
                                                        strict=True)]
    flat_probe = np.array([np.concatenate([residual_difference(objective, row[s][masks[s]],
                                                               center[s][masks[s]]).ravel()
                                           for s in range(len(center))]) for row in probe_maps])
    noise = max(_noise_level(flat_probe), np.finfo(float).eps)
    result.noise = noise
    # Central differences: error ~ noise / h + h^2 r''' / 6; with dimensionless residuals and
    # parameters of order one (r''' ~ 1) the best step is about noise^(1/3).
    step = np.clip(noise ** (1.0 / 3.0), 1e-6, 1e-2) * typical
    result.step = step
    plus_ok = z + step <= upper
    minus_ok = z - step >= lower
    sign = np.where(plus_ok & minus_ok, 0, np.where(plus_ok, 1, -1))  # 0: central
    jac_maps = _difference_maps(fit_objective, z, step, sign, range(p))
    result.n_evaluations += 2 * p
    # Where a side fails to solve, difference one-sidedly on the other (as at a bound).
    failing = [j for j in range(p) if any(m is None for k in (2 * j, 2 * j + 1)
                                          for m in jac_maps[k])]
    result.failing_side = np.zeros(p, dtype=int)
    for j in failing:
        if sign[j] == 0:
            result.failing_side[j] = 1 if any(m is None for m in jac_maps[2 * j]) else -1
        else:
            result.failing_side[j] = sign[j]
        other = -result.failing_side[j]
        sign[j] = other if (plus_ok[j] if other > 0 else minus_ok[j]) else 2  # 2: no side
    retry = [j for j in failing if sign[j] != 2]
    if retry:
        redone = _difference_maps(fit_objective, z, step, sign, retry)
        result.n_evaluations += 2 * len(retry)
        for k, j in enumerate(retry):
            jac_maps[2 * j], jac_maps[2 * j + 1] = redone[2 * k], redone[2 * k + 1]
    stuck = [names[j] for j in range(p)
             if sign[j] == 2 or any(m is None for k in (2 * j, 2 * j + 1) for m in jac_maps[k])]
    if stuck:
        result.ok, result.message = False, (f"the model fails to solve next to the best point "
                                            f"on both sides of {stuck}")
        result.wall_time_s = time.perf_counter() - start
        return result
    masks = [masks[s] & np.all([np.isfinite(row[s]).all(-1) for row in jac_maps], axis=0)
             for s in range(len(center))]
    n_scenes = len(center)
    # Jacobian per scene on its common nodes: (n_s, 2, p).
    jac = []
    for s in range(n_scenes):
        columns = []
        for j in range(p):
            a, b = jac_maps[2 * j][s][masks[s]], jac_maps[2 * j + 1][s][masks[s]]
            c = center[s][masks[s]]
            if sign[j] == 0:
                d = residual_difference(objective, a, b) / (2 * step[j])
            else:
                d = (4 * residual_difference(objective, a, c)
                     - residual_difference(objective, b, c)) / (2 * sign[j] * step[j])
            columns.append(d)
        jac.append(np.stack(columns, axis=-1))
    residuals = [center[s][masks[s]] for s in range(n_scenes)]
    _statistics(result, fit_objective, center, masks, residuals, jac, bandwidth)
    result.at_bound = [names[j] for j in range(p)
                       if z[j] - lower[j] < step[j] or upper[j] - z[j] < step[j]]
    _edges(result, fit_objective, z, lower, upper)
    result.wall_time_s = time.perf_counter() - start
    return result


def _difference_maps(fit_objective: FitObjective, z: np.ndarray, step: np.ndarray,
                     sign: np.ndarray, columns: Sequence[int]) -> list[list[Any]]:
    """Residual maps ``[2 k + i][scene]`` of the two difference points of each parameter
    ``columns[k]``: ``z + step e_j`` and ``z - step e_j`` (``sign`` 0, central), or
    ``z + sign step e_j`` and ``z + 2 sign step e_j`` (one-sided, second order), one batch."""
    points = []
    for j in columns:
        e = np.zeros(z.size)
        e[j] = step[j]
        if sign[j] == 0:
            points += [z + e, z - e]
        else:  # one-sided, second order: (-3 f0 + 4 f1 - f2) / (2 h)
            points += [z + sign[j] * e, z + 2 * sign[j] * e]
    return fit_objective.map_scenes(scene_residual_map, np.array(points))


def _violation(fit_objective: FitObjective, x: np.ndarray) -> float:
    """Thesis eq. 3.20 violation of the law at the free vector ``x`` ``(p,)`` on the fit's
    shape ratios (inf when the law rejects the parameters)."""
    try:
        law = fit_objective.law.with_vector(fit_objective.full_vector(x))
    except ValueError:
        return math.inf
    return law.eq320_violation(fit_objective.r_g_values)


def _outward_gradient(fit_objective: FitObjective, x: np.ndarray, step: np.ndarray,
                      lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, bool]:
    """The gradient ``(p,)`` of the eq. 3.20 violation at ``x`` on the boundary (differenced
    towards the side where it grows: it is a hinge, 0 on the admissible side), and whether
    the boundary lies within one ``step`` of ``x`` along some parameter."""
    p = x.size
    v0 = _violation(fit_objective, x)
    gradient = np.zeros(p)
    near = v0 > 0
    for j in range(p):
        e = np.zeros(p)
        e[j] = step[j]
        up = _violation(fit_objective, np.minimum(x + e, upper))
        down = _violation(fit_objective, np.maximum(x - e, lower))
        near |= up > 0 or down > 0
        if not (np.isfinite(up) and np.isfinite(down)):
            continue
        if v0 > 0 and up > 0 and down > 0:
            gradient[j] = (up - down) / (2.0 * step[j])
        elif up > v0 or down > v0:
            gradient[j] = (up - v0) / step[j] if up >= down else -(down - v0) / step[j]
    return gradient, bool(near)


def _to_boundary(fit_objective: FitObjective, inside: np.ndarray, outside: np.ndarray
                 ) -> np.ndarray:
    """The point on the segment from an admissible ``inside`` to a violating ``outside``
    where the eq. 3.20 violation starts, by bisection (to ``2^-BOUNDARY_BISECTIONS`` of the
    segment), on the admissible side."""
    inside, outside = inside.copy(), outside.copy()
    for _ in range(BOUNDARY_BISECTIONS):
        middle = 0.5 * (inside + outside)
        if _violation(fit_objective, middle) > 0:
            outside = middle
        else:
            inside = middle
    return inside


def _edges(result: LocalUncertainty, fit_objective: FitObjective, z: np.ndarray,
           lower: np.ndarray, upper: np.ndarray) -> None:
    """Take the fit bounds and thesis eq. 3.20 into account in ``result`` (filled by
    :func:`_statistics`): the intervals clipped to the bounds and to the eq. 3.20 boundary
    (located by bisection along each parameter); whether the boundary is within a step or
    within an interval of the estimate, and its outward gradient there; the Newton step
    restricted to the admissible side of the active bounds, of the sides where the model
    fails to solve, and (for a constrained fit) of eq. 3.20, and its distance in standard
    errors."""
    p = z.size
    step = result.step
    v0 = _violation(fit_objective, z)
    result.eq320_violation = v0

    interval = result.interval.copy()
    crossings = []  # (distance in s.e., boundary point) along a parameter
    for j, name in enumerate(result.parameter_names):
        if not np.isfinite(result.standard_errors[j]):
            continue  # in a flat direction: unbounded, and reported as flat
        reasons = []
        if interval[j, 0] < lower[j] or interval[j, 1] > upper[j]:
            interval[j] = np.clip(interval[j], lower[j], upper[j])
            reasons.append("bound")
        for side in (0, 1):
            x = z.copy()
            x[j] = interval[j, side]
            if v0 > 0 or not np.isfinite(x[j]) or _violation(fit_objective, x) == 0:
                continue
            boundary = _to_boundary(fit_objective, z, x)
            interval[j, side] = boundary[j]
            crossings.append((abs(boundary[j] - z[j]) / result.standard_errors[j], boundary))
            if "eq. 3.20" not in reasons:
                reasons.append("eq. 3.20")
        if reasons:
            result.clipped[name] = " and ".join(reasons)
    result.interval = interval

    # Where the boundary is: at the estimate (within a step), across the Newton step, or
    # across an interval (the nearest crossing).
    gradient, near = _outward_gradient(fit_objective, z, step, lower, upper)
    delta = result.newton_step
    limit = -v0
    if not near and v0 == 0 and np.isfinite(delta).all() and _violation(
            fit_objective, z + delta) > 0:
        crossing = _to_boundary(fit_objective, z, z + delta)
        gradient = _outward_gradient(fit_objective, crossing, step, lower, upper)[0]
        limit = float(gradient @ (crossing - z))  # linearised at the crossing
    elif not near and crossings:
        gradient = _outward_gradient(fit_objective, min(crossings, key=lambda c: c[0])[1],
                                     step, lower, upper)[0]
    result.at_constraint = bool(near or crossings or v0 > 0)
    result.constraint_gradient = gradient if result.at_constraint else np.zeros(p)

    # The minimum of the local model subject to the constraints it would cross
    # (linearised: rows of A delta <= b taken as equalities, one pass of the active set).
    rows, limits = [], []
    for j in range(p):
        if upper[j] - z[j] < step[j] and delta[j] > 0:
            rows.append(np.eye(p)[j])
            limits.append(upper[j] - z[j])
        if z[j] - lower[j] < step[j] and delta[j] < 0:
            rows.append(-np.eye(p)[j])
            limits.append(z[j] - lower[j])
        if result.failing_side[j] * delta[j] > 0:  # towards a side that fails to solve
            rows.append(result.failing_side[j] * np.eye(p)[j])
            limits.append(0.0)
    if (fit_objective.constraints != "none" and np.isfinite(v0) and np.any(gradient)
            and gradient @ delta > limit):
        rows.append(gradient)
        limits.append(limit)
    if rows and result.rank:
        A, b = np.array(rows), np.array(limits)
        H_inv = result.hessian_inverse
        multipliers = np.linalg.lstsq(A @ H_inv @ A.T, A @ delta - b, rcond=None)[0]
        result.newton_step = delta - H_inv @ A.T @ multipliers
        precision = np.linalg.pinv(result.covariance, hermitian=True)
        result.distance_to_minimum = float(np.sqrt(max(
            result.newton_step @ precision @ result.newton_step, 0.0)))


def _statistics(result: LocalUncertainty, fit_objective: FitObjective, center: list[np.ndarray],
                masks: list[np.ndarray], residuals: list[np.ndarray], jac: list[np.ndarray],
                bandwidth: int | None) -> None:
    """Fill the statistics of ``result`` from residuals ``(n_s, 2)`` and Jacobians
    ``(n_s, 2, p)`` per scene."""
    objective, names = result.objective, result.parameter_names
    p = len(names)
    n_scenes = len(residuals)
    r_all = np.concatenate(residuals)
    J_all = np.concatenate(jac)
    m_nodes = r_all.shape[0]
    m = 2 * m_nodes
    result.n_nodes, result.n_residuals = m_nodes, m
    result.jacobian = J_all.reshape(m, p)
    dof = max(m_nodes - p / 2.0, 1.0)
    variance = np.sum(r_all ** 2, axis=0) / dof  # per kind
    variance = np.where(variance > 0, variance, np.finfo(float).tiny)
    result.residual_sd = np.sqrt(np.mean(r_all ** 2, axis=0))

    # Identifiability: SVD of the whitened Jacobian.
    Jw = (J_all / np.sqrt(variance)[None, :, None]).reshape(m, p)
    _, sv, Vt = np.linalg.svd(Jw, full_matrices=False)
    V = Vt.T
    result.singular_values, result.singular_vectors = sv, V
    determined = sv > result.flat_rtol * sv[0] if sv[0] > 0 else np.zeros(p, bool)
    result.rank = int(determined.sum())
    Vd, Vf = V[:, determined], V[:, ~determined]
    if Vf.shape[1]:
        canonical, pivots = _rref_directions(Vf.T)
        canonical[np.abs(canonical) < COMPONENT_TOL] = 0.0
        for k, row in enumerate(canonical):
            # The singular value of this canonical direction, relative to the largest.
            value = float(np.linalg.norm(Jw @ (row / np.linalg.norm(row))) / sv[0])
            result.flat_directions.append({"name": name_direction(row, names),
                                           "vector": row, "singular_value": value})
            result.suggest_fix.append(names[pivots[k]])
            result.alternatives.append([names[j] for j in np.flatnonzero(row)])

    def restricted_inverse(M: np.ndarray) -> np.ndarray:
        inner = Vd.T @ M @ Vd
        return Vd @ np.linalg.solve(inner, Vd.T) if Vd.shape[1] else np.zeros((p, p))

    fisher = Jw.T @ Jw
    result.covariance_gauss_newton = restricted_inverse(fisher)

    # Sandwich for the estimator used.  Objective = sum_i w_i rho(r_i) with per-scene weights
    # (a least-squares fit's residual vector weighs its scenes the same way, up to a common
    # factor that cancels here).
    weights = np.array([fit_objective._aggregate(np.eye(n_scenes)[s]) for s in range(n_scenes)])
    if objective == "e_a":
        weights = weights / np.array([len(r) for r in residuals])
    H = np.zeros((p, p))
    g_maps = []
    g: np.ndarray
    for s in range(n_scenes):
        r, J = residuals[s], jac[s]
        if result.estimator == "least_squares":
            # rho = |r|^2 / 2: Gauss-Newton Hessian J^T J, gradient J^T r.
            H += weights[s] * np.einsum("nkp,nkq->pq", J, J)
            g = np.einsum("nk,nkp->np", r, J)
        elif objective == "err":
            # E d/dtheta |r| = 2 f(0) J J^T: Gaussian kernel density of each kind at zero.
            for k in range(2):
                spread = min(np.std(r[:, k]), np.subtract(*np.percentile(r[:, k], [75, 25]))
                             / 1.349) or np.std(r[:, k]) or 1.0
                h = 1.06 * spread * len(r) ** -0.2
                density = np.exp(-0.5 * (r[:, k] / h) ** 2) / (math.sqrt(2 * math.pi) * h)
                H += weights[s] * 2.0 * np.einsum("n,ni,nj->ij", density, J[:, k], J[:, k])
            g = np.einsum("nk,nkp->np", np.sign(r), J)
        else:
            # rho = |r| (2-vector): E Hessian = E[1/|e|] I / 2 = sqrt(pi/2) / (2 sigma) for
            # isotropic Gaussian e with sd sigma per component.
            sigma = math.sqrt(max(float(np.mean(np.sum(r ** 2, axis=1))) / 2.0, 1e-300))
            H += weights[s] * math.sqrt(math.pi / 2.0) / (2.0 * sigma) * np.einsum(
                "nkp,nkq->pq", J, J)
            norm = np.linalg.norm(r, axis=1, keepdims=True)
            g = np.einsum("nk,nkp->np", r / np.where(norm > 0, norm, 1.0), J)
        g_map = np.zeros((*masks[s].shape, p))
        g_map[masks[s]] = weights[s] * g
        g_maps.append(g_map)

    # Spatial correlation of the residuals: bandwidth and effective sample size.
    maps = []
    for s in range(n_scenes):
        full = np.full(center[s].shape, np.nan)
        full[masks[s]] = residuals[s] / np.sqrt(variance)[None, :]
        maps.append(full)
    rho = _autocorrelation(maps, MAX_BANDWIDTH + 1)
    result.correlation_lag1 = float(rho[:, 0].mean())
    if bandwidth is None:
        threshold = max(0.1, 2.0 / math.sqrt(max(m_nodes, 1)))
        below = np.flatnonzero(rho.max(axis=0) < threshold)
        bandwidth = int(below[0]) if below.size else MAX_BANDWIDTH
    result.bandwidth_nodes = int(bandwidth)
    kernel = 1.0 - np.arange(1, bandwidth + 1) / (bandwidth + 1.0)
    inflation = float(np.prod([1.0 + 2.0 * np.sum(kernel * rho[a, :bandwidth])
                               for a in (0, 1)]))
    result.n_effective = float(m / max(inflation, 1.0))
    B = sum(_hac_sum(g_map, bandwidth) for g_map in g_maps)
    H_inv = restricted_inverse(0.5 * (H + H.T))
    result.hessian_inverse = H_inv
    covariance = H_inv @ B @ H_inv
    result.covariance = 0.5 * (covariance + covariance.T)

    gradient = sum(g_map.sum(axis=(0, 1)) for g_map in g_maps)
    result.newton_step = -H_inv @ gradient
    precision = restricted_inverse(result.covariance) if result.rank else np.zeros((p, p))
    result.distance_to_minimum = float(np.sqrt(max(
        result.newton_step @ precision @ result.newton_step, 0.0)))

    se = np.sqrt(np.clip(np.diag(result.covariance), 0.0, None))
    involved = (np.abs(Vf) > COMPONENT_TOL).any(axis=1) if Vf.shape[1] else np.zeros(p, bool)
    se[involved] = np.inf
    result.standard_errors = se
    with np.errstate(invalid="ignore", divide="ignore"):
        correlation = result.covariance / np.outer(se, se)
    correlation[involved, :] = np.nan
    correlation[:, involved] = np.nan
    result.correlation = correlation
    z = normal_quantile(result.level)
    result.interval = np.stack([result.estimate - z * se, result.estimate + z * se], axis=-1)

    # Gaussian residual log-likelihood, per-kind MLE variance, scaled to n_effective.
    mle = np.sum(r_all ** 2, axis=0) / m_nodes
    mle = np.where(mle > 0, mle, np.finfo(float).tiny)
    log_likelihood = -0.5 * m_nodes * float(np.sum(np.log(2 * math.pi * mle) + 1.0))
    result.log_likelihood_independent = log_likelihood
    log_likelihood *= result.n_effective / m
    k = result.rank + 2
    result.log_likelihood = log_likelihood
    result.aic = -2.0 * log_likelihood + 2.0 * k
    result.bic = -2.0 * log_likelihood + k * math.log(result.n_effective)

