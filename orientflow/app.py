"""The ``orientflow`` command: a Hydra app over the config tree in ``conf/``.

A run loads its scenes, builds the law and the scheme from their ``_target_``, optionally fits
the law, solves and scores every scene, and writes ``result.h5`` (see ``docs/artifacts.md``),
figures and a log into its own run directory.  What a run does is a *workflow*
(``cfg.workflow``): a function ``(cfg, context) -> RunOutcome`` registered in
:data:`WORKFLOWS` with :func:`workflow`; the default is ``solve_and_score``.  The building
blocks (:func:`load_scenes`, :func:`build_law`, :func:`build_scheme`, :func:`fit_law`,
:func:`solve_scenes`) are public so that a workflow is a few lines.

Errors a user can fix (a bad override, an unreadable scene file, a parameter out of bounds)
end the run with one sentence and a non-zero exit status, and leave a ``result.h5`` marked
``failed`` with that sentence.
"""

from __future__ import annotations

import logging
import math
import os
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import hydra
import numpy as np
from hydra.core.hydra_config import HydraConfig
from hydra.errors import CompactHydraException, InstantiationException
from hydra.experimental.callback import Callback
from hydra.types import RunMode
from omegaconf import DictConfig, ListConfig, OmegaConf, open_dict

import orientflow
from orientflow import artifacts
from orientflow.artifacts import RunRecord, SceneRecord

log = logging.getLogger("orientflow")


class ConfigError(ValueError):
    """A config value a user chose is wrong; the message names the key and what is wrong."""


class RunFailed(CompactHydraException):
    """A run failed for a reason the user can fix; Hydra prints only this message.

    Raised after the failed result has been written, so the exit status is non-zero and no
    traceback hides the message.
    """


# Errors whose message is the whole story for a user; anything else is a bug and keeps its
# traceback (the run is still recorded as failed first).
USER_ERRORS: tuple[type[BaseException], ...] = (ConfigError, orientflow.SceneError,
                                                orientflow.SolverError, ValueError, OSError)


def _scene_label(scene_cfg: Any) -> str:
    """A short name for a run's scenes, for directory names: ``label`` or the joined names."""
    if not isinstance(scene_cfg, DictConfig):
        return "scene"
    if scene_cfg.get("label"):
        return str(scene_cfg.label)
    names = scene_cfg.get("names")
    if isinstance(names, ListConfig) and len(names) > 0:
        stems = [Path(str(n)).stem for n in names]
        return stems[0] if len(stems) == 1 else f"{stems[0]}+{len(stems) - 1}"
    return "scene"


if not OmegaConf.has_resolver("orientflow_label"):
    OmegaConf.register_new_resolver("orientflow_label", _scene_label)


class OutputDirectoryCheck(Callback):
    """Stops before any job starts when the run (or sweep) directory cannot be written.

    Hydra turns exceptions of callbacks into warnings, so this one exits the process itself
    (exit status 1, the reason on stderr); Hydra would otherwise fail later with a traceback.
    """

    @staticmethod
    def _check(directory: str) -> None:
        try:
            Path(directory).mkdir(parents=True, exist_ok=True)
            probe = Path(directory) / f".orientflow-write-test-{os.getpid()}"
            probe.touch()
            probe.unlink()
        except OSError as error:
            print(f"orientflow: output directory {directory!r} is not writable "
                  f"({error.strerror or error}); set hydra.run.dir (or hydra.sweep.dir) to a "
                  "writable place", file=sys.stderr)
            raise SystemExit(1) from None

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        # The run directory interpolates ${hydra:...}, which needs HydraConfig set; Hydra
        # sets the same config itself right after this callback.
        HydraConfig.instance().set_config(config)
        self._check(str(config.hydra.run.dir))

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        HydraConfig.instance().set_config(config)
        self._check(str(config.hydra.sweep.dir))


@dataclass
class RunContext:
    """What a workflow may use besides the config.

    Attributes:
        output_dir: the run directory (the only place a run writes to).
        choices: the config-group options chosen, e.g. ``{"law": "nadler", ...}``.
        timings: run-level seconds; workflows add ``load_s``, ``fit_s``, ``solve_s``.
        warnings: messages recorded in the result and logged.
    """

    output_dir: Path
    choices: dict[str, str] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)


@dataclass
class RunOutcome:
    """What a workflow returns: the scenes with their solutions and scores, the law solved
    with (the fitted one after a fit) and the fit result, if any."""

    scenes: list[SceneRecord]
    law: orientflow.Law
    fit: Any = None


