"""How well a fit determines a law's parameters, and whether a richer law earns its keep.

Local (after every fit, :func:`local_uncertainty`): the per-node residuals behind the
objective (:meth:`orientflow.scores.Scores.residuals`: two per node, the angle and ordering
differences of Err, or the two components of the tensor difference of E_A), their Jacobian
at the optimum by central differences (step from the measured noise of the residuals, all
perturbed laws solved as one batch through the fit's worker pool), and from it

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

Global (:func:`profile`, :func:`parametric_bootstrap`): the objective minimised over the
other parameters on a grid of one, and refits on replicates of the measurement noise; both
are independent jobs run by an :mod:`orientflow.fitting.executors` executor.  :func:`model_table`
compares laws fitted to the same scenes by an information criterion on the residuals.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from orientflow.laws.base import Law
from orientflow.projections import wrap_axial
from orientflow.scenes.scene import Scene

if TYPE_CHECKING:
    from orientflow.fitting.executors import Executor
    from orientflow.fitting.objective import FitObjective, _SceneTask
    from orientflow.fitting.results import FitResult
    from orientflow.optimizers.base import Optimizer

log = logging.getLogger(__name__)

# The two residuals per node of each objective (Scores.residuals).
RESIDUAL_KINDS = {"err": ("angle / (2 pi)", "ordering"),
                  "e_a": ("(D11 - D22) / sqrt(2) / |T|", "sqrt(2) D12 / |T|")}
# Variance of the estimator over that of least squares, for Gaussian residuals (reported).
EFFICIENCY_FACTOR = {"err": math.pi / 2.0, "e_a": 4.0 / math.pi}
FLAT_RTOL = 1e-4          # singular value / largest below this: a flat direction
COMPONENT_TOL = 1e-3      # |coefficient| below this is left out of a direction's name
MAX_BANDWIDTH = 10        # nodes, cap of the automatic correlation bandwidth
NOISE_PROBE_STEP = 1e-4   # relative step of the noise probe (ECnoise-style difference table)


# -- residuals of one (law, scene); module level so the fit's worker processes can run it --
def scene_residual_map(task: _SceneTask, law: Law, index: int) -> np.ndarray | None:
    """Residual map ``(ny, nx, 2)`` of ``law`` on scene ``index`` of a fit's task (NaN off
    the scored nodes), or None when the solve fails or leaves the realisable set."""
    from orientflow.schemes.march import SolverError, solve
    from orientflow.scores import score

    scene = task.scenes[index]
    try:
        with np.errstate(all="ignore"):
            solution = solve(scene, law, **task.solve_options[index])
    except (SolverError, FloatingPointError, np.linalg.LinAlgError):
        return None
    realisability = solution.diagnostics.realisability
    if realisability is not None and not realisability.ok:
        return None
    with np.errstate(all="ignore"):
        scores = score(solution, scene)
    if scores is None:  # a fit's scenes have measurements
        return None
    out = np.full((*scene.shape, 2), np.nan)
    out[scores.scored] = scores.residuals(task.objective)
    return out


def _difference(objective: str, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a - b`` of residual arrays ``(..., 2)``; Err's angle part modulo the axial period."""
    d = a - b
    if objective == "err":
        d = d.copy()
        d[..., 0] = wrap_axial(2.0 * np.pi * d[..., 0]) / (2.0 * np.pi)
    return d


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
            inverse expected Hessian of the objective (objective units).
        standard_errors: ``(p,)`` from ``covariance``, ``inf`` for a parameter involved in
            a flat direction; ``correlation`` ``(p, p)`` (NaN for those).
        level, interval: confidence level and ``(p, 2)`` intervals ``estimate -+ z se``.
        at_bound: names of parameters within one step of a bound (the local analysis does
            not hold for them).
        newton_step: ``(p,)`` the step ``-H^-1 g`` (g: the objective's gradient from the
            same Jacobian) to the minimum of the local model; ``distance_to_minimum`` its
            length in standard errors (Mahalanobis, ``covariance``): about 0 at a minimum,
            above 1 when the optimizer stopped short (warned).
        log_likelihood: Gaussian residual log-likelihood (MLE variance per kind) scaled by
            ``n_effective / n_residuals`` (``log_likelihood_independent``: unscaled);
            ``aic``, ``bic`` from it with ``rank + 2`` parameters (the determined
            combinations and the two variances).
    """

    parameter_names: list[str]
    estimate: np.ndarray
    objective: str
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
    newton_step: np.ndarray = field(default_factory=lambda: np.zeros(0))
    distance_to_minimum: float = float("nan")
    log_likelihood: float = float("nan")
    log_likelihood_independent: float = float("nan")
    aic: float = float("nan")
    bic: float = float("nan")

    @property
    def flat(self) -> bool:
        return bool(self.flat_directions)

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
        if self.distance_to_minimum > 1.0:
            step = ", ".join(f"{n} {d:+.3g}" for n, d in zip(self.parameter_names,
                                                               self.newton_step, strict=True))
            out.append(f"the fit stopped {self.distance_to_minimum:.1f} standard errors from "
                       f"the minimum of its local model (Newton step {step}): the optimizer "
                       "probably stopped short; refit from there or with a smaller optimizer.tol")
        if self.at_bound:
            out.append(f"parameters {self.at_bound} ended at a fit bound: their standard "
                       "errors assume an interior optimum and do not hold there")
        return out

    def table_markdown(self) -> str:
        """Parameter table: estimate, s.e., interval, and the correlation matrix."""
        z = _z(self.level)
        lines = [f"| parameter | estimate | s.e. | {100 * self.level:.0f} % interval "
                 "(estimate -+ " f"{z:.2f} s.e.) | s.e. Gauss-Newton |", "|---|---|---|---|---|"]
        gn = np.sqrt(np.clip(np.diag(self.covariance_gauss_newton), 0, None))
        for j, name in enumerate(self.parameter_names):
            se = self.standard_errors[j]
            interval = ("unbounded (flat)" if not np.isfinite(se) else
                        f"[{self.interval[j, 0]:.4g}, {self.interval[j, 1]:.4g}]")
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
        lines = [f"local uncertainty ({self.objective}, {self.n_nodes} nodes, "
                 f"{self.n_effective:.0f} effective residuals of {self.n_residuals}, "
                 f"correlation bandwidth {self.bandwidth_nodes} nodes): {se}",
                 f"determined combinations: {self.rank} of {len(self.parameter_names)}; "
                 f"condition number {self.condition_number:.3g}; weakest determined: "
                 + (self.direction_names()[self.rank - 1] if self.rank else "none")]
        lines += [f"flat: {d['name']}" for d in self.flat_directions]
        return "\n".join(lines)

    @property
    def condition_number(self) -> float:
        s = self.singular_values
        return float(s[0] / s[-1]) if s.size and s[-1] > 0 else math.inf

    def scalars(self) -> dict[str, Any]:
        """Attributes for ``result.h5`` (``/fit/uncertainty``)."""
        return {
            "ok": self.ok, "message": self.message, "objective": self.objective,
            "parameter_names": self.parameter_names, "residual_kinds": list(
                self.residual_kinds), "n_nodes": self.n_nodes,
            "n_residuals": self.n_residuals, "n_effective": self.n_effective,
            "bandwidth_nodes": self.bandwidth_nodes,
            "correlation_lag1": self.correlation_lag1, "noise": self.noise,
            "n_evaluations": self.n_evaluations, "wall_time_s": self.wall_time_s,
            "flat_rtol": self.flat_rtol, "rank": self.rank, "flat": self.flat,
            "flat_directions": [d["name"] for d in self.flat_directions],
            "suggest_fix": self.suggest_fix, "alternatives": self.alternatives,
            "level": self.level, "at_bound": self.at_bound,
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
                "standard_errors": self.standard_errors,
                "correlation": self.correlation, "interval": self.interval}


def _z(level: float) -> float:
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
                      bandwidth: int | None = None, level: float = 0.95
                      ) -> LocalUncertainty:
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

    Returns:
        The :class:`LocalUncertainty` (``ok`` False, with a message, when the residuals
        cannot be computed at or next to the best point).
    """
    start = time.perf_counter()
    objective = fit_objective.objective
    names = list(fit_objective.free_names)
    z = np.asarray(z, dtype=float)
    p = z.size
    result = LocalUncertainty(parameter_names=names, estimate=z.copy(), objective=objective,
                              residual_kinds=RESIDUAL_KINDS[objective], level=level,
                              flat_rtol=flat_rtol)
    typical = np.maximum(np.abs(z), 1.0)

    # Noise probe: 7 points along a fixed random direction, one batch.
    direction = np.random.default_rng(20261214).standard_normal(p)
    direction *= typical / np.linalg.norm(direction)
    offsets = np.arange(-3, 4) if np.all(z + 3 * NOISE_PROBE_STEP * np.abs(direction) <= upper) \
        and np.all(z - 3 * NOISE_PROBE_STEP * np.abs(direction) >= lower) else np.arange(0, 7)
    probe = z[None, :] + NOISE_PROBE_STEP * offsets[:, None] * direction[None, :]
    probe = np.clip(probe, lower, upper)
    center_index = int(np.flatnonzero(offsets == 0)[0])
    probe_maps = fit_objective.map_scenes(scene_residual_map, probe)
    result.n_evaluations = len(probe)
    if any(m is None for row in probe_maps for m in row):
        result.ok, result.message = False, ("the model fails to solve at or next to the best "
                                            "point")
        result.wall_time_s = time.perf_counter() - start
        return result
    center = probe_maps[center_index]
    masks = [np.all([np.isfinite(row[s]).all(-1) for row in probe_maps], axis=0)
             for s in range(len(center))]
    flat_probe = np.array([np.concatenate([_difference(objective, row[s][masks[s]],
                                                       center[s][masks[s]]).ravel()
                                           for s in range(len(center))]) for row in probe_maps])
    noise = max(_noise_level(flat_probe), np.finfo(float).eps)
    result.noise = noise
    # Central differences: error ~ noise / h + h^2 r''' / 6; with dimensionless residuals and
    # parameters of order one (r''' ~ 1) the best step is about noise^(1/3).
    step = np.clip(noise ** (1.0 / 3.0), 1e-6, 1e-2) * typical
    plus_ok = z + step <= upper
    minus_ok = z - step >= lower
    sign = np.where(plus_ok & minus_ok, 0, np.where(plus_ok, 1, -1))  # 0: central
    points = []
    for j in range(p):
        e = np.zeros(p)
        e[j] = step[j]
        if sign[j] == 0:
            points += [z + e, z - e]
        else:  # one-sided, second order: (-3 f0 + 4 f1 - f2) / (2 h)
            points += [z + sign[j] * e, z + 2 * sign[j] * e]
    jac_maps = fit_objective.map_scenes(scene_residual_map, np.array(points))
    result.n_evaluations += len(points)
    result.step = step
    if any(m is None for row in jac_maps for m in row):
        result.ok, result.message = False, "the model fails to solve next to the best point"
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
                d = _difference(objective, a, b) / (2 * step[j])
            else:
                d = (4 * _difference(objective, a, c) - _difference(objective, b, c)) / (
                    2 * sign[j] * step[j])
            columns.append(d)
        jac.append(np.stack(columns, axis=-1))
    residuals = [center[s][masks[s]] for s in range(n_scenes)]
    _statistics(result, fit_objective, center, masks, residuals, jac, bandwidth)
    result.at_bound = [names[j] for j in range(p)
                       if z[j] - lower[j] < step[j] or upper[j] - z[j] < step[j]]
    result.wall_time_s = time.perf_counter() - start
    return result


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

    # Sandwich for the estimator used.  Objective = sum_i w_i rho(r_i) with per-scene weights.
    weights = np.array([fit_objective._aggregate(np.eye(n_scenes)[s]) for s in range(n_scenes)])
    if objective == "e_a":
        weights = weights / np.array([len(r) for r in residuals])
    H = np.zeros((p, p))
    g_maps = []
    g: np.ndarray
    for s in range(n_scenes):
        r, J = residuals[s], jac[s]
        if objective == "err":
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
    z = _z(result.level)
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


