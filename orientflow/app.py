"""The ``orientflow`` command: a Hydra app over the config tree in ``conf/``.

A run loads its scenes, builds the law and the scheme from their ``_target_``, optionally fits
the law, solves and scores every scene, and writes ``result.h5`` (see ``docs/artifacts.md``),
figures and a log into its own run directory.  What a run does is a *workflow*
(``cfg.workflow``): a function ``(cfg, context) -> RunOutcome`` registered in
:data:`WORKFLOWS` with :func:`workflow`; the default is ``solve_and_score``.  The building
blocks (:func:`load_scenes`, :func:`build_law`, :func:`build_scheme`, :func:`fit_law`,
:func:`solve_scenes`) are public so that a workflow is a few lines.

Errors a user can fix (an :class:`~orientflow.errors.OrientflowError`: a bad override, an
unreadable scene file, a parameter out of bounds) end the run with one sentence and a
non-zero exit status, and leave a ``result.h5`` marked ``failed`` with that sentence; anything
else is a bug and keeps its traceback.  Ctrl-C ends a run with a ``result.h5`` marked
``interrupted`` (a fit keeps its history so far) and exit status 130.  A run never writes
into a directory holding another run: the run (or sweep) directory is claimed exclusively
before anything is written, and a claimed or used one is refused.  Every ``_target_`` is
resolved and type-checked before it is called.
"""

from __future__ import annotations

import dataclasses
import inspect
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
from hydra.errors import CompactHydraException
from hydra.experimental.callback import Callback
from hydra.types import RunMode
from omegaconf import DictConfig, ListConfig, OmegaConf, open_dict

import orientflow
from orientflow import artifacts, naming  # noqa: F401  (naming: the run-name resolvers)
from orientflow import config as schema
from orientflow.artifacts import RunRecord, SceneRecord
from orientflow.errors import ConfigError, FitInterrupted, OrientflowError

log = logging.getLogger("orientflow")


class RunFailed(CompactHydraException):
    """A run failed for a reason the user can fix; Hydra prints only this message.

    Raised after the failed result has been written, so the exit status is non-zero and no
    traceback hides the message.
    """


class RunInterrupted(CompactHydraException):
    """A run was stopped by Ctrl-C; raised after the ``interrupted`` result was written."""


# Errors whose message is the whole story for a user; anything else (a bare ValueError or
# OSError from a library included) is a bug and keeps its traceback (the run is still
# recorded as failed first).
USER_ERRORS: tuple[type[BaseException], ...] = (OrientflowError,)
EXIT_INTERRUPTED = 130  # the shell's status for a process ended by SIGINT


def _scene_label(scene_cfg: Any) -> str:
    """A short name for a run's scenes, for directory names: ``label`` or the joined names."""
    if not isinstance(scene_cfg, DictConfig):
        return "scene"
    if scene_cfg.get("label"):
        return artifacts.safe_stem(str(scene_cfg.label))
    names = scene_cfg.get("names")
    if isinstance(names, ListConfig) and len(names) > 0:
        stems = [artifacts.safe_stem(Path(str(n)).stem) for n in names]
        return stems[0] if len(stems) == 1 else f"{stems[0]}+{len(stems) - 1}"
    return "scene"


if not OmegaConf.has_resolver("orientflow_label"):
    OmegaConf.register_new_resolver("orientflow_label", _scene_label)


# The file that claims a run (or sweep) directory for one run; created exclusively, so two
# runs started together into one directory cannot both have it.
CLAIM_NAME = ".orientflow-claim"
# What a directory holding a run (or an older run without a claim) contains.
_RUN_TRACES = (CLAIM_NAME, artifacts.RESULT_NAME, ".hydra", "orientflow.log", "multirun.yaml")