Workflow = Callable[[DictConfig, RunContext], RunOutcome]
WORKFLOWS: dict[str, Workflow] = {}


def workflow(name: str) -> Callable[[Workflow], Workflow]:
    """Register a workflow under ``name`` (selected with ``workflow=<name>``)."""
    def register(function: Workflow) -> Workflow:
        WORKFLOWS[name] = function
        return function
    return register


def _instantiate(node: DictConfig, what: str) -> Any:
    """``hydra.utils.instantiate`` with the cause's message instead of Hydra's wrapper."""
    try:
        return hydra.utils.instantiate(node, _convert_="all")
    except InstantiationException as error:
        cause = error.__cause__
        if isinstance(cause, ValueError):  # orientflow's own messages name the input
            raise ConfigError(str(cause)) from None
        if isinstance(cause, TypeError):
            raise ConfigError(f"{what}: {cause}") from None
        raise ConfigError(f"{what}: {str(error).splitlines()[0]}") from None


def _check_number(value: Any, key: str) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{key} must be a number, got {value!r}")


def _build(group_cfg: DictConfig, group: str, base: type, example: str) -> Any:
    """Instantiate ``cfg.<group>`` after checking that its parameters are numbers."""
    if "_target_" not in group_cfg:
        raise ConfigError(f"{group} has no _target_ (its class, e.g. {example})")
    for key, value in group_cfg.items():
        if not str(key).startswith("_"):
            _check_number(value, f"{group}.{key}")
    built = _instantiate(group_cfg, f"{group} {group_cfg._target_}")
    if not isinstance(built, base):
        raise ConfigError(f"{group} target {group_cfg._target_} is not a {base.__module__}."
                          f"{base.__name__} subclass (got {type(built).__name__})")
    return built


def build_law(law_cfg: DictConfig) -> orientflow.Law:
    """The law of ``cfg.law``: ``_target_`` is its class, the other keys its parameters.

    Raises:
        ConfigError: a parameter is not a number, is unknown or is outside its bounds, or
            the target is not a :class:`~orientflow.laws.Law`.
    """
    return _build(law_cfg, "law", orientflow.Law, "orientflow.laws.Nadler")


def build_scheme(scheme_cfg: DictConfig) -> Any:
    """The marching scheme of ``cfg.scheme`` (an :class:`~orientflow.schemes.Scheme`)."""
    from orientflow.schemes import Scheme

    return _build(scheme_cfg, "scheme", Scheme, "orientflow.schemes.implicit.Implicit")


def build_gradient(gradient_cfg: DictConfig) -> Any:
    """The velocity-gradient estimator of ``cfg.gradient`` (an
    :class:`~orientflow.gradients.GradientEstimator`)."""
    from orientflow.gradients import GradientEstimator

    if "_target_" not in gradient_cfg:
        raise ConfigError("gradient has no _target_ (its class, e.g. "
                          "orientflow.gradients.Auto)")
    for key, value in gradient_cfg.items():
        if key in ("divergence_free", "twicing"):
            if not isinstance(value, bool):
                raise ConfigError(f"gradient.{key} must be true or false, got "
                                  f"{value!r}")
        elif not str(key).startswith("_"):
            _check_number(value, f"gradient.{key}")
    built = _instantiate(gradient_cfg, f"gradient {gradient_cfg._target_}")
    if not isinstance(built, GradientEstimator):
        raise ConfigError(f"gradient target {gradient_cfg._target_} is not an "
                          "orientflow.gradients.GradientEstimator")
    return built


def solve_options(cfg: DictConfig, scheme: Any) -> dict[str, Any]:
    """Keyword arguments of :func:`orientflow.solve`: ``cfg.solve`` plus the scheme and the
    gradient estimator (``cfg.gradient``)."""
    options = OmegaConf.to_container(cfg.solve, resolve=True)
    if cfg.get("gradient") is not None:
        options["gradient"] = build_gradient(cfg.gradient)
    if options.get("on_failure") not in ("raise", "mask"):
        raise ConfigError(f"solve.on_failure must be 'raise' or 'mask', "
                          f"got {options.get('on_failure')!r}")
    for key in ("substeps", "v_min", "divergence_bound"):
        _check_number(options[key], f"solve.{key}")
    if "stagnant_noise" in options:
        _check_number(options["stagnant_noise"], "solve.stagnant_noise")
    if options.get("velocity_noise") is not None:
        _check_number(options["velocity_noise"], "solve.velocity_noise")
    if options.get("max_courant") is not None:
        _check_number(options["max_courant"], "solve.max_courant")
    return {"scheme": scheme, **options}