# -- profiles and bootstrap: independent refits through an executor -------------------------
@dataclass
class RefitSpec:
    """One independent refit: what :func:`refit` needs (picklable for any executor)."""

    scenes: list[Scene]
    law: Law
    optimizer: Optimizer
    free: list[str]
    fit_options: dict[str, Any]
    uncertainty: bool = False
    replicate: dict[str, Any] | None = None  # {"seed": [..], "sigma": [..], "model_Q": [..]}


def replicate_scenes(scenes: Sequence[Scene], model_Q: Sequence[np.ndarray],
                     sigma: Sequence[float], seed: Sequence[int]) -> list[Scene]:
    """The scenes with measurement ``model_Q + noise``: independent Gaussian noise of sd
    ``sigma[s]`` on Q11 and Q12 (Q22 = -Q11), from ``numpy.random.default_rng(seed)``, as the
    packaged scenes' generator adds it."""
    rng = np.random.default_rng(list(seed))
    out = []
    for scene, Q, sd in zip(scenes, model_Q, sigma, strict=True):
        noise = sd * rng.standard_normal((*scene.shape, 2))
        measurement = np.array(Q, dtype=float, copy=True)
        measurement[..., 0, 0] += noise[..., 0]
        measurement[..., 1, 1] -= noise[..., 0]
        measurement[..., 0, 1] += noise[..., 1]
        measurement[..., 1, 0] += noise[..., 1]
        out.append(dataclasses.replace(scene, measurement=measurement))
    return out


