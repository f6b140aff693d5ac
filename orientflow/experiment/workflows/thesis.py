"""Thesis Chapter 4 in one run (``orientflow +experiment=thesis``): score Nadler, fit the
law, tabulate (:func:`orientflow.fitting.thesis.thesis_comparison`)."""

from __future__ import annotations

import json
import logging
import time

from omegaconf import DictConfig

from orientflow.errors import ConfigError
from orientflow.experiment.build import (
    build_law,
    build_optimizer,
    build_scheme,
    fit_options,
    load_scenes,
    solve_options,
)
from orientflow.experiment.requests import RunFigure
from orientflow.experiment.run import (
    RunContext,
    RunOutcome,
    convergence_figure,
    run_checks,
    solve_scenes,
)
from orientflow.fitting.inlet import prepare_inlets, with_fractions
from orientflow.fitting.thesis import thesis_comparison

log = logging.getLogger("orientflow")


def run(cfg: DictConfig, context: RunContext) -> RunOutcome:
    """Run :func:`~orientflow.fitting.thesis.thesis_comparison` on the run's scenes with
    ``cfg.law`` as the start and ``cfg.optimizer``.

    Returns the outcome for the fitted law (so ``result.h5`` holds its per-scene scores and
    the fit history) with ``thesis_tables.md`` (the tables), ``thesis_tables.json``
    (:meth:`~orientflow.fitting.thesis.ThesisComparison.scalars`), ``uncertainty.md`` and
    the convergence figure; logs the tables.
    """
    start_time = time.perf_counter()
    scenes = load_scenes(cfg.scene)
    start = build_law(cfg.law)
    options = solve_options(cfg, build_scheme(cfg.scheme), context.config.solve)
    if not cfg.optimizer.get("_target_"):
        raise ConfigError("the thesis workflow fits a law: choose an optimizer, e.g. "
                          "optimizer=nelder_mead")
    unmeasured = [scene.name for scene in scenes if scene.measurement is None]
    if unmeasured:  # found before the fits, not when their results are scored
        raise ConfigError(f"the thesis workflow fits and scores against measurements; scene(s) "
                          f"{unmeasured} have none (choose measured scenes, e.g. scene=thesis)")
    optimizer = build_optimizer(cfg.optimizer)
    context.timings["load_s"] = time.perf_counter() - start_time
    options_of_fit = fit_options(context.config)
    inlet_fraction = context.config.inlet.fraction
    start_time = time.perf_counter()
    comparison = thesis_comparison(scenes, start, optimizer, solve_options=options,
                                   inlet=inlet_fraction, inlet_rounds=context.config.inlet.rounds,
                                   **options_of_fit)
    context.timings["fit_s"] = time.perf_counter() - start_time
    context.checkpoint(comparison.fit)
    tables = comparison.markdown()
    files = {"thesis_tables.md": tables, "thesis_tables.json": json.dumps(
        {"synthetic": comparison.synthetic, "scenes": comparison.scene_names,
         **comparison.scalars()}, indent=1)}
    context.warnings.extend(comparison.fit.warnings)
    figures: list[RunFigure] = [convergence_figure(comparison.fit, scenes)]
    # The checks refit on the scenes (and inlets) of the fit's last round.
    report, checked_figures = run_checks(cfg, comparison.fit, comparison.fit_scenes, options,
                                          context)
    figures += checked_figures
    for name, value in comparison.eq320().items():
        if value > 0:
            context.warnings.append(f"the {name} law violates eq. 3.20 (0 < lam sign(r_g) "
                                    f"< 1, psi > 0) by {value:.3g} on these scenes")
    log.info("thesis tables:\n%s", tables)
    start_time = time.perf_counter()
    if comparison.fit.inlet_fractions:
        scenes = with_fractions(scenes, comparison.fit.inlet_fractions)
    else:
        scenes = prepare_inlets(scenes, comparison.fit.best_law, options, inlet_fraction,
                                representation=options_of_fit["representation"])
    records = solve_scenes(scenes, comparison.fit.best_law, options, context)
    context.timings["solve_s"] = time.perf_counter() - start_time
    return RunOutcome(scenes=records, law=comparison.fit.best_law, fit=comparison.fit,
                      files=files, report=report, figures=figures)
