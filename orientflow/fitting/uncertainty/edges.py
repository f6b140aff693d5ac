"""The edges of a local uncertainty: the fit bounds and thesis eq. 3.20 (intervals clipped
at them, where the eq. 3.20 boundary lies and its outward gradient, the Newton step kept on
the admissible side of active constraints)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from orientflow.fitting.uncertainty.local_result import LocalUncertainty

if TYPE_CHECKING:
    from orientflow.fitting.objective import FitObjective

BOUNDARY_BISECTIONS = 40  # halvings locating the eq. 3.20 boundary along a parameter


def violation(fit_objective: FitObjective, x: np.ndarray) -> float:
    """Thesis eq. 3.20 violation of the law at the free vector ``x`` ``(p,)`` on the fit's
    shape ratios (inf when the law rejects the parameters)."""
    try:
        law = fit_objective.law.with_vector(fit_objective.full_vector(x))
    except ValueError:
        return math.inf
    return law.eq320_violation(fit_objective.r_g_values)


def outward_gradient(fit_objective: FitObjective, x: np.ndarray, step: np.ndarray,
                      lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, bool]:
    """The gradient ``(p,)`` of the eq. 3.20 violation at ``x`` on the boundary (differenced
    towards the side where it grows: it is a hinge, 0 on the admissible side), and whether
    the boundary lies within one ``step`` of ``x`` along some parameter."""
    p = x.size
    v0 = violation(fit_objective, x)
    gradient = np.zeros(p)
    near = v0 > 0
    for j in range(p):
        e = np.zeros(p)
        e[j] = step[j]
        up = violation(fit_objective, np.minimum(x + e, upper))
        down = violation(fit_objective, np.maximum(x - e, lower))
        near |= up > 0 or down > 0
        if not (np.isfinite(up) and np.isfinite(down)):
            continue
        if v0 > 0 and up > 0 and down > 0:
            gradient[j] = (up - down) / (2.0 * step[j])
        elif up > v0 or down > v0:
            gradient[j] = (up - v0) / step[j] if up >= down else -(down - v0) / step[j]
    return gradient, bool(near)


def to_boundary(fit_objective: FitObjective, inside: np.ndarray, outside: np.ndarray
                 ) -> np.ndarray:
    """The point on the segment from an admissible ``inside`` to a violating ``outside``
    where the eq. 3.20 violation starts, by bisection (to ``2^-BOUNDARY_BISECTIONS`` of the
    segment), on the admissible side."""
    inside, outside = inside.copy(), outside.copy()
    for _ in range(BOUNDARY_BISECTIONS):
        middle = 0.5 * (inside + outside)
        if violation(fit_objective, middle) > 0:
            outside = middle
        else:
            inside = middle
    return inside


def apply_edges(result: LocalUncertainty, fit_objective: FitObjective, z: np.ndarray,
           lower: np.ndarray, upper: np.ndarray) -> None:
    """Take the fit bounds and thesis eq. 3.20 into account in ``result`` (filled by
    :func:`~orientflow.fitting.uncertainty.covariance.statistics`): the intervals clipped
    to the bounds and to the eq. 3.20 boundary (located by bisection along each parameter);
    whether the boundary is within a step or within an interval of the estimate, and its
    outward gradient there; the Newton step restricted to the admissible side of the active
    bounds, of the sides where the model fails to solve, and (for a constrained fit whose
    estimator does not hold the penalty) of eq. 3.20, and its distance in standard
    errors."""
    p = z.size
    step = result.step
    v0 = violation(fit_objective, z)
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
            if not np.isfinite(x[j]) or violation(fit_objective, x) == 0:
                continue
            # From the estimate to the boundary; for an estimate beyond it (a penalty fit
            # rests a little beyond) from the interval's other end if that is admissible.
            # An interval wholly beyond eq. 3.20 stays, and the warnings say the fitted law
            # violates it.
            inside = z
            if v0 > 0:
                inside = z.copy()
                inside[j] = interval[j, 1 - side]
                if not violation(fit_objective, inside) == 0:
                    continue
            boundary = to_boundary(fit_objective, inside, x)
            interval[j, side] = boundary[j]
            crossings.append((abs(boundary[j] - z[j]) / result.standard_errors[j], boundary))
            if "eq. 3.20" not in reasons:
                reasons.append("eq. 3.20")
        if reasons:
            result.clipped[name] = " and ".join(reasons)
    result.interval = interval

    # Where the boundary is: at the estimate (within a step), across the Newton step, or
    # across an interval (the nearest crossing).
    gradient, near = outward_gradient(fit_objective, z, step, lower, upper)
    delta = result.newton_step
    limit = -v0
    if not near and v0 == 0 and np.isfinite(delta).all() and violation(
            fit_objective, z + delta) > 0:
        crossing = to_boundary(fit_objective, z, z + delta)
        gradient = outward_gradient(fit_objective, crossing, step, lower, upper)[0]
        limit = float(gradient @ (crossing - z))  # linearised at the crossing
    elif not near and crossings:
        gradient = outward_gradient(fit_objective, min(crossings, key=lambda c: c[0])[1],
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
    # (A least-squares estimator that holds the penalty residual has its own minimum beyond
    # the boundary: the penalty is in its Newton step already.)
    if (fit_objective.constraints != "none" and not result.constraint_in_estimator
            and np.isfinite(v0) and np.any(gradient) and gradient @ delta > limit):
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