def refit(spec: RefitSpec) -> dict[str, Any]:
    """Run one refit; returns plain arrays (the full parameter vector, objective, counts,
    and with ``spec.uncertainty`` the free parameters' standard errors)."""
    from orientflow.fitting.driver import fit

    scenes = spec.scenes
    if spec.replicate is not None:
        scenes = replicate_scenes(scenes, spec.replicate["model_Q"], spec.replicate["sigma"],
                                  spec.replicate["seed"])
    options = {**spec.fit_options, "num_workers": 1, "progress_interval_s": None}
    result = fit(scenes, spec.law, spec.optimizer, free=spec.free,
                 uncertainty=spec.uncertainty, **options)
    out = {"parameters": result.best_law.vector(), "objective": result.best_value,
           "n_evaluations": result.n_evaluations, "n_failures": result.n_failures,
           "wall_time_s": result.wall_time_s}
    if spec.uncertainty:
        u = result.uncertainty
        out["standard_errors"] = (u.standard_errors if u is not None and u.ok
                                  else np.full(len(spec.free), np.nan))
    return out


def _fit_options(fit: FitResult, extra: dict[str, Any] | None) -> dict[str, Any]:
    """The options that define a fit's objective (so refits minimise the same thing)."""
    options = {"objective": fit.objective, "reduce": fit.reduce,
               "constraints": fit.constraints}
    options.update(extra or {})
    return options


