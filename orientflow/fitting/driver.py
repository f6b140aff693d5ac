"""The fit driver: :func:`fit` minimises Err (thesis 3.3, the thesis's objective) or E_A
(eq. 4.5), averaged or summed over scenes, with any :class:`~orientflow.optimizers.Optimizer`
(the objective and its worker pool: :mod:`orientflow.fitting.objective`)."""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from orientflow.errors import ConfigError, FitInterrupted
from orientflow.fitting.feasible import (
    MappedObjective,
    feasible_map,
    has_feasible_map,
    held_outside_warning,
)
from orientflow.fitting.objective import FitObjective, fraction_name
from orientflow.fitting.results import FitResult
from orientflow.fitting.status import OK
from orientflow.fitting.uncertainty.local import local_uncertainty
from orientflow.fitting.window import fitting_scene
from orientflow.kinematics import Kinematics
from orientflow.laws.base import Law
from orientflow.optimizers import OPTIMIZERS
from orientflow.optimizers.base import Optimizer
from orientflow.scenes.scene import Scene
from orientflow.schemes.options import solve_arguments
from orientflow.scores import REPRESENTATIONS

OBJECTIVES = ("err", "e_a")
REDUCTIONS = ("mean", "sum")
CONSTRAINTS = ("none", "penalty", "hard", "feasible")
INLET_FRACTIONS = ("fit", "fixed", "profile")
log = logging.getLogger(__name__)


def _check_options(scenes: list[Scene], law: Law, objective: str, reduce: str,
                   constraints: str, num_workers: int, representation: str = "T",
                   inlet_fraction: str = "fixed") -> None:
    if not scenes:
        raise ConfigError("fit needs at least one scene")
    for scene in scenes:
        if not isinstance(scene, Scene):
            raise TypeError(f"fit: scenes must be Scene objects, got {type(scene).__name__}")
        if scene.measurement is None:
            raise ConfigError(f"scene {scene.name!r} has no measurement to fit against")
    if not law.parameters:
        raise ConfigError(f"law {law.name} has no free parameters to fit")
    if objective not in OBJECTIVES:
        raise ConfigError(f"fit objective must be one of {OBJECTIVES}, got {objective!r}")
    if reduce not in REDUCTIONS:
        raise ConfigError(f"fit reduce must be one of {REDUCTIONS}, got {reduce!r}")
    if constraints not in CONSTRAINTS:
        raise ConfigError(f"fit constraints must be one of {CONSTRAINTS}, got {constraints!r}")
    if int(num_workers) < 1:
        raise ConfigError(f"fit num_workers must be a positive integer, got {num_workers!r}")
    if representation not in REPRESENTATIONS:
        raise ConfigError(f"fit representation must be one of {sorted(REPRESENTATIONS)}, got "
                         f"{representation!r}")
    if inlet_fraction not in INLET_FRACTIONS:
        raise ConfigError(f"fit inlet_fraction must be one of {INLET_FRACTIONS}, got "
                         f"{inlet_fraction!r}")


# An inlet fraction this close to 0 or 1 is reported as at its bound.
FRACTION_AT_BOUND = 1e-3


