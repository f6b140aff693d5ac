"""The thesis's optimization start (``orientflow +experiment=homogeneous_start``): the
linear-zeta law fitted to homogeneous steady states
(:func:`orientflow.fitting.homogeneous_start.homogeneous_start`), then the run's scenes solved
and scored with it."""

from __future__ import annotations

import json
import logging
import time

from omegaconf import DictConfig

from orientflow.experiment.build import (
    build_scheme,
    load_scenes,
    prepare_from_config,
    solve_options,
)
from orientflow.experiment.requests import HomogeneousStartFigure
from orientflow.experiment.run import (
    RunContext,
    RunOutcome,
    solve_scenes,
    with_kinematics,
)
from orientflow.fitting.homogeneous_start import homogeneous_start

log = logging.getLogger("orientflow")


def run(cfg: DictConfig, context: RunContext) -> RunOutcome:
    """Fit the start law; return ``homogeneous_start.md`` (tables), ``homogeneous_start.json``
    and the figure ``homogeneous_start.png`` (like Figs. 3.3, 3.4) for the run directory, log
    the table, then solve and score the run's scenes with the start law (inlets prepared as
    ``cfg.inlet`` says), so ``result.h5`` records it like any run."""
    start_time = time.perf_counter()
    start = homogeneous_start()
    context.timings["fit_s"] = time.perf_counter() - start_time
    tables = start.markdown()
    files = {"homogeneous_start.md": tables, "homogeneous_start.json": json.dumps(
        {**start.scalars(), "r_g": start.r_g.tolist(), "zeta": start.zeta.tolist(),
         "lam": start.lam.tolist(), "psi": start.psi.tolist()}, indent=1)}
    log.info("homogeneous start:\n%s", tables)
    start_time = time.perf_counter()
    scenes = load_scenes(cfg.scene)
    options = with_kinematics(scenes, solve_options(cfg, build_scheme(cfg.scheme),
                                                    context.config.solve))
    context.timings["load_s"] = time.perf_counter() - start_time
    scenes = prepare_from_config(context.config, scenes, start.law, options)
    start_time = time.perf_counter()
    records = solve_scenes(scenes, start.law, options, context)
    context.timings["solve_s"] = time.perf_counter() - start_time
    return RunOutcome(scenes=records, law=start.law, files=files,
                      figures=[HomogeneousStartFigure(start)])