def claim_directory(directory: str | Path, what: str = "run") -> Path:
    """Create ``directory`` if needed and claim it for this process.

    Raises:
        ConfigError: the directory already holds a run's files (a result, Hydra's record, a
            log, or another run's claim), or it cannot be written.
    """
    directory = Path(directory)
    key = "hydra.run.dir" if what == "run" else "hydra.sweep.dir"
    try:
        directory.mkdir(parents=True, exist_ok=True)
        traces = [name for name in _RUN_TRACES if (directory / name).exists()]
        if traces:
            raise ConfigError(f"{what} directory {str(directory)!r} already holds another "
                              f"run ({', '.join(traces)}); choose a new {key} or remove it")
        handle = os.open(directory / CLAIM_NAME, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
    except FileExistsError:
        raise ConfigError(f"{what} directory {str(directory)!r} was claimed by another run "
                          f"started at the same time; choose a new {key}") from None
    except OSError as error:
        raise ConfigError(f"output directory {str(directory)!r} is not writable "
                          f"({error.strerror or error}); set hydra.run.dir (or "
                          "hydra.sweep.dir) to a writable place") from None
    with os.fdopen(handle, "w") as claim:
        claim.write(f"pid {os.getpid()} started "
                    f"{datetime.now(timezone.utc).isoformat(timespec='seconds')}\n")
    return directory


class OutputDirectoryCheck(Callback):
    """Before any job starts: validates the config (``orientflow.config``) and claims the
    run (or sweep) directory, refusing one that holds another run's files.

    Hydra turns exceptions of callbacks into warnings, so this one exits the process itself
    (exit status 1, the reason on stderr, nothing written).
    """

    @staticmethod
    def _check(config: DictConfig, directory: str, what: str) -> None:
        try:
            schema.validate(config)
            claim_directory(directory, what)
        except ConfigError as error:
            print(f"orientflow: {error}", file=sys.stderr)
            raise SystemExit(1) from None

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        # The run directory interpolates ${hydra:...}, which needs HydraConfig set; Hydra
        # sets the same config itself right after this callback.
        HydraConfig.instance().set_config(config)
        self._check(config, str(config.hydra.run.dir), "run")

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        HydraConfig.instance().set_config(config)
        self._check(config, str(config.hydra.sweep.dir), "sweep")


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
    representation: str = "T"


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


def _locate(target: Any, key: str) -> Any:
    """The object a ``_target_`` string names, imported but not called."""
    if not isinstance(target, str) or not target.strip():
        raise ConfigError(f"{key} must be the import path of a class, got {target!r}")
    try:
        return hydra.utils.get_object(target)
    except Exception as error:  # an unknown module or name: the user's typo
        reason = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise ConfigError(f"{key} {target!r} cannot be imported ({reason})") from None


def _returns(function: Any, cls: type) -> bool:
    """Whether ``function`` declares (by annotation) that it returns a ``cls``."""
    try:
        returned = inspect.signature(function, eval_str=True).return_annotation
    except (TypeError, ValueError, NameError):
        return False
    return isinstance(returned, type) and issubclass(returned, cls)


def _call_target(node: DictConfig, group: str, base: type, example: str, *,
                 numbers_only: bool = False, factory: bool = False) -> Any:
    """Build ``cfg.<group>`` from its ``_target_`` after checking what will be called.

    The target is imported, then refused unless it is a subclass of ``base`` (or, with
    ``factory``, a function annotated to return one); the other keys must bind to its
    signature (and be numbers with ``numbers_only``).  Only then is it called, with plain
    values: nested ``_target_`` nodes are never instantiated.

    Raises:
        ConfigError: no or a wrong ``_target_``, Hydra's ``_args_``/``_partial_`` keys,
            unknown parameters, a value of the wrong kind; the message names the key.
    """
    if not isinstance(node, DictConfig) or "_target_" not in node:
        raise ConfigError(f"{group} has no _target_ (its class, e.g. {example})")
    target = node.get("_target_")
    special = sorted(str(k) for k in node if str(k).startswith("_") and k != "_target_")
    if special:
        raise ConfigError(f"{group}: {', '.join(special)} are not supported; give the "
                          "target's parameters as plain keys")
    built_by = _locate(target, f"{group}._target_")
    kind = f"{base.__module__}.{base.__name__}"
    if isinstance(built_by, type):
        if not issubclass(built_by, base):
            raise ConfigError(f"{group}._target_ {target} is not a subclass of {kind}")
    elif not (factory and callable(built_by) and _returns(built_by, base)):
        raise ConfigError(f"{group}._target_ {target} is not a subclass of {kind}"
                          + (f" nor a function annotated to return a {base.__name__}"
                             if factory else ""))
    parameters = {str(k): v for k, v in OmegaConf.to_container(node, resolve=True).items()
                  if k != "_target_"}
    if numbers_only:
        # A law's free parameters are numbers; its other options (e.g. Spline's shape) may
        # be words, which the law's constructor checks.
        declared = getattr(built_by, "parameters", None)
        for key, value in parameters.items():
            if isinstance(declared, dict) and key not in declared and isinstance(value, str):
                continue
            _check_number(value, f"{group}.{key}")
    try:
        inspect.signature(built_by).bind(**parameters)
    except TypeError as error:
        raise ConfigError(f"{group} {target}: {error}") from None
    except ValueError:  # no signature to inspect (a C type); the call itself will tell
        pass
    accepted = _keywords(built_by) if isinstance(built_by, type) else None
    unknown = sorted(set(parameters) - accepted) if accepted is not None else []
    if unknown:
        raise ConfigError(f"{group} {target}: unknown parameter(s) {unknown}; it takes "
                          f"{', '.join(sorted(accepted))}")
    built = built_by(**parameters)
    if not isinstance(built, base):  # a factory that lied about its return type
        raise ConfigError(f"{group}._target_ {target} returned a {type(built).__name__}, "
                          f"not a {kind}")
    return built


def _keywords(cls: type) -> set[str] | None:
    """The keyword arguments ``cls(...)`` accepts, following ``**options`` passed up the
    class hierarchy; None when some ``__init__`` accepts any keyword."""
    names: set[str] = set()
    for klass in cls.__mro__:
        init = klass.__dict__.get("__init__")
        if init is None:
            continue
        if klass is object:
            return None
        try:
            parameters = inspect.signature(init).parameters.values()
        except (TypeError, ValueError):
            return None
        names |= {p.name for p in parameters if p.kind in (p.POSITIONAL_OR_KEYWORD,
                                                           p.KEYWORD_ONLY)} - {"self"}
        if not any(p.kind == p.VAR_KEYWORD for p in parameters):
            return names
    return None


def _check_number(value: Any, key: str) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{key} must be a number, got {value!r}")


def _build(group_cfg: DictConfig, group: str, base: type, example: str) -> Any:
    """Build ``cfg.<group>`` (law or scheme) after checking that its parameters are numbers."""
    return _call_target(group_cfg, group, base, example, numbers_only=True)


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
    :class:`~orientflow.gradients.GradientEstimator`); its switches (``divergence_free``,
    ``twicing``) must be booleans, its other parameters numbers."""
    from orientflow.gradients import GradientEstimator

    if isinstance(gradient_cfg, DictConfig):
        for key, value in gradient_cfg.items():
            if key in ("divergence_free", "twicing"):
                if not isinstance(value, bool):
                    raise ConfigError(f"gradient.{key} must be true or false, got {value!r}")
            elif not str(key).startswith("_"):
                _check_number(value, f"gradient.{key}")
    return _call_target(gradient_cfg, "gradient", GradientEstimator,
                        "orientflow.gradients.Auto")


def build_optimizer(optimizer_cfg: DictConfig) -> Any:
    """The optimiser of ``cfg.optimizer`` (an :class:`~orientflow.optimisers.Optimizer`)."""
    from orientflow.optimisers import Optimizer

    return _call_target(optimizer_cfg, "optimizer", Optimizer, "orientflow.optimisers.CMA")


def solve_options(cfg: DictConfig, scheme: Any) -> dict[str, Any]:
    """Keyword arguments of :func:`orientflow.solve`: ``cfg.solve`` (checked by
    :class:`orientflow.config.SolveConfig`) plus the scheme and the gradient estimator
    (``cfg.gradient``)."""
    checked = schema.validate(cfg)["solve"]
    options = {"scheme": scheme, **dataclasses.asdict(checked)}
    if cfg.get("gradient") is not None:
        options["gradient"] = build_gradient(cfg.gradient)
    return options


def load_scenes(scene_cfg: DictConfig) -> list[orientflow.Scene]:
    """The run's scenes: ``generator`` (a ``_target_`` returning a Scene) or ``names``
    (packaged scene names or file paths, read with :func:`orientflow.load_scene`).

    Raises:
        ConfigError: neither is given, or a name is unknown or a file unreadable.
    """
    if "generator" in scene_cfg and scene_cfg.generator is not None:
        return [_call_target(scene_cfg.generator, "scene.generator", orientflow.Scene,
                             "orientflow.kinematic_hopper", factory=True)]
    if OmegaConf.is_missing(scene_cfg, "names"):
        raise ConfigError("scene.names is not set: give packaged names or file paths, e.g. "
                          "scene.names=[rice_10mm] or scene=file scene.names=[/data/run.h5]")
    names = scene_cfg.names
    if isinstance(names, str):
        names = [names]
    if len(names) == 0:
        raise ConfigError("scene.names is empty: give at least one scene")
    scenes = []
    from orientflow.scenes.io import load_scene_isolated

    for name in names:
        try:
            # Files from elsewhere are read in a child process: a hostile one cannot hang
            # or crash the run.
            scenes.append(load_scene_isolated(str(name)))
        except orientflow.SceneError as error:
            raise ConfigError(f"scene {str(name)!r} cannot be loaded: {error}") from None
    seen = [s.name for s in scenes]
    if len(set(seen)) != len(seen):
        raise ConfigError(f"scene.names loads the same scene twice ({seen}); give each once")
    return scenes


def law_range(law: orientflow.Law, scene: orientflow.Scene,
              solution: orientflow.Solution, options: dict[str, Any] | None = None
              ) -> dict[str, float | bool]:
    """``lam``/``psi`` extremes over the valid nodes and whether they break eq. 3.20's
    expectation (``|lam| < 1``, ``psi > 0``), which the thesis's own fit violates.
    ``options``: the solve's options (for a law that reads the kinematics, which are the
    scene's cached ones of the solve's gradient)."""
    A = solution.A[solution.valid]
    if A.shape[0] == 0:
        return {}
    flow = None
    if law.depends_on_flow:
        from orientflow.gradients import DEFAULT_GRADIENT
        from orientflow.laws import FlowRow

        options = options or {}
        kinematics = scene.kinematics(exact=options.get("exact_gradient", False),
                                      gradient=options.get("gradient", DEFAULT_GRADIENT))
        flow = FlowRow.from_gradient(kinematics.L[solution.valid])
    lam, psi = (np.broadcast_to(v, A.shape[:1]) for v in law(scene.r_g, A, flow))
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
        scores = orientflow.score(solution, scene, context.representation)
        record = SceneRecord(scene=scene, solution=solution, scores=scores, timings={
            "solve_s": solved - start, "score_s": time.perf_counter() - solved,
            "march_s": solution.diagnostics.wall_time_s})
        record.law_range = law_range(law, scene, solution, options)
        diagnostics = solution.diagnostics
        if diagnostics.masked_summary():
            context.warnings.append(f"{scene.name}: {diagnostics.masked_summary()}")
        if record.law_range.get("expectation_violated"):
            context.warnings.append(
                f"{scene.name}: the law gives lam in [{record.law_range['lam_min']:.3g}, "
                f"{record.law_range['lam_max']:.3g}], psi in [{record.law_range['psi_min']:.3g}"
                f", {record.law_range['psi_max']:.3g}], outside |lam| < 1, psi > 0 (eq. 3.20)")
        summary = (f"err {scores.err:.4g}, E_A {100 * scores.e_a:.2f} % ({scores.representation}"
                   f" form) over {scores.n_nodes} nodes" if scores is not None
                   else "no measurement, not scored")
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
    optimizer = build_optimizer(cfg.optimizer)
    log.info("fitting %s to %s with %s", law.name, [s.name for s in scenes],
             type(optimizer).__name__)
    fit_options = dataclasses.asdict(schema.validate(cfg)["fit"])
    fit_options.setdefault("representation", str(cfg.get("score", {}).get("representation", "T")))
    return fitting.fit(scenes, law, optimizer, solve_options=options, **fit_options)


@workflow("solve_and_score")
def solve_and_score(cfg: DictConfig, context: RunContext) -> RunOutcome:
    """Load the scenes, fit the law if an optimiser is chosen, then solve and score all."""
    start = time.perf_counter()
    scenes = load_scenes(cfg.scene)
    law = build_law(cfg.law)
    options = solve_options(cfg, build_scheme(cfg.scheme))
    context.timings["load_s"] = time.perf_counter() - start
    from orientflow.inlet import prepare_from_config

    start = time.perf_counter()
    scenes = prepare_from_config(cfg, scenes, law, options)
    context.timings["inlet_s"] = time.perf_counter() - start
    fit = None
    if cfg.optimizer.get("_target_"):
        start = time.perf_counter()
        fit = fit_law(cfg, scenes, law, options)
        context.timings["fit_s"] = time.perf_counter() - start
        law = fit.best_law
        log.info("fit: best %s = %.6g after %d evaluations: %r", cfg.fit.objective,
                 fit.best_value, fit.n_evaluations, law)
        from orientflow.uncertainty import report_fit

        report_fit(cfg, fit, scenes, options, context)
        scenes = prepare_from_config(cfg, scenes, law, options)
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


@workflow("homogeneous_start")
def homogeneous_start(cfg: DictConfig, context: RunContext) -> RunOutcome:
    """The thesis's optimisation start: linear-zeta fitted to homogeneous steady states
    (``+experiment=homogeneous_start``; see :mod:`orientflow.homogeneous_start`)."""
    from orientflow.homogeneous_start import homogeneous_start_workflow

    return homogeneous_start_workflow(cfg, context)


def _validate_output(cfg: DictConfig) -> tuple[str, list[str]]:
    checked = schema.validate(cfg)["output"]
    return checked.level, list(checked.plots)


def _write_plots(records: list[SceneRecord], plots: list[str], output_dir: Path, dpi: int,
                 context: RunContext) -> list[str]:
    from orientflow.plots import PLOTS

    written = []
    for record in records:
        for kind in plots:
            # A scene's name comes from its file: never a path, only a sanitised stem.
            path = output_dir / f"{artifacts.safe_stem(record.scene.name)}_{kind}.png"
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
    message, then re-raised: user errors as :class:`RunFailed`, bugs unchanged.  Ctrl-C is
    recorded as ``interrupted`` (with the fit's history so far) and re-raised as
    :class:`RunInterrupted`.  A directory that already holds a ``result.h5`` is refused
    (:class:`RunFailed`, nothing written): it belongs to another run.
    """
    started = time.perf_counter()
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    if (output_dir / artifacts.RESULT_NAME).exists():
        raise RunFailed(f"orientflow: {str(output_dir)!r} already holds another run's "
                        f"{artifacts.RESULT_NAME}; choose a new directory") from None
    context = RunContext(output_dir=output_dir, choices=dict(choices or {}),
                         representation=str(cfg.get("score", {}).get("representation", "T")))
    record = RunRecord(status=artifacts.STATUS_FAILED, metadata={
        "workflow": str(cfg.get("workflow", "")), "run_dir": str(output_dir.resolve()),
        "started_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "scene_label": _scene_label(cfg.get("scene")),
        **{f"choice_{group}": value for group, value in context.choices.items()},
    })
    try:
        job_cfg = {key: value for key, value in cfg.items() if key != "hydra"}
        record.config_yaml = OmegaConf.to_yaml(OmegaConf.create(job_cfg), resolve=True)
        level, plots = _validate_output(cfg)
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
        interrupted = isinstance(error, (KeyboardInterrupt, FitInterrupted))
        if interrupted:
            record.status = artifacts.STATUS_INTERRUPTED
            partial = getattr(error, "partial", None)
            record.fit = partial if partial is not None else record.fit
            record.error = str(error) or "interrupted by the user (Ctrl-C)"
        else:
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
        if interrupted:
            raise RunInterrupted(f"orientflow: {record.error}") from None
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
        group options, ready for :func:`run`.

    Raises:
        ConfigError: an unknown or invalid ``solve``/``fit``/``output`` key or value (the
            message lists the valid keys).  Other config errors raise Hydra's exceptions.
    """
    from hydra import compose, initialize_config_module

    check_override_keys(overrides)
    with initialize_config_module(config_module="orientflow.conf", version_base="1.3"):
        cfg = compose("config", overrides=list(overrides), return_hydra_config=True)
    choices = _choices(cfg.hydra.runtime.choices)
    with open_dict(cfg):
        del cfg["hydra"]
    schema.validate(cfg)
    return cfg, choices


def check_override_keys(overrides: list[str] | tuple[str, ...]) -> None:
    """Refuse command-line overrides of ``solve``/``fit``/``output`` keys that do not exist
    (with or without ``+``), before Hydra would suggest adding them.

    Raises:
        ConfigError: naming the key and listing the section's valid keys.
    """
    for override in overrides:
        if override.startswith("-") or ("=" not in override and not override.startswith("~")):
            continue
        key = override.split("=", 1)[0].lstrip("~+").split("@", 1)[0]
        section, _, rest = key.partition(".")
        if section in schema.SECTIONS and rest:
            option = rest.split(".", 1)[0]
            if option not in schema.valid_keys(section):
                raise ConfigError(schema.unknown_key_message(section, option))


@hydra.main(version_base="1.3", config_path="pkg://orientflow.conf", config_name="config")
def _hydra_app(cfg: DictConfig) -> float:
    hydra_cfg = HydraConfig.get()
    try:
        path = run(cfg, hydra_cfg.runtime.output_dir, _choices(hydra_cfg.runtime.choices))
    except RunInterrupted as error:
        log.error("%s", str(error).removeprefix("orientflow: "))
        raise SystemExit(EXIT_INTERRUPTED) from None  # Ctrl-C ends a sweep too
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


def _validate_printed_config(arguments: list[str]) -> None:
    """After ``--cfg``/``-c`` printed the config: check it as a run would (ranges, choices),
    so that ``--cfg job`` does not pass a config a run would refuse."""
    overrides = [a for a in arguments if "=" in a and not a.startswith("-")]
    compose_config(overrides)


def main() -> None:
    """Console entry point ``orientflow`` (and ``python -m orientflow``)."""
    arguments = sys.argv[1:]
    try:
        check_override_keys(arguments)
    except ConfigError as error:
        print(f"orientflow: {error}", file=sys.stderr)
        raise SystemExit(1) from None
    try:
        _hydra_app()
        if any(a in ("--cfg", "-c") or a.startswith("--cfg=") for a in arguments):
            _validate_printed_config(arguments)
    except ConfigError as error:
        print(f"orientflow: {error}", file=sys.stderr)
        raise SystemExit(1) from None
    except KeyboardInterrupt:  # Ctrl-C before a run started (a run records it itself)
        print("orientflow: interrupted by the user (Ctrl-C)", file=sys.stderr)
        raise SystemExit(EXIT_INTERRUPTED) from None
    except BrokenPipeError:  # output piped into a reader that stopped, e.g. `--help | head`
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        raise SystemExit(1) from None


if __name__ == "__main__":
    main()