def load_scenes(scene_cfg: DictConfig) -> list[orientflow.Scene]:
    """The run's scenes: ``generator`` (a ``_target_`` returning a Scene) or ``names``
    (packaged scene names or file paths, read with :func:`orientflow.load_scene`).

    Raises:
        ConfigError: neither is given, or a name is unknown or a file unreadable.
    """
    if "generator" in scene_cfg and scene_cfg.generator is not None:
        target = scene_cfg.generator.get("_target_")
        scene = _instantiate(scene_cfg.generator, f"scene generator {target}")
        if not isinstance(scene, orientflow.Scene):
            raise ConfigError("scene.generator must build an orientflow.Scene")
        return [scene]
    if OmegaConf.is_missing(scene_cfg, "names"):
        raise ConfigError("scene.names is not set: give packaged names or file paths, e.g. "
                          "scene.names=[rice_10mm] or scene=file scene.names=[/data/run.h5]")
    names = scene_cfg.names
    if isinstance(names, str):
        names = [names]
    if len(names) == 0:
        raise ConfigError("scene.names is empty: give at least one scene")
    scenes = []
    for name in names:
        try:
            scenes.append(orientflow.load_scene(str(name)))
        except orientflow.SceneError as error:
            raise ConfigError(f"scene {str(name)!r} cannot be loaded: {error}") from None
    seen = [s.name for s in scenes]
    if len(set(seen)) != len(seen):
        raise ConfigError(f"scene.names loads the same scene twice ({seen}); give each once")
    return scenes


def law_range(law: orientflow.Law, scene: orientflow.Scene,
              solution: orientflow.Solution) -> dict[str, float | bool]:
    """``lam``/``psi`` extremes over the valid nodes and whether they break eq. 3.20's
    expectation (``|lam| < 1``, ``psi > 0``), which the thesis's own fit violates."""
    A = solution.A[solution.valid]
    if A.shape[0] == 0:
        return {}
    lam, psi = (np.broadcast_to(v, A.shape[:1]) for v in law.evaluate(scene.r_g, A))
    out = {"lam_min": float(lam.min()), "lam_max": float(lam.max()),
           "psi_min": float(psi.min()), "psi_max": float(psi.max())}
    out["expectation_violated"] = bool(np.abs(lam).max() >= 1.0 or psi.min() <= 0.0)
    return out


def solve_scenes(scenes: list[orientflow.Scene], law: orientflow.Law,
                 options: dict[str, Any], context: RunContext) -> list[SceneRecord]:
    """Solve and score every scene with ``law``; per-scene timings in each record."""
    records = []
    for scene in scenes:
        start = time.perf_counter()
        solution = orientflow.solve(scene, law, **options)
        solved = time.perf_counter()
        scores = orientflow.score(solution, scene)
        record = SceneRecord(scene=scene, solution=solution, scores=scores, timings={
            "solve_s": solved - start, "score_s": time.perf_counter() - solved,
            "march_s": solution.diagnostics.wall_time_s})
        record.law_range = law_range(law, scene, solution)
        diagnostics = solution.diagnostics
        if diagnostics.masked_summary():
            context.warnings.append(f"{scene.name}: {diagnostics.masked_summary()}")
        if record.law_range.get("expectation_violated"):
            context.warnings.append(
                f"{scene.name}: the law gives lam in [{record.law_range['lam_min']:.3g}, "
                f"{record.law_range['lam_max']:.3g}], psi in [{record.law_range['psi_min']:.3g}"
                f", {record.law_range['psi_max']:.3g}], outside |lam| < 1, psi > 0 (eq. 3.20)")
        summary = (f"err {scores.err:.4g}, E_A {100 * scores.e_a:.2f} % over {scores.n_nodes} "
                   "nodes" if scores is not None else "no measurement, not scored")
        summary += (f"; {diagnostics.non_realisable_nodes} non-realisable and "
                    f"{diagnostics.n_masked} masked node(s)")
        log.info("%s: solved in %.2f s (%s), %s", scene.name, record.timings["solve_s"],
                 diagnostics.scheme, summary)
        records.append(record)
    return records