def _json_ready(value: Any) -> Any:
    """``value`` with numpy scalars and arrays turned into Python numbers and lists."""
    if isinstance(value, dict):
        return {str(key): _json_ready(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_ready(item) for item in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def _fit_box(law: Law, free: list[str], bounds: dict[str, Sequence[float]] | None
             ) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of the free parameters: the law's, narrowed by ``bounds``."""
    law_lower, law_upper = law.bounds()
    names = list(law.parameters)
    unknown = set(bounds or {}) - set(names)
    if unknown:
        raise ConfigError(f"fit bounds name unknown parameter(s) {sorted(unknown)} of law "
                         f"{law.name}; its parameters are {names}")
    lower, upper = [], []
    for name in free:
        i = names.index(name)
        lo, hi = (bounds or {}).get(name, (law_lower[i], law_upper[i]))
        lo, hi = float(lo), float(hi)
        if not (law_lower[i] <= lo < hi <= law_upper[i]):
            raise ConfigError(f"fit bounds for {name} must satisfy {law_lower[i]} <= lower < "
                             f"upper <= {law_upper[i]} (the law's bounds), got [{lo}, {hi}]")
        if not lo <= law.values[name] <= hi:
            raise ConfigError(f"start value {name}={law.values[name]} lies outside its fit "
                             f"bounds [{lo}, {hi}]")
        lower.append(lo)
        upper.append(hi)
    return np.array(lower), np.array(upper)


def _best_row(history: dict[str, np.ndarray], result: Any, n_evaluations: int) -> int:
    """The history row the fit returns: the optimizer's best (the lowest objective value,
    or for least squares the lowest sum of squared residuals, the function it minimised),
    else (interrupted, or the optimizer's record does not line up with the history) the
    lowest objective value."""
    if not n_evaluations:
        return 0
    index = getattr(result, "best_index", -1) if result is not None else -1
    if 0 <= index < n_evaluations and result.history["value"].size == n_evaluations:
        return int(index)
    return int(np.argmin(history["objective"]))


def _plateau_warnings(history: dict[str, np.ndarray], best: int, scenes: list[Scene],
                      optimizer_name: str) -> list[str]:
    """A warning when the fit's result fails to solve on some scene: its objective is then
    the failure penalty, not a fit of that scene, and an optimizer started there sees a
    plateau (least squares: a zero gradient, so it stops "by tolerance" at once)."""
    if not history["objective"].size or history["status"][best] == OK:
        return []
    failed = [scenes[index].name for index in np.flatnonzero(history["scene_status"][best] != OK)]
    solved = int(np.sum(history["status"] == OK))
    return [f"the fit's result fails to solve on scene(s) {failed}: its objective is the "
            f"failure penalty, not a fit ({solved} of {history['status'].size} evaluations "
            f"solved every scene); {optimizer_name} stopped on a failure plateau. Start from "
            f"a law that solves, or search more widely (optimizer.starts or "
            f"optimizer.explore of least_squares, or optimizer=cma)"]


def fit(
    scenes: Sequence[Scene],
    law: Law,
    optimizer: Optimizer | str,
    *,
    objective: str = "err",
    reduce: str = "mean",
    solve_options: dict[str, Any] | None = None,
    kinematics: Sequence[Kinematics] | None = None,
    num_workers: int = 1,
    free: Sequence[str] | None = None,
    bounds: dict[str, Sequence[float]] | None = None,
    constraints: str = "none",
    constraint_weight: float = 1.0,
    failure_penalty: float | None = None,
    progress_interval_s: float | None = 10.0,
    representation: str = "T",
    inlet_fraction: str = "fit",
    uncertainty: bool = True,
) -> FitResult:
    """Fit ``law``'s parameters to the measurements of ``scenes``, starting from ``law``.

    Args:
        scenes: scenes with measurements; one parameter set is fitted to all of them.
        law: the law to fit; its current values are the start point.
        optimizer: an :class:`~orientflow.optimizers.Optimizer`, or a name in ``OPTIMIZERS``
            (default settings).
        objective: ``"err"`` (thesis 3.3, summed over a scene's scored nodes) or ``"e_a"``
            (eq. 4.5, a fraction).
        reduce: combine the scenes' values by ``"mean"`` or ``"sum"``.
        solve_options: keyword arguments of :func:`orientflow.solve` (scheme, substeps, ...).
            The fit solves only the rows that can influence the scores (the analysis
            window's rows and all above it; see :func:`fitting_scene`) with
            ``on_failure="raise"`` and ``check=True``: a failed step or a non-realisable
            node there fails the evaluation (a masked node would drop out of the score and
            so lower it); what happens below the window cannot reach it and is not solved.
        kinematics: each scene's kinematics, as ``solve_options`` make them, computed once
            by a caller that has them (the app); None: computed here, once per scene.
        num_workers: processes solving the scenes of a batch in parallel (1: in-process).
        free: the parameters to fit (default all); the others are held at ``law``'s values.
        bounds: ``{name: (lower, upper)}`` narrowing the law's bounds for the fit.
        constraints: thesis eq. 3.20 (``0 < lam sign(r_g) < 1``, ``psi > 0``, checked on the
            scenes' r_g over zeta in [0, 1]): ``"none"``; ``"penalty"`` adds
            ``constraint_weight * violation * W`` to the objective (W: the worst possible
            objective value, so a weight of 1 charges a violation of 0.1 in lam a tenth of
            the worst fit); ``"hard"`` makes eq. 3.20 a bound: a violating candidate is not
            solved and costs the failure penalty plus the graded penalty, so the search can
            find its way back; ``"feasible"`` (the linear-zeta law; for another law
            ``"penalty"``, with a warning) searches a box mapped onto the laws that satisfy eq. 3.20
            (:mod:`orientflow.fitting.feasible`), so no candidate leaves it, with the
            penalty's residuals kept for the uncertainty at the edge; the start is moved
            onto the nearest edge first.
        constraint_weight: see ``constraints``.
        failure_penalty: P, the objective value charged per failed scene, times
            ``1 + severity`` (severity: the share of non-realisable nodes, or 1 for a solver
            failure or a non-finite score), so the penalty still points out of a failing
            region.  Default: twice the worst value a realisable solution can score on that
            scene (``2 * 1.25 * n_nodes`` for Err, ``2 * 2`` for E_A), so any failure costs
            more than any fit.
        progress_interval_s: log a progress line (evaluations, best value, failures, elapsed)
            at most this often; None: only at the end.
        representation: the 2D form E_A compares, ``"T"`` (trace-1) or ``"Q"`` (traceless).
        inlet_fraction: the out-of-plane fraction f of every round-trip-lifted inlet
            (:mod:`orientflow.fitting.inlet`): ``"fit"`` (a parameter of the fit, one per
            scene in [0, 1], started from the scene's own lift and fitted jointly with the
            law; named ``f_inlet[<scene>]``), ``"fixed"`` (each scene's inlet as given) or
            ``"profile"`` (re-estimated for each candidate law by
            :func:`orientflow.fitting.inlet.estimate_fraction`, about 12 solves per scene and
            evaluation).
        uncertainty: after the fit, compute the local uncertainty at the best point
            (:func:`orientflow.fitting.uncertainty.local_uncertainty`: Jacobian of the residuals,
            covariance, standard errors, flat directions; the fitted inlet fractions are
            parameters there too); logged, in ``result.uncertainty``.

    Returns:
        The :class:`FitResult`, with the full history.

    Raises:
        FitInterrupted: Ctrl-C; its ``partial`` is the FitResult of the evaluations made so
            far (``stop_reason == "interrupted"``).  Worker processes end with the fit, and
            also on their own if the fitting process dies (even by SIGKILL).
    """
    scenes = list(scenes)
    _check_options(scenes, law, objective, reduce, constraints, num_workers, representation,
                   inlet_fraction)
    if isinstance(optimizer, str):
        if optimizer not in OPTIMIZERS:
            raise ConfigError(f"unknown optimizer {optimizer!r}; choose one of "
                             f"{sorted(OPTIMIZERS)}")
        optimizer = OPTIMIZERS[optimizer]()
    free = list(law.parameters) if free is None else list(free)
    unknown = set(free) - set(law.parameters)
    if unknown or not free:
        raise ConfigError(f"fit free must name some of law {law.name}'s parameters "
                         f"{list(law.parameters)}, got {free}")
    lower, upper = _fit_box(law, free, bounds)
    early_warnings = []
    if constraints == "feasible" and not has_feasible_map(law):
        # A preset's setting must serve every law it is run with (law=spline, flow_type).
        early_warnings.append(f"fit constraints=feasible: law {law.name} has no map onto "
                              "eq. 3.20 (linear_zeta has one); eq. 3.20 is a penalty instead")
        constraints = "penalty"
    # Compiled kernels for every solve of the fit, the single ones (local uncertainty,
    # profile) included: a fit's many solves repay loading them.
    scheme, chosen = solve_arguments(solve_options)
    options = dataclasses.replace(chosen, compiled=True if chosen.compiled is None
                                  else chosen.compiled, on_failure="raise", check=True)
    given: list[Kinematics | None] = ([None] * len(scenes) if kinematics is None
                                      else list(kinematics))
    prepared = [fitting_scene(scene, options if known is None
                              else dataclasses.replace(options, kinematics=known))
                for scene, known in zip(scenes, given, strict=True)]
    fit_scenes = [cut for cut, _ in prepared]

    start = time.perf_counter()
    interrupted = False
    result = None
    with FitObjective(fit_scenes, law, free, objective=objective, reduce=reduce,
                      solve_options=[scene_options for _, scene_options in prepared],
                      scheme=scheme,
                      # A feasible fit's candidates satisfy eq. 3.20; the penalty's
                      # residuals tell the uncertainty where its edge is.
                      constraints="penalty" if constraints == "feasible" else constraints,
                      constraint_weight=constraint_weight, failure_penalty=failure_penalty,
                      num_workers=num_workers,
                      progress_interval_s=progress_interval_s,
                      representation=representation,
                      inlet_fraction=inlet_fraction) as fit_objective:
        x0 = fit_objective.start_vector()
        n_fractions = x0.size - lower.size
        lower = np.concatenate([lower, np.zeros(n_fractions)])
        upper = np.concatenate([upper, np.ones(n_fractions)])
        # What the optimizer searches: the free vector, or with "feasible" its map's box.
        searched: Any = fit_objective
        u0, u_lower, u_upper = x0, lower, upper
        if constraints == "feasible":
            n_law = fit_objective.n_law
            mapping = feasible_map(law, free, fit_objective.r_g_values, lower[:n_law],
                                   upper[:n_law])
            searched = MappedObjective(fit_objective, mapping, n_law)
            held = held_outside_warning(  # the map cannot move a held parameter inside
                law, free, fit_objective.r_g_values,
                fit_objective.constraint_weight * fit_objective._aggregate(fit_objective.worst))
            early_warnings += [held] if held else []
            u0 = np.concatenate([mapping.from_law(x0[:n_law]), x0[n_law:]])
            u_lower = np.concatenate([mapping.lower, lower[n_law:]])
            u_upper = np.concatenate([mapping.upper, upper[n_law:]])
        try:
            result = optimizer.optimize(searched, u0, u_lower, u_upper)
        except KeyboardInterrupt:
            # Ctrl-C: keep what was evaluated; the workers are ended, not waited for.
            interrupted = True
            fit_objective.abandon()
        fit_objective._progress(final=True)
        history = fit_objective.history()
        n_evaluations = int(history["objective"].size)
        local = None
        failed_checks: list[str] = []
        best = _best_row(history, result, n_evaluations)
        if uncertainty and not interrupted and n_evaluations:
            best_z = np.concatenate([
                history["parameters"][best][fit_objective.free_index],
                history["inlet_fraction"][best][fit_objective.fraction_scenes]])
            # An optimizer on the residual vector fits by least squares: its estimator's.
            estimator = "least_squares" if optimizer.needs_residuals else "objective"
            try:
                local = local_uncertainty(fit_objective, best_z, lower, upper,
                                          estimator=estimator)
            except KeyboardInterrupt:
                interrupted = True
                fit_objective.abandon()
            except Exception as error:  # the fit is kept whatever the check does
                log.exception("fit: the local uncertainty failed")
                failed_checks.append(f"local uncertainty failed: {error!r}")
    if interrupted and n_evaluations == 0:
        raise FitInterrupted("fit interrupted by the user (Ctrl-C) before any evaluation "
                             "completed")
    fractions = {scenes[index].name: float(history["inlet_fraction"][best][index])
                 for index in fit_objective.fraction_scenes}
    fraction_se = {}
    if local is not None and local.ok:
        errors = dict(zip(local.parameter_names, local.standard_errors, strict=True))
        fraction_se = {scenes[index].name: float(errors[fraction_name(scenes[index])])
                       for index in fit_objective.fraction_scenes}
    warnings = [f"the inlet fraction of scene {name!r} was fitted at its bound f = {f:g}: "
                "the inlet's out-of-plane share is at its physical limit, which often means "
                "the law does not fit this scene" for name, f in fractions.items()
                if min(f, 1.0 - f) < FRACTION_AT_BOUND]
    warnings = early_warnings + warnings
    warnings += _plateau_warnings(history, best, scenes, optimizer.name)
    warnings += list(result.report.get("warnings", [])) if result is not None else []
    warnings += failed_checks
    for warning in warnings:
        log.warning("fit: %s", warning)
    fit_result = FitResult(
        best_law=law.with_vector(history["parameters"][best]),
        best_value=float(history["objective"][best]), history=history,
        parameter_names=list(law.parameters), free_parameters=free,
        n_evaluations=n_evaluations, n_failures=fit_objective.n_failures,
        wall_time_s=time.perf_counter() - start, optimizer_name=optimizer.name,
        optimizer_options=optimizer.options(), objective=objective, reduce=reduce,
        constraints=constraints, scene_names=[scene.name for scene in scenes],
        start_value=float(history["objective"][0]),
        stop_reason="interrupted" if interrupted or result is None else result.stop_reason,
        failures=fit_objective.failures, uncertainty=local,
        inlet_fraction=inlet_fraction, inlet_fractions=fractions,
        inlet_fraction_standard_errors=fraction_se,
        optimizer_report=_json_ready(result.report) if result is not None else {},
        n_solves=fit_objective.n_solves, warnings=warnings,
    )
    if interrupted:
        best_label = fit_objective.value_label(fit_result.best_value,
                                               fit_result.best_violation)
        raise FitInterrupted(f"fit interrupted by the user (Ctrl-C) after {n_evaluations} "
                             f"evaluations (best {best_label}); the history so far is kept",
                             partial=fit_result)
    return fit_result

