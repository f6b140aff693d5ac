"""Profiles and the parametric bootstrap: independent refits through an executor.

Each profile point and each bootstrap replicate is one refit (:class:`RefitSpec`, run by
:func:`refit`, picklable for any :mod:`orientflow.fitting.executors` executor), so the
numbers do not depend on where they run.  These refit, so they lie above the fit driver;
what they return (:class:`~orientflow.fitting.uncertainty.profiles.Profile`,
:class:`~orientflow.fitting.uncertainty.bootstrap.Bootstrap`) lies below it, in the
:class:`~orientflow.fitting.results.FitResult`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

# The module, not its `fit`: the fit driver imports the local uncertainty, whose package's
# __init__ imports this module, so `fit` is not yet defined when the driver is imported first.
from orientflow.fitting import driver
from orientflow.fitting.executors import Executor, SerialExecutor
from orientflow.fitting.inlet import with_fractions
from orientflow.fitting.uncertainty.bootstrap import Bootstrap
from orientflow.fitting.uncertainty.local import LocalUncertainty, normal_quantile
from orientflow.fitting.uncertainty.profiles import Profile
from orientflow.fitting.uncertainty.replicates import model_Q, noise_sigma, replicate_scenes
from orientflow.laws.base import Law
from orientflow.optimizers.base import Evaluations, Optimizer
from orientflow.scenes.scene import Scene

if TYPE_CHECKING:
    from orientflow.fitting.results import FitResult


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
    # Also the refit's residual sum of squares (a profile of a least-squares fit).
    sum_of_squares: bool = False



def refit(spec: RefitSpec) -> dict[str, Any]:
    """Run one refit; returns plain arrays (the full parameter vector, objective, counts,
    and with ``spec.uncertainty`` the free parameters' standard errors)."""
    scenes = spec.scenes
    if spec.replicate is not None:
        scenes = replicate_scenes(scenes, spec.replicate["model_Q"], spec.replicate["sigma"],
                                  spec.replicate["seed"])
    options: dict[str, Any] = {**spec.fit_options, "num_workers": 1,
                               "progress_interval_s": None}
    optimizer = _LowestSumOfSquares(spec.optimizer) if spec.sum_of_squares else spec.optimizer
    result = driver.fit(scenes, spec.law, optimizer, free=spec.free,
                 uncertainty=spec.uncertainty, **options)
    out = {"parameters": result.best_law.vector(), "objective": result.best_value,
           "n_evaluations": result.n_evaluations, "n_failures": result.n_failures,
           "wall_time_s": result.wall_time_s}
    if spec.sum_of_squares:
        # What a least-squares refit minimised, at its minimum (the evaluation of lowest Err,
        # the fit's best, is often a Jacobian's difference point beside it).
        report = result.optimizer_report
        x = spec.law.vector()
        names = list(spec.law.parameters)
        for name, value in zip(spec.free, report["lowest_sum_of_squares_at"], strict=False):
            x[names.index(name)] = value
        out["parameters"], out["sum_of_squares"] = x, float(report["sum_of_squares"])
    if spec.uncertainty:
        u = result.uncertainty
        # By name: the refit's free vector may hold more than the law's parameters.
        out["standard_errors"] = (
            np.array([u.standard_errors[u.parameter_names.index(n)] for n in spec.free])
            if u is not None and u.ok else np.full(len(spec.free), np.nan))
        out["stalled"] = u is not None and u.ok and not u.standard_errors_valid
        out["uncertainty_message"] = u.message if u is not None and not u.ok else ""
    return out


class _LowestSumOfSquares(Optimizer):
    """Runs a least-squares optimizer and reports, beside its own report, the lowest sum of
    squares of the residual vectors it evaluated (``sum_of_squares``) and where
    (``lowest_sum_of_squares_at``, the free vector)."""

    name = "lowest_sum_of_squares"
    needs_residuals = True

    def __init__(self, inner: Optimizer) -> None:
        super().__init__(budget=inner.budget, time_limit_s=inner.time_limit_s)
        self.inner = inner

    def _run(self, evaluations: Evaluations, x0: np.ndarray, lower: np.ndarray,
             upper: np.ndarray) -> str:
        lowest: dict[str, Any] = {"sum_of_squares": math.inf, "at": x0}
        evaluate = evaluations.residuals

        def residuals(X: np.ndarray) -> np.ndarray:
            R = evaluate(X)
            for x, r in zip(np.atleast_2d(X), R, strict=False):
                if float(r @ r) < lowest["sum_of_squares"]:
                    lowest.update(sum_of_squares=float(r @ r), at=np.array(x, dtype=float))
            return R

        evaluations.residuals = residuals  # type: ignore[method-assign]
        self.inner.report = {}
        try:
            return self.inner._run(evaluations, x0, lower, upper)
        finally:
            self.report = {**self.inner.report, "sum_of_squares": lowest["sum_of_squares"],
                           "lowest_sum_of_squares_at": lowest["at"].tolist()}


class _ResidualProbe(Optimizer):
    """Evaluates the residual vector at the start once and reports its sum of squares."""

    name = "residual_probe"
    needs_residuals = True

    def __init__(self) -> None:
        super().__init__(budget=1)

    def _run(self, evaluations: Evaluations, x0: np.ndarray, lower: np.ndarray,
             upper: np.ndarray) -> str:
        r = evaluations.residuals(x0[None, :])[0]
        # The last entry holds the penalties; the others are the data's residuals.
        self.report.update(sum_of_squares=float(r @ r), n_residuals=int(r.size - 1))
        return "probed"


def sum_of_squares(scenes: Sequence[Scene], law: Law, fractions: dict[str, float],
                   free: list[str], fit_options: dict[str, Any]) -> tuple[float, int]:
    """``(S, m)``: the sum of squares of a least-squares fit's residual vector
    (:meth:`~orientflow.fitting.FitObjective.evaluate_residuals`, penalties included) for
    ``law`` on ``scenes`` with the inlet fractions ``fractions`` (by scene name), and the
    number of data residuals in it.  One solve per scene."""
    options: dict[str, Any] = {**fit_options, "inlet_fraction": "fixed", "num_workers": 1,
                               "progress_interval_s": None}
    probe = _ResidualProbe()
    driver.fit(with_fractions(list(scenes), fractions), law, probe, free=free, uncertainty=False,
        **options)
    return float(probe.report["sum_of_squares"]), int(probe.report["n_residuals"])


def refit_options(fit: FitResult, extra: dict[str, Any] | None) -> dict[str, Any]:
    """The options that define a fit's objective (so refits minimise the same thing)."""
    options = {"objective": fit.objective, "reduce": fit.reduce,
               "constraints": fit.constraints, "inlet_fraction": fit.inlet_fraction}
    options.update(extra or {})
    return options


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
    start = time.perf_counter()
    # The law's free parameters (a refit frees any non-law ones, e.g. inlet fractions, itself).
    free = [n for n in fit_result.free_parameters if n in fit_result.best_law.parameters]
    if parameter not in free:
        raise ValueError(f"profile parameter {parameter!r} is not a free parameter of the fit "
                         f"({free})")
    if len(free) < 2:
        raise ValueError("a profile minimises over the other free parameters, and this fit "
                         f"has only {free}: its profile is the objective itself")
    law = fit_result.best_law
    names = list(law.parameters)
    j = names.index(parameter)
    estimate = law.vector()
    local = fit_result.uncertainty
    if local is not None and not local.ok:
        local = None
    # The local uncertainty's free vector may hold more than the law's parameters (e.g.
    # inlet fractions): index it by name.
    local_names = local.parameter_names if local is not None else []
    j_free = local_names.index(parameter) if local is not None else -1
    se = local.standard_errors[j_free] if local is not None else math.nan
    if values is None:
        half = width * (se if np.isfinite(se) else 0.1 * max(abs(estimate[j]), 1.0))
        values = estimate[j] + np.linspace(-half, half, points)
    values = np.sort(np.asarray(values, dtype=float))
    lower, upper = law.bounds()
    others = [n for n in free if n != parameter]
    index_others = [names.index(n) for n in others]
    # Warm start: x_others(t) = x_hat_others + slope (t - t_hat), slope from the Fisher
    # information on the free parameters (exact along a flat direction).
    slope = np.zeros(len(others))
    if local is not None and others:
        # Regress on every other entry of the local free vector, then keep the law's.
        fisher = (local.jacobian.T @ local.jacobian)
        o = [k for k in range(len(local_names)) if k != j_free]
        full_slope = -np.linalg.lstsq(fisher[np.ix_(o, o)], fisher[o, j_free], rcond=None)[0]
        slope = full_slope[[[local_names[k] for k in o].index(n) for n in others]]
    specs = []
    for t in values:
        x = estimate.copy()
        x[j] = t
        x[index_others] = np.clip(estimate[index_others] + slope * (t - estimate[j]),
                                  lower[index_others], upper[index_others])
        specs.append(RefitSpec(list(scenes), law.with_vector(x), optimizer, others,
                               refit_options(fit_result, fit_options),
                               sum_of_squares=optimizer.needs_residuals))
    executor = executor or SerialExecutor()
    outcomes = executor.map(refit, specs)
    level = local.level if local is not None else 0.95
    if optimizer.needs_residuals:
        return _least_squares_profile(fit_result, scenes, parameter, values, outcomes, local,
                                      level, refit_options(fit_result, fit_options), start)
    result = Profile(parameter=parameter, values=values,
                     objective=np.array([o["objective"] for o in outcomes]),
                     others=np.array([o["parameters"] for o in outcomes]),
                     best_value=float(fit_result.best_value), level=level,
                     n_evaluations=int(sum(o["n_evaluations"] for o in outcomes)))
    threshold = math.nan
    # The profile's values are the fit's objective; a least-squares estimator's Hessian is
    # that of the sum of squares, in other units, so it cannot calibrate them.
    if local is not None and local.estimator == "objective" and np.isfinite(se):
        # Near the optimum the profile rises as (t - t_hat)^2 / (2 (H^-1)_jj); the interval
        # at the level is t_hat -+ z se, so the threshold is z^2 se^2 / (2 (H^-1)_jj).
        H_inv_jj = float(local.hessian_inverse[j_free, j_free])
        if H_inv_jj > 0:
            threshold = normal_quantile(result.level) ** 2 * se ** 2 / (2.0 * H_inv_jj)
    result.locate(threshold)
    result.wall_time_s = time.perf_counter() - start
    return result


def _least_squares_profile(fit_result: FitResult, scenes: Sequence[Scene], parameter: str,
                           values: np.ndarray, outcomes: list[dict[str, Any]],
                           local: LocalUncertainty | None, level: float,
                           options: dict[str, Any], start: float) -> Profile:
    """The profile of a least-squares fit: the residual vector's sum of squares ``S``
    minimised over the others (what the refits minimised), and its interval where
    ``S - S_min <= chi2_1(level) s^2 c``.  ``s^2 = S_min / (m - p)`` is the residuals'
    variance estimated from them (``m`` data residuals, ``p`` free parameters); for
    independent residuals of one variance ``(S - S_min) / s^2`` is chi-square with one
    degree of freedom.  ``c`` corrects for what the local uncertainty's sandwich sees and
    that count does not (spatially correlated residuals, kinds of different variance): the
    local variance of the parameter over the naive least-squares one ``s^2 (J^T J)^-1_jj``
    (1 without a valid local uncertainty), so that for a quadratic profile the interval is
    the local one."""
    from scipy.stats import chi2

    free = [n for n in fit_result.free_parameters if n in fit_result.best_law.parameters]
    best_value, m = sum_of_squares(scenes, fit_result.best_law, fit_result.inlet_fractions,
                                   free, options)
    result = Profile(parameter=parameter, values=values,
                     objective=np.array([o["sum_of_squares"] for o in outcomes]),
                     others=np.array([o["parameters"] for o in outcomes]),
                     best_value=best_value, level=level, quantity="sum of squares",
                     n_evaluations=int(sum(o["n_evaluations"] for o in outcomes)) + 1)
    p = len(local.parameter_names) if local is not None else len(free)
    minimum = float(np.nanmin(np.append(result.objective, best_value)))
    result.noise_variance = minimum / max(m - p, 1)
    result.inflation = 1.0
    if local is not None and local.estimator == "least_squares":
        j = local.parameter_names.index(parameter)
        se = float(local.standard_errors[j])
        # The estimator's Hessian is the fit's J^T J times the aggregate's weight of one
        # scene (1 / n_scenes for a mean), in units of half the sum of squares.
        common = 1.0 / len(scenes) if fit_result.reduce == "mean" else 1.0
        naive = result.noise_variance * common * float(local.hessian_inverse[j, j])
        if np.isfinite(se) and naive > 0:
            result.inflation = se ** 2 / naive
    result.locate(float(chi2.ppf(level, 1)) * result.noise_variance * result.inflation)
    result.wall_time_s = time.perf_counter() - start
    return result


def parametric_bootstrap(fit_result: FitResult, scenes: Sequence[Scene], *,
                         optimizer: Optimizer,
                         n_replicates: int = 50, seed: int = 0,
                         generating: Law | None = None, start: Law | None = None,
                         sigma: Sequence[float] | None = None,
                         standard_errors: bool = True, executor: Executor | None = None,
                         fit_options: dict[str, Any] | None = None,
                         level: float = 0.95) -> Bootstrap:
    """Refit on ``n_replicates`` replicates of the measurement noise (seeded).

    Replicate k's measurement on every scene is the prediction of ``generating`` (default:
    the fitted law, with the fit's fitted inlet fractions if any) plus Gaussian noise of sd
    ``sigma`` (default :func:`noise_sigma`) from ``numpy.random.default_rng([seed, k])``;
    each is refitted from ``start`` (default ``generating``) with ``optimizer`` and the fit's
    objective and free parameters.  Starting at the generating law measures the spread of
    the minima; starting where a user would (the law's defaults) measures what a user gets,
    stalls included.  The refits are independent jobs of ``executor``, so the numbers do not
    depend on where they run.

    Args:
        fit_result, scenes: the fit and its scenes.
        optimizer: refits with this (e.g. the fit's own optimizer).
        standard_errors: compute each refit's local s.e. too (for coverage).
        fit_options: extra keyword arguments of :func:`orientflow.fitting.fit`
            (``solve_options``, ``bounds``, ...).
    """
    began = time.perf_counter()
    law = generating or fit_result.best_law
    options = refit_options(fit_result, fit_options)
    # The fitted model predicts with its fitted inlet fractions (the refits fit their own).
    predicted = model_Q(with_fractions(list(scenes), fit_result.inlet_fractions), law,
                        options.get("solve_options"))
    sigma = list(sigma) if sigma is not None else noise_sigma(scenes, predicted)
    # The law's free parameters (a refit frees any non-law ones, e.g. inlet fractions, itself).
    free = [n for n in fit_result.free_parameters if n in fit_result.best_law.parameters]
    specs = [RefitSpec(list(scenes), start or law, optimizer, free, options, standard_errors,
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
        stalled=np.array([bool(o.get("stalled", False)) for o in outcomes]),
        uncertainty_messages=[str(o.get("uncertainty_message", "")) for o in outcomes],
        sigma=sigma, seed=int(seed), level=level,
        n_evaluations=int(sum(o["n_evaluations"] for o in outcomes)),
        wall_time_s=time.perf_counter() - began, executor=executor.describe())
