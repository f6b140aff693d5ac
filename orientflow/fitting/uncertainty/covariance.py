"""The statistics of a local uncertainty from residuals and their Jacobian: identifiability
(SVD of the whitened Jacobian), the sandwich covariance of the estimator with the residuals'
spatial correlation (Bartlett-kernel, Conley-type), the Newton step to the local model's
minimum, intervals and the likelihood (see :mod:`orientflow.fitting.uncertainty.local`)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from orientflow.fitting.uncertainty.directions import COMPONENT_TOL, name_direction, rref_directions
from orientflow.fitting.uncertainty.local_result import LocalUncertainty, normal_quantile

if TYPE_CHECKING:
    from orientflow.fitting.objective import FitObjective

# Variance of the estimator over that of least squares, for Gaussian residuals (reported).
EFFICIENCY_FACTOR = {"err": math.pi / 2.0, "e_a": 4.0 / math.pi}
MAX_BANDWIDTH = 10        # nodes, cap of the automatic correlation bandwidth


def statistics(result: LocalUncertainty, fit_objective: FitObjective, center: list[np.ndarray],
                masks: list[np.ndarray], residuals: list[np.ndarray], jac: list[np.ndarray],
                bandwidth: int | None,
                penalty: tuple[np.ndarray, np.ndarray, bool] | None = None) -> None:
    """Fill the statistics of ``result`` from residuals ``(n_s, 2)`` and Jacobians
    ``(n_s, 2, p)`` per scene; ``penalty``: what the fit's penalties add to the estimator's
    Hessian ``(p, p)`` and gradient ``(p,)``, and whether eq. 3.20 is among them
    (``local._penalty_terms``): the Hessian and the gradient only, not the variance of the
    gradient (they are not noise)."""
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
        canonical, pivots = rref_directions(Vf.T)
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
    rho = autocorrelation(maps, MAX_BANDWIDTH + 1)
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
    gradient = sum(g_map.sum(axis=(0, 1)) for g_map in g_maps)
    if penalty is not None:
        # Already in the units of H and the gradient (local._penalty_terms).
        H_penalty, g_penalty, has_constraint = penalty
        H += H_penalty
        gradient = gradient + g_penalty
        result.constraint_in_estimator = has_constraint
    B = sum(hac_sum(g_map, bandwidth) for g_map in g_maps)
    H_inv = restricted_inverse(0.5 * (H + H.T))
    result.hessian_inverse = H_inv
    covariance = H_inv @ B @ H_inv
    result.covariance = 0.5 * (covariance + covariance.T)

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



def autocorrelation(maps: list[np.ndarray], max_lag: int) -> np.ndarray:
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


def hac_sum(g_map: np.ndarray, bandwidth: int) -> np.ndarray:
    """``sum_{i, j} K(i - j) g_i g_j^T`` of a map of score contributions ``(ny, nx, p)``
    (zero off the scored nodes) with the product Bartlett kernel of ``bandwidth``.

    The Bartlett weight of a lag, ``(1 - |d| / w)`` with ``w = bandwidth + 1``, is the share
    of the ``w`` windows of ``w`` nodes that hold two nodes ``d`` apart, so the sum is
    ``sum_c G_c G_c^T / w^2`` over the sums ``G_c`` of ``g`` in every ``w x w`` window that
    meets the map: one pass over the map instead of one per lag (same sum, to rounding)."""
    w = int(bandwidth) + 1
    ny, nx, p = g_map.shape
    # Window sums from cumulative sums, the map padded by w - 1 zeros on every side.
    padded = np.zeros((ny + 2 * w - 1, nx + 2 * w - 1, p))
    padded[w:w + ny, w:w + nx] = g_map
    cumulative = padded.cumsum(axis=0).cumsum(axis=1)
    windows = (cumulative[w:, w:] - cumulative[:-w, w:] - cumulative[w:, :-w]
               + cumulative[:-w, :-w]).reshape(-1, p)
    total = windows.T @ windows / w ** 2
    return 0.5 * (total + total.T)
