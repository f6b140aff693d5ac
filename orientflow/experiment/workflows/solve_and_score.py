"""The default workflow: load the scenes, fit the law if an optimizer is chosen, then solve
and score every scene (``workflow=solve_and_score``)."""

from __future__ import annotations

import logging
import time

from omegaconf import DictConfig

from orientflow.experiment.build import (
    build_law,
    build_scheme,
    load_scenes,
    prepare_from_config,
    solve_options,
)
from orientflow.experiment.run import (
    RunContext,
    RunOutcome,
    convergence_figure,
    fit_law,
    run_checks,
    solve_scenes,
    with_kinematics,
)
from orientflow.fitting.inlet import with_fractions

log = logging.getLogger("orientflow")


def run(cfg: DictConfig, context: RunContext) -> RunOutcome:
    """Load the scenes, fit the law if an optimizer is chosen, then solve and score all.

    With a fit, the outcome holds its uncertainty report (``uncertainty.md``) and, when
    ``output.plots`` asks for any figure, its convergence figure."""
    start = time.perf_counter()
    scenes = load_scenes(cfg.scene)
    law = build_law(cfg.law)
    run_options = solve_options(cfg, build_scheme(cfg.scheme), context.config.solve)
    # Each scene's kinematics once, for all its solves below (the checks' refits excepted:
    # they take the run's options, and each refit makes its own).
    options = with_kinematics(scenes, run_options)
    context.timings["load_s"] = time.perf_counter() - start
    start = time.perf_counter()
    scenes = prepare_from_config(context.config, scenes, law, options)
    context.timings["inlet_s"] = time.perf_counter() - start
    outcome = RunOutcome(scenes=[], law=law)
    if cfg.optimizer.get("_target_"):
        start = time.perf_counter()
        fit = fit_law(cfg, scenes, law, options, context.config)
        context.timings["fit_s"] = time.perf_counter() - start
        context.checkpoint(fit)
        law = fit.best_law
        penalty = (" with the eq. 3.20 penalty"
                   if fit.constraints != "none" and fit.best_violation > 0 else "")
        log.info("fit: best %s%s = %.6g after %d evaluations: %r", cfg.fit.objective,
                 penalty, fit.best_value, fit.n_evaluations, law)
        context.warnings.extend(fit.warnings)
        outcome.report, outcome.figures = run_checks(cfg, fit, scenes, run_options, context)
        # Fitted inlet fractions are kept; held ones are re-chosen for the fitted law.
        scenes = (with_fractions(scenes, fit.inlet_fractions) if fit.inlet_fractions
                  else prepare_from_config(context.config, scenes, law, options))
        if cfg.output.get("plots"):
            outcome.figures.insert(0, convergence_figure(fit, scenes))
        outcome.law, outcome.fit = law, fit
    start = time.perf_counter()
    outcome.scenes = solve_scenes(scenes, law, options, context)
    context.timings["solve_s"] = time.perf_counter() - start
    return outcome
