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
from typing import TYPE_CHECKING, Any

import numpy as np

from orientflow.fitting.residuals import RESIDUAL_KINDS, residual_difference
from orientflow.fitting.uncertainty.covariance import statistics
from orientflow.fitting.uncertainty.directions import name_direction
from orientflow.fitting.uncertainty.edges import apply_edges
from orientflow.fitting.uncertainty.local_result import (
    FLAT_RTOL,
    LocalUncertainty,
    normal_quantile,
)

if TYPE_CHECKING:
    from orientflow.fitting.objective import FitObjective

# The record and its helpers are re-exported: callers import them from here.
__all__ = ["ESTIMATORS", "LocalUncertainty", "local_uncertainty", "name_direction",
           "normal_quantile"]

NOISE_PROBE_STEP = 1e-4   # relative step of the noise probe (ECnoise-style difference table)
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
        probe_maps = fit_objective.residual_maps(probe)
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
    statistics(result, fit_objective, center, masks, residuals, jac, bandwidth,
               _penalty_terms(fit_objective, z, step, lower, upper, estimator))
    result.at_bound = [names[j] for j in range(p)
                       if z[j] - lower[j] < step[j] or upper[j] - z[j] < step[j]]
    apply_edges(result, fit_objective, z, lower, upper)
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
    return fit_objective.residual_maps(np.array(points))


def _penalty_terms(fit_objective: FitObjective, z: np.ndarray, step: np.ndarray,
                   lower: np.ndarray, upper: np.ndarray, estimator: str
                   ) -> tuple[np.ndarray, np.ndarray, bool] | None:
    """What the fit's penalties add to the estimator's Hessian ``(p, p)`` and gradient
    ``(p,)`` at ``z`` (in the units :func:`~orientflow.fitting.uncertainty.covariance.
    statistics` builds them in), and whether eq. 3.20 is among them; None if nothing.

    - eq. 3.20 (least squares only): the fit's own residuals
      (:meth:`FitObjective.penalty_residuals`, one per part and sample) that are positive
      at ``z`` (a penalty fit at rest beyond the boundary balances them against the data),
      Gauss-Newton ``J^T J`` and ``J^T r``, differenced centrally with the Jacobian's steps
      (one-sidedly where the other side is 0, the hinge, or beyond a bound).  An entry that
      is 0 at ``z`` is a one-sided wall, taken as a bound
      (:func:`~orientflow.fitting.uncertainty.edges.apply_edges`); the objective charges
      eq. 3.20 linearly, a kink, and its estimator takes it as a bound too.
    - the law's own penalty P (a spline's smoothness), in both estimators: its Hessian and
      gradient by forward differences pointing into the box (exact for a quadratic P, as a
      spline's is), since P = r^2 with ``r = sqrt(P)`` has a rank-one Gauss-Newton Hessian
      and none at P = 0.  The objective adds P; least squares half of it (its residual
      vector holds ``sqrt(P)``), times the factor its data terms carry.
    No solve: the penalties are the law's."""
    p = z.size
    n_scenes = len(fit_objective.scenes)
    common = fit_objective._aggregate(np.eye(n_scenes)[0])
    hessian, gradient = np.zeros((p, p)), np.zeros(p)
    has_constraint = False
    r0 = fit_objective.penalty_residuals(z)[:-1]
    keep = r0 > 0
    if estimator == "least_squares" and keep.any():
        jacobian = np.zeros((r0.size, p))
        for j in range(p):
            e = np.zeros(p)
            e[j] = step[j]
            up_z, down_z = np.minimum(z + e, upper), np.maximum(z - e, lower)
            up = fit_objective.penalty_residuals(up_z)[:-1]
            down = fit_objective.penalty_residuals(down_z)[:-1]
            h_up, h_down = up_z[j] - z[j], z[j] - down_z[j]
            forward = (up - r0) / h_up if h_up > 0 else (r0 - down) / h_down
            backward = (r0 - down) / h_down if h_down > 0 else forward
            central = (up - down) / (h_up + h_down)
            jacobian[:, j] = np.where((up > 0) & (down > 0) & (h_up > 0) & (h_down > 0),
                                      central, np.where(up > 0, forward, backward))
        hessian += common * jacobian[keep].T @ jacobian[keep]
        gradient += common * jacobian[keep].T @ r0[keep]
        has_constraint = True
    own_hessian, own_gradient = _own_penalty_derivatives(fit_objective, z, lower, upper)
    if own_hessian is not None:
        factor = 0.5 * common if estimator == "least_squares" else 1.0
        hessian += factor * own_hessian
        gradient += factor * own_gradient
    if not has_constraint and own_hessian is None:
        return None
    return hessian, gradient, has_constraint


def _own_penalty_derivatives(fit_objective: FitObjective, z: np.ndarray, lower: np.ndarray,
                             upper: np.ndarray) -> tuple[np.ndarray | None, np.ndarray]:
    """Hessian ``(p, p)`` and gradient ``(p,)`` of the law's own penalty at ``z`` by forward
    differences of 1e-3 of each range, pointing into the box (exact for a quadratic
    penalty up to rounding); None and zeros when the penalty is 0 around ``z``."""
    def penalty(x: np.ndarray) -> float:
        return fit_objective.law.with_vector(fit_objective.full_vector(x)).penalty()

    p = z.size
    width = upper - lower
    h = 1e-3 * np.where(np.isfinite(width), width, np.maximum(np.abs(z), 1.0))
    h = np.where(z + 2 * h <= upper, h, -h)  # the stencil reaches z + 2 h
    shifted = [z + h[j] * np.eye(p)[j] for j in range(p)]
    p0 = penalty(z)
    single = np.array([penalty(x) for x in shifted])
    double = np.empty((p, p))
    for i in range(p):
        for j in range(i, p):
            double[i, j] = double[j, i] = penalty(shifted[i] + h[j] * np.eye(p)[j])
    if p0 == 0 and not single.any() and not double.any():
        return None, np.zeros(p)
    hessian = (double - single[:, None] - single[None, :] + p0) / np.outer(h, h)
    # f(z + h e_j) = f + g_j h + H_jj h^2 / 2 for a quadratic: the gradient without its bias.
    gradient = (single - p0) / h - 0.5 * np.diag(hessian) * h
    return 0.5 * (hessian + hessian.T), gradient