def fit_law(cfg: DictConfig, scenes: list[orientflow.Scene], law: orientflow.Law,
            options: dict[str, Any]) -> Any:
    """Fit ``law`` jointly to ``scenes`` with the optimiser of ``cfg.optimizer``.

    Returns:
        The ``FitResult`` of :func:`orientflow.fitting.fit` (``best_law``, ``history``, ...).
    """
    from orientflow import fitting

    if not any(s.measurement is not None for s in scenes):
        raise ConfigError("optimizer is set but no scene of the run has a measurement to "
                          "fit against")
    if not law.parameters:
        raise ConfigError(f"law {law.name} has no free parameters to fit; choose another law "
                          "or optimizer=none")
    optimizer = _instantiate(cfg.optimizer, f"optimizer {cfg.optimizer.get('_target_')}")
    log.info("fitting %s to %s with %s", law.name, [s.name for s in scenes],
             type(optimizer).__name__)
    fit_options = OmegaConf.to_container(cfg.fit, resolve=True)
    return fitting.fit(scenes, law, optimizer, solve_options=options, **fit_options)


@workflow("solve_and_score")
def solve_and_score(cfg: DictConfig, context: RunContext) -> RunOutcome:
    """Load the scenes, fit the law if an optimiser is chosen, then solve and score all."""
    start = time.perf_counter()
    scenes = load_scenes(cfg.scene)
    law = build_law(cfg.law)
    options = solve_options(cfg, build_scheme(cfg.scheme))
    context.timings["load_s"] = time.perf_counter() - start
    fit = None
    if cfg.optimizer.get("_target_"):
        start = time.perf_counter()
        fit = fit_law(cfg, scenes, law, options)
        context.timings["fit_s"] = time.perf_counter() - start
        law = fit.best_law
        log.info("fit: best %s = %.6g after %d evaluations: %r", cfg.fit.objective,
                 fit.best_value, fit.n_evaluations, law)
        if cfg.output.get("plots"):
            from orientflow.fitting import write_convergence_plot

            write_convergence_plot(fit, context.output_dir, scenes, context.warnings)
    start = time.perf_counter()
    records = solve_scenes(scenes, law, options, context)
    context.timings["solve_s"] = time.perf_counter() - start
    return RunOutcome(scenes=records, law=law, fit=fit)


@workflow("thesis")
def thesis(cfg: DictConfig, context: RunContext) -> RunOutcome:
    """Thesis Chapter 4 in one run: score Nadler, fit the law, tabulate (``+experiment=thesis``;
    see :func:`orientflow.fitting.thesis_workflow`)."""
    from orientflow.fitting import thesis_workflow

    return thesis_workflow(cfg, context)


def _validate_output(output_cfg: DictConfig) -> tuple[str, list[str]]:
    from orientflow.plots import PLOTS

    level = output_cfg.get("level", "scalars")
    if level not in artifacts.OUTPUT_LEVELS:
        raise ConfigError(f"output.level must be one of {list(artifacts.OUTPUT_LEVELS)}, "
                          f"got {level!r}")
    plots = list(output_cfg.get("plots") or [])
    unknown = [p for p in plots if p not in PLOTS]
    if unknown:
        raise ConfigError(f"output.plots has unknown figure(s) {unknown}; choose from "
                          f"{list(PLOTS)}")
    return level, plots


def _write_plots(records: list[SceneRecord], plots: list[str], output_dir: Path, dpi: int,
                 context: RunContext) -> list[str]:
    from orientflow.plots import PLOTS

    written = []
    for record in records:
        for kind in plots:
            path = output_dir / f"{record.scene.name}_{kind}.png"
            try:
                if PLOTS[kind](record.scene, record.solution, record.scores, path, dpi=dpi):
                    written.append(path.name)
            except Exception as error:  # a figure never costs the run its result
                context.warnings.append(f"figure {path.name} failed: {error!r}")
                log.exception("figure %s failed", path.name)
    return written