@dataclass
class Profile:
    """Profile of the objective along one parameter.

    Attributes:
        parameter: the profiled parameter; ``values`` ``(n,)`` its grid.
        objective: ``(n,)`` the objective minimised over the other free parameters.
        others: ``(n, n_parameters)`` the minimising full parameter vectors.
        best_value: the fit's objective; ``threshold``: the rise of the objective that
            bounds the profile interval at ``level`` (calibrated by the local covariance:
            ``z^2 cov_jj / (2 (H^-1)_jj)``; NaN without a local uncertainty);
            ``interval``: the grid's range where ``objective - best_value <= threshold``.
        n_evaluations, wall_time_s: cost of all its refits.
    """

    parameter: str
    values: np.ndarray
    objective: np.ndarray
    others: np.ndarray
    best_value: float
    threshold: float = float("nan")
    interval: tuple[float, float] = (float("nan"), float("nan"))
    level: float = 0.95
    n_evaluations: int = 0
    wall_time_s: float = 0.0


def profile(fit_result: FitResult, scenes: Sequence[Scene], parameter: str, *,
            optimizer: Optimizer, values: np.ndarray | None = None, points: int = 9,
            width: float = 3.0, executor: Executor | None = None,
            fit_options: dict[str, Any] | None = None) -> Profile:
    """Profile likelihood of ``parameter``: on a grid of its values, the objective minimised
    over the fit's other free parameters (each point an independent refit, warm-started at
    the local linear prediction of the others).

    Args:
        fit_result: the :class:`~orientflow.fitting.FitResult` (its best law, free
            parameters, objective and local uncertainty).
        scenes: the scenes it was fitted to.
        parameter: one of its free parameters.
        optimizer: minimises the others at each point (e.g. ``NelderMead(budget=200)``).
        values: the grid; default ``points`` values over ``estimate -+ width * s.e.``
            (``-+ width * 0.1 * max(|estimate|, 1)`` when the s.e. is unbounded or missing).
        executor: an :mod:`orientflow.fitting.executors` executor (default: in this process).
        fit_options: extra keyword arguments of :func:`orientflow.fitting.fit`
            (``solve_options``, ``bounds``, ...).
    """
    from orientflow.fitting.executors import SerialExecutor

    start = time.perf_counter()
    free = list(fit_result.free_parameters)
    if parameter not in free:
        raise ValueError(f"profile parameter {parameter!r} is not a free parameter of the fit "
                         f"({free})")
    if len(free) < 2:
        raise ValueError("a profile minimises over the other free parameters, and this fit "
                         f"has only {free}: its profile is the objective itself")
    law = fit_result.best_law
    names = list(law.parameters)
    j_free = free.index(parameter)
    j = names.index(parameter)
    estimate = law.vector()
    local = fit_result.uncertainty
    se = local.standard_errors[j_free] if local is not None and local.ok else math.nan
    if values is None:
        half = width * (se if np.isfinite(se) else 0.1 * max(abs(estimate[j]), 1.0))
        values = estimate[j] + np.linspace(-half, half, points)
    values = np.asarray(values, dtype=float)
    lower, upper = law.bounds()
    others = [n for n in free if n != parameter]
    index_others = [names.index(n) for n in others]
    # Warm start: x_others(t) = x_hat_others + slope (t - t_hat), slope from the Fisher
    # information on the free parameters (exact along a flat direction).
    slope = np.zeros(len(others))
    if local is not None and local.ok and others:
        fisher = (local.jacobian.T @ local.jacobian)
        o = [free.index(n) for n in others]
        slope = -np.linalg.lstsq(fisher[np.ix_(o, o)], fisher[o, j_free], rcond=None)[0]
    specs = []
    for t in values:
        x = estimate.copy()
        x[j] = t
        x[index_others] = np.clip(estimate[index_others] + slope * (t - estimate[j]),
                                  lower[index_others], upper[index_others])
        specs.append(RefitSpec(list(scenes), law.with_vector(x), optimizer, others,
                               _fit_options(fit_result, fit_options)))
    executor = executor or SerialExecutor()
    outcomes = executor.map(refit, specs)
    result = Profile(parameter=parameter, values=values,
                     objective=np.array([o["objective"] for o in outcomes]),
                     others=np.array([o["parameters"] for o in outcomes]),
                     best_value=float(fit_result.best_value),
                     level=local.level if local is not None else 0.95,
                     n_evaluations=int(sum(o["n_evaluations"] for o in outcomes)))
    if local is not None and local.ok and np.isfinite(se):
        # Near the optimum the profile rises as (t - t_hat)^2 / (2 (H^-1)_jj); the interval
        # at the level is t_hat -+ z se, so the threshold is z^2 se^2 / (2 (H^-1)_jj).
        H_inv_jj = float(local.hessian_inverse[j_free, j_free])
        if H_inv_jj > 0:
            result.threshold = _z(result.level) ** 2 * se ** 2 / (2.0 * H_inv_jj)
            inside = values[result.objective - result.best_value <= result.threshold]
            if inside.size:
                result.interval = (float(inside.min()), float(inside.max()))
    result.wall_time_s = time.perf_counter() - start
    return result


