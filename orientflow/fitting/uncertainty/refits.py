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

from orientflow.fitting.inlet import with_fractions
from orientflow.fitting.uncertainty.bootstrap import Bootstrap
from orientflow.fitting.uncertainty.local import normal_quantile
from orientflow.fitting.uncertainty.profiles import Profile
from orientflow.fitting.uncertainty.replicates import model_Q, noise_sigma, replicate_scenes
from orientflow.laws.base import Law
from orientflow.scenes.scene import Scene

if TYPE_CHECKING:
    from orientflow.fitting.executors import Executor
    from orientflow.fitting.results import FitResult
    from orientflow.optimizers.base import Optimizer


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



def refit(spec: RefitSpec) -> dict[str, Any]:
    """Run one refit; returns plain arrays (the full parameter vector, objective, counts,
    and with ``spec.uncertainty`` the free parameters' standard errors)."""
    from orientflow.fitting.driver import fit

    scenes = spec.scenes
    if spec.replicate is not None:
        scenes = replicate_scenes(scenes, spec.replicate["model_Q"], spec.replicate["sigma"],
                                  spec.replicate["seed"])
    options: dict[str, Any] = {**spec.fit_options, "num_workers": 1,
                               "progress_interval_s": None}
    result = fit(scenes, spec.law, spec.optimizer, free=spec.free,
                 uncertainty=spec.uncertainty, **options)
    out = {"parameters": result.best_law.vector(), "objective": result.best_value,
           "n_evaluations": result.n_evaluations, "n_failures": result.n_failures,
           "wall_time_s": result.wall_time_s}
    if spec.uncertainty:
        u = result.uncertainty
        # By name: the refit's free vector may hold more than the law's parameters.
        out["standard_errors"] = (
            np.array([u.standard_errors[u.parameter_names.index(n)] for n in spec.free])
            if u is not None and u.ok else np.full(len(spec.free), np.nan))
        out["stalled"] = u is not None and u.ok and not u.standard_errors_valid
        out["uncertainty_message"] = u.message if u is not None and not u.ok else ""
    return out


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
    from orientflow.fitting.executors import SerialExecutor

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
                               refit_options(fit_result, fit_options)))
    executor = executor or SerialExecutor()
    outcomes = executor.map(refit, specs)
    result = Profile(parameter=parameter, values=values,
                     objective=np.array([o["objective"] for o in outcomes]),
                     others=np.array([o["parameters"] for o in outcomes]),
                     best_value=float(fit_result.best_value),
                     level=local.level if local is not None else 0.95,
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
    from orientflow.fitting.executors import SerialExecutor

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