def run(cfg: DictConfig, output_dir: str | Path, choices: dict[str, str] | None = None) -> Path:
    """Run the experiment ``cfg`` into ``output_dir`` and return the path of ``result.h5``.

    This is the app without Hydra's command line (tests and notebooks call it with a config
    from Hydra's compose API).  A failure is recorded in ``result.h5`` as ``failed`` with its
    message, then re-raised: user errors as :class:`RunFailed`, bugs unchanged.
    """
    started = time.perf_counter()
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    context = RunContext(output_dir=output_dir, choices=dict(choices or {}))
    record = RunRecord(status=artifacts.STATUS_FAILED, metadata={
        "workflow": str(cfg.get("workflow", "")), "run_dir": str(output_dir.resolve()),
        "started_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "scene_label": _scene_label(cfg.get("scene")),
        **{f"choice_{group}": value for group, value in context.choices.items()},
    })
    try:
        job_cfg = {key: value for key, value in cfg.items() if key != "hydra"}
        record.config_yaml = OmegaConf.to_yaml(OmegaConf.create(job_cfg), resolve=True)
        level, plots = _validate_output(cfg.output)
        record.output_level = level
        name = str(cfg.get("workflow", "solve_and_score"))
        if name not in WORKFLOWS:
            raise ConfigError(f"workflow {name!r} is unknown; choose one of {sorted(WORKFLOWS)}")
        outcome = WORKFLOWS[name](cfg, context)
        record.scenes, record.law, record.fit = outcome.scenes, outcome.law, outcome.fit
        if plots:
            start = time.perf_counter()
            record.plots = _write_plots(outcome.scenes, plots, output_dir,
                                        int(cfg.output.get("dpi", 120)), context)
            context.timings["plot_s"] = time.perf_counter() - start
        record.status = artifacts.STATUS_COMPLETED
    except BaseException as error:
        record.error = str(error) or type(error).__name__
        record.error_type = type(error).__name__
        # The terminal shows a user error as one line; the artifact keeps where it came from.
        record.metadata["traceback"] = traceback.format_exc()
        record.timings = {**context.timings, "total_s": time.perf_counter() - started}
        record.warnings = context.warnings
        try:
            artifacts.write_result(output_dir / artifacts.RESULT_NAME, record)
        except OSError as write_error:  # keep the original error the one reported
            log.error("could not record the failure in result.h5: %s", write_error)
        if isinstance(error, USER_ERRORS):
            raise RunFailed(f"orientflow: {record.error}") from None
        raise
    for message in context.warnings:
        log.warning(message)
    record.warnings = context.warnings
    record.timings = {**context.timings, "total_s": time.perf_counter() - started}
    path = artifacts.write_result(output_dir / artifacts.RESULT_NAME, record)
    log.info("wrote %s", path)
    return path


CHOICE_GROUPS = ("scene", "law", "scheme", "gradient", "optimizer", "output")


def _choices(choices: Any) -> dict[str, str]:
    return {group: str(choices[group]) for group in CHOICE_GROUPS if group in choices}


def compose_config(overrides: list[str] | tuple[str, ...] = ()) -> tuple[DictConfig,
                                                                         dict[str, str]]:
    """The app's config for ``overrides`` (command-line syntax) via Hydra's compose API.

    Returns:
        ``(cfg, choices)``: the job config (without the ``hydra`` node) and the chosen
        group options, ready for :func:`run`.  Config errors raise Hydra's exceptions.
    """
    from hydra import compose, initialize_config_module

    with initialize_config_module(config_module="orientflow.conf", version_base="1.3"):
        cfg = compose("config", overrides=list(overrides), return_hydra_config=True)
    choices = _choices(cfg.hydra.runtime.choices)
    with open_dict(cfg):
        del cfg["hydra"]
    return cfg, choices


@hydra.main(version_base="1.3", config_path="pkg://orientflow.conf", config_name="config")
def _hydra_app(cfg: DictConfig) -> float:
    hydra_cfg = HydraConfig.get()
    try:
        path = run(cfg, hydra_cfg.runtime.output_dir, _choices(hydra_cfg.runtime.choices))
    except RunFailed as error:
        log.error("run failed: %s", str(error).removeprefix("orientflow: "))
        if hydra_cfg.mode == RunMode.RUN:
            # One line on stderr and exit status 1; in a multirun the other jobs go on and
            # Hydra reports the failure (exit status 1) when the sweep ends.
            raise SystemExit(1) from None
        raise
    summary = artifacts.read_summary(path)
    values = [s["scores"]["err"] for s in summary["scenes"] if s.get("scores")]
    # The return value is what Hydra's sweepers (e.g. Optuna) minimise: the mean Err.
    return float(np.mean(values)) if values else math.nan


def main() -> None:
    """Console entry point ``orientflow`` (and ``python -m orientflow``)."""
    try:
        _hydra_app()
    except BrokenPipeError:  # output piped into a reader that stopped, e.g. `--help | head`
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        raise SystemExit(1) from None


if __name__ == "__main__":
    main()