def model_Q(scenes: Sequence[Scene], law: Law, solve_options: dict[str, Any] | None = None
            ) -> list[np.ndarray]:
    """The measurement ``law`` predicts on each scene: Q ``(ny, nx, 2, 2)`` in the scene's
    stored convention (what a noise-free measurement would have held)."""
    from orientflow.projections import from_symmetry_axis, project_2d, traceless_form
    from orientflow.schemes.march import solve

    options = {**(solve_options or {}), "on_failure": "mask"}
    out = []
    for scene in scenes:
        A = solve(scene, law, **options).A
        out.append(from_symmetry_axis(traceless_form(project_2d(A)), scene.r_g,
                                      scene.measurement_convention))
    return out


def noise_sigma(scenes: Sequence[Scene], predicted: Sequence[np.ndarray]) -> list[float]:
    """Per scene, the sd of the measurement noise on Q11 and Q12: the declared one
    (``provenance["noise"]`` of kind ``"gaussian"``) or else the root mean square of
    ``measurement - predicted`` over the window's measured nodes (which includes any model
    error, so replicates are then noisier than the measurement noise alone)."""
    out = []
    for scene, Q in zip(scenes, predicted, strict=True):
        declared = (scene.provenance or {}).get("noise") or {}
        if declared.get("kind") == "gaussian" and declared.get("sigma") is not None:
            out.append(float(declared["sigma"]))
            continue
        mask = scene.window_mask()
        if scene.measurement_valid is not None:
            mask &= scene.measurement_valid
        d = (scene.measurement - Q)[mask]
        d = d[np.isfinite(d).all(axis=(-1, -2))]
        out.append(float(np.sqrt(np.mean(d[:, 0, 0] ** 2 + d[:, 0, 1] ** 2) / 2.0)))
    return out


@dataclass
class Bootstrap:
    """A seeded parametric bootstrap: refits on replicates ``model(generating law) + noise``.

    Attributes:
        parameter_names: the free parameters; ``generating`` ``(p,)`` their values in the
            law that generated the replicates (the fit's estimate by default).
        estimates: ``(B, p)`` refitted values; ``objective`` ``(B,)``; ``standard_errors``
            ``(B, p)`` each refit's local s.e. (NaN when not computed).
        sigma: noise sd per scene; ``seed``: replicate k uses ``default_rng([seed, k])``.
        level: of the intervals; ``coverage`` ``(p,)``: share of refits whose
            ``estimate -+ z se`` interval holds the generating value (NaN without s.e.).
        n_evaluations, wall_time_s, executor: cost and where it ran.
    """

    parameter_names: list[str]
    generating: np.ndarray
    estimates: np.ndarray
    objective: np.ndarray
    standard_errors: np.ndarray
    sigma: list[float]
    seed: int
    level: float = 0.95
    n_evaluations: int = 0
    wall_time_s: float = 0.0
    executor: str = ""

    @property
    def mean(self) -> np.ndarray:
        return self.estimates.mean(axis=0)

    @property
    def sd(self) -> np.ndarray:
        return self.estimates.std(axis=0, ddof=1)

    @property
    def percentile_interval(self) -> np.ndarray:
        """``(p, 2)`` the central ``level`` interval of the refitted values."""
        tail = 50.0 * (1.0 - self.level)
        return np.percentile(self.estimates, [tail, 100.0 - tail], axis=0).T

    @property
    def coverage(self) -> np.ndarray:
        z = _z(self.level)
        with np.errstate(invalid="ignore"):
            inside = np.abs(self.estimates - self.generating) <= z * self.standard_errors
        known = np.isfinite(self.standard_errors)
        return np.where(known.any(axis=0), (inside & known).sum(0) / np.maximum(
            known.sum(0), 1), np.nan)

    def table_markdown(self, local: LocalUncertainty | None = None) -> str:
        """Bootstrap summary per parameter, beside the local s.e. when given."""
        lines = [f"| parameter | generating | bootstrap mean | bias | bootstrap sd | median "
                 f"local s.e. | local s.e. of the fit | {100 * self.level:.0f} % percentile "
                 f"interval | coverage of local {100 * self.level:.0f} % intervals |",
                 "|---|---|---|---|---|---|---|---|---|"]
        median_se = np.nanmedian(self.standard_errors, axis=0) if np.isfinite(
            self.standard_errors).any() else np.full(len(self.parameter_names), np.nan)
        interval, coverage = self.percentile_interval, self.coverage
        for j, name in enumerate(self.parameter_names):
            own = local.standard_errors[j] if local is not None and local.ok else math.nan
            lines.append(f"| {name} | {self.generating[j]:.5g} | {self.mean[j]:.5g} | "
                         f"{self.mean[j] - self.generating[j]:.2g} | {self.sd[j]:.3g} | "
                         f"{median_se[j]:.3g} | {own:.3g} | [{interval[j, 0]:.4g}, "
                         f"{interval[j, 1]:.4g}] | {coverage[j]:.2f} |")
        return "\n".join(lines) + "\n"


def parametric_bootstrap(fit_result: FitResult, scenes: Sequence[Scene], *,
                         optimizer: Optimizer,
                         n_replicates: int = 50, seed: int = 0,
                         generating: Law | None = None,
                         sigma: Sequence[float] | None = None,
                         standard_errors: bool = True, executor: Executor | None = None,
                         fit_options: dict[str, Any] | None = None,
                         level: float = 0.95) -> Bootstrap:
    """Refit on ``n_replicates`` replicates of the measurement noise (seeded).

    Replicate k's measurement on every scene is the prediction of ``generating`` (default:
    the fitted law) plus Gaussian noise of sd ``sigma`` (default :func:`noise_sigma`) from
    ``numpy.random.default_rng([seed, k])``; each is refitted from ``generating`` with
    ``optimizer`` and the fit's objective and free parameters.  The refits are independent
    jobs of ``executor``, so the numbers do not depend on where they run.

    Args:
        fit_result, scenes: the fit and its scenes.
        optimizer: refits with this (e.g. the fit's own optimizer).
        standard_errors: compute each refit's local s.e. too (for coverage).
        fit_options: extra keyword arguments of :func:`orientflow.fitting.fit`
            (``solve_options``, ``bounds``, ...).
    """
    from orientflow.fitting.executors import SerialExecutor

    start = time.perf_counter()
    law = generating or fit_result.best_law
    options = _fit_options(fit_result, fit_options)
    predicted = model_Q(scenes, law, options.get("solve_options"))
    sigma = list(sigma) if sigma is not None else noise_sigma(scenes, predicted)
    free = list(fit_result.free_parameters)
    specs = [RefitSpec(list(scenes), law, optimizer, free, options, standard_errors,
                       {"seed": [int(seed), k], "sigma": sigma, "model_Q": predicted})
             for k in range(int(n_replicates))]
    executor = executor or SerialExecutor()
    outcomes = executor.map(refit, specs)
    names = list(law.parameters)
    index = [names.index(n) for n in free]
    return Bootstrap(
        parameter_names=free, generating=law.vector()[index],
        estimates=np.array([o["parameters"][index] for o in outcomes]),
        objective=np.array([o["objective"] for o in outcomes]),
        standard_errors=np.array([o.get("standard_errors", np.full(len(free), np.nan))
                                  for o in outcomes]),
        sigma=sigma, seed=int(seed), level=level,
        n_evaluations=int(sum(o["n_evaluations"] for o in outcomes)),
        wall_time_s=time.perf_counter() - start, executor=executor.describe())


# -- model comparison ---------------------------------------------------------------------
MODEL_COLUMNS = ("law", "scenes", "objective", "value", "n_free", "rank", "n_residuals",
                 "n_effective", "log_likelihood", "aic", "bic", "delta_aic", "delta_bic")


def model_rows(entries: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows of the model comparison from ``{"law", "scenes", "objective", "value",
    "n_free", **LocalUncertainty.scalars()}`` dicts; ``delta_aic``/``delta_bic`` against
    the best law among those fitted to the same scenes with the same objective."""
    rows = []
    for entry in entries:
        row = {key: entry.get(key, math.nan) for key in MODEL_COLUMNS}
        row["_raw"] = entry.get("log_likelihood_independent", math.nan)
        rows.append(row)
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for row in rows:
        groups.setdefault((row["scenes"], row["objective"]), []).append(row)
    for group in groups.values():
        # One effective sample for the whole group (its most correlated member's), so that
        # every law is judged on the same footing.
        ratio = min(r["n_effective"] / r["n_residuals"] for r in group)
        for r in group:
            k = r["rank"] + 2
            r["n_effective"] = ratio * r["n_residuals"]
            r["log_likelihood"] = ratio * r.pop("_raw")
            r["aic"] = -2.0 * r["log_likelihood"] + 2.0 * k
            r["bic"] = -2.0 * r["log_likelihood"] + k * math.log(r["n_effective"])
        for criterion in ("aic", "bic"):
            known = [r[criterion] for r in group if np.isfinite(r[criterion])]
            best = min(known) if known else math.nan
            for r in group:
                r[f"delta_{criterion}"] = r[criterion] - best
    return sorted(rows, key=lambda r: (r["scenes"], r["objective"], r["aic"]))


def model_entry(fit_result: FitResult) -> dict[str, Any]:
    """The model-comparison entry of a :class:`~orientflow.fitting.FitResult`."""
    u = fit_result.uncertainty
    return {**(u.scalars() if u is not None else {}),
            "law": fit_result.best_law.name, "scenes": ",".join(fit_result.scene_names),
            "objective": f"{fit_result.reduce} {fit_result.objective}",
            "value": fit_result.best_value, "n_free": len(fit_result.free_parameters)}


def models_markdown(rows: Sequence[dict[str, Any]]) -> str:
    """The model-comparison table as Markdown (numbers to 4 significant digits)."""
    head = ("| law | scenes | objective | value | free | determined | residuals | "
            "effective | log-lik. | AIC | BIC | dAIC | dBIC |")
    lines = [head, "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]

    def cell(value: Any) -> str:
        if isinstance(value, float):
            return "" if not np.isfinite(value) else f"{value:.4g}"
        return str(value)

    for row in rows:
        lines.append("| " + " | ".join(cell(row[c]) for c in MODEL_COLUMNS) + " |")
    return "\n".join(lines) + "\n"


MODEL_NOTE = (
    "Log-likelihood: Gaussian residuals with one maximum-likelihood variance per residual "
    "kind, at the fitted parameters (which minimise the objective, not the squared "
    "residuals), multiplied by n_effective / n_residuals because neighbouring nodes are "
    "correlated (n_effective divides the residual count by the variance inflation of their "
    "spatial correlation, summed with a Bartlett kernel over the estimated bandwidth). "
    "AIC = -2 logL + 2 k, BIC = -2 logL + k ln(n_effective), k = determined combinations + "
    "2 variances; flat directions cost nothing because they fit nothing.  Rows of the same "
    "scenes and objective share one effective sample (the smallest n_effective / n_residuals "
    "among them); compare only within such a group.  dAIC > 10 is strong evidence against a "
    "law; with model error far above the noise (lift, closure) prefer the bootstrap and "
    "held-out scenes to any criterion.")


# -- twin experiments ----------------------------------------------------------------------
def twin_scenes(truth: Law, cases: Sequence[tuple[str, float, float]], *, noise: float = 0.02,
                seed: int = 0, nx: int = 16, ny: int = 24, spacing: float = 8.6,
                solve_options: dict[str, Any] | None = None) -> list[Scene]:
    """Coarse analytic hoppers measured from ``truth`` plus declared Gaussian noise: scenes
    whose generating parameters are known, for checking what a fit recovers.

    Args:
        truth: the law that makes the measurement (solved with ``solve_options``, default
            the ``solve`` default scheme, on the same grid: no discretisation mismatch).
        cases: ``(name, r_g, outlet_width_mm)`` per scene.
        noise: sd of the noise on Q11 and Q12 (Q22 = -Q11), as the packaged scenes'.
        seed: the noise is :func:`replicate_scenes` with ``seed = [seed, 0]``.
        nx, ny, spacing: the grid (nodes, mm); the whole grid is scored.

    Returns:
        One scene per case, its provenance holding ``truth`` and ``noise``.
    """
    from orientflow.scenes.hopper import kinematic_hopper

    scenes = [kinematic_hopper(nx=nx, ny=ny, spacing=spacing, r_g=r_g, outlet_width=width,
                               name=name) for name, r_g, width in cases]
    predicted = model_Q(scenes, truth, solve_options)
    noisy = replicate_scenes(scenes, predicted, [noise] * len(scenes), [seed, 0])
    for scene in noisy:
        scene.provenance = {**scene.provenance, "synthetic": True,
                            "truth": {"law": truth.name, "parameters": dict(truth.values)},
                            "noise": {"kind": "gaussian", "sigma": noise, "seed": seed}}
    return noisy
