"""The ``orientflow`` command: a Hydra app over the config tree in ``conf/``.

A run validates its config, claims its run directory, runs the workflow the config names
(:func:`orientflow.experiment.run.run_workflow`: load the scenes, build the law and the
scheme, optionally fit, solve and score), then writes what the workflow returned:
``result.h5`` (see ``docs/artifacts.md``), its text files and figures, and a log, into its own
run directory.  This module is the interface: it computes nothing itself.

Errors a user can fix (an :class:`~orientflow.errors.OrientflowError`: a bad override, an
unreadable scene file, a parameter out of bounds) end the run with one sentence and a
non-zero exit status, and leave a ``result.h5`` marked ``failed`` with that sentence; anything
else is a bug and keeps its traceback.  Ctrl-C ends a run with a ``result.h5`` marked
``interrupted`` (a fit keeps its history so far) and exit status 130.  A run never writes
into a directory holding another run: the run (or sweep) directory is claimed exclusively
before anything is written, and a claimed or used one is refused.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import sys
import time
import traceback
from collections.abc import Iterator, Mapping
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import hydra
import numpy as np
from hydra.core.hydra_config import HydraConfig
from hydra.errors import CompactHydraException
from hydra.experimental.callback import Callback
from hydra.types import RunMode
from omegaconf import DictConfig, ListConfig, OmegaConf, open_dict
from omegaconf.errors import OmegaConfBaseException

from orientflow import artifacts, lifetime, naming  # noqa: F401  (naming: the run-name resolvers)
from orientflow.artifacts import RunRecord
from orientflow.errors import ConfigError, FitInterrupted, OrientflowError, reason
from orientflow.experiment import compose_cache
from orientflow.experiment import config as schema
from orientflow.experiment.build import check_config
from orientflow.experiment.config import CHOICE_GROUPS
from orientflow.experiment.overrides import (
    check_override_keys,
    plain_experiment,
    sets_no_run_mode,
)
from orientflow.experiment.run import RunContext, SceneRecord, run_workflow
from orientflow.figures import scenes as scene_figures

if TYPE_CHECKING:  # loaded with a fit (orientflow/experiment/requests.py)
    from orientflow.experiment.requests import RunFigure, UncertaintyReport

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
EXIT_INTERRUPTED = lifetime.EXIT_INTERRUPTED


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
CLAIM_NAME = artifacts.CLAIM_NAME
# What a directory holding a run (or an older run without a claim) contains.
_RUN_TRACES = (CLAIM_NAME, artifacts.RESULT_NAME, artifacts.FAILURE_NAME, ".hydra",
               "orientflow.log", "multirun.yaml")


# Free space a run directory must have when it is claimed: Hydra's own files and the log are
# written before the run starts, where a full disk would end in Hydra's traceback; the
# result and the figures are written later, and a failure there is recorded (artifacts).
MIN_FREE_BYTES = 1024**2
# Files (inodes) likewise: a file system out of inodes refuses to create the log file.
MIN_FREE_FILES = 64


def _check_free_space(directory: Path) -> None:
    stats = os.statvfs(directory)
    free = stats.f_bavail * stats.f_frsize
    # f_files == 0: the file system sets no limit on the number of files (btrfs, NFS).
    files = stats.f_favail if stats.f_files else MIN_FREE_FILES
    if free < MIN_FREE_BYTES or files < MIN_FREE_FILES:
        what = (f"{free // 1024} kB free, less than the {MIN_FREE_BYTES // 1024**2} MB"
                if free < MIN_FREE_BYTES else
                f"room for {files} more files, fewer than the {MIN_FREE_FILES}")
        raise ConfigError(f"output directory {str(directory)!r} has {what} a run needs; free "
                          "space or set hydra.run.dir (or hydra.sweep.dir) to another place")


# System directories a run never writes into (nor below the first group).
_SYSTEM_TREES = ("/bin", "/boot", "/dev", "/etc", "/lib", "/lib32", "/lib64", "/proc", "/sbin",
                 "/sys", "/usr")
_SYSTEM_DIRECTORIES = ("/", "/home", "/media", "/mnt", "/opt", "/root", "/run", "/srv", "/tmp",
                       "/var", "/var/tmp")


def _refuse_system_directory(directory: Path, key: str) -> None:
    """Refuse a run directory that is, or lies in, a system directory (``hydra.run.dir=/``)."""
    resolved = directory.expanduser().resolve()
    text = resolved.as_posix()
    if text in _SYSTEM_DIRECTORIES or text == Path.home().resolve().as_posix() or any(
            text == tree or text.startswith(tree + "/") for tree in _SYSTEM_TREES):
        raise ConfigError(f"{key}={str(directory)!r} is a system directory; choose a "
                          "directory of its own for the run, e.g. outputs/my-run")


def claim_directory(directory: str | Path, what: str = "run") -> Path:
    """Create ``directory`` if needed and claim it for this process.

    Raises:
        ConfigError: the directory already holds a run's files (a result, Hydra's record, a
            log, or another run's claim), or it cannot be written.
    """
    key = "hydra.run.dir" if what == "run" else "hydra.sweep.dir"
    # A run writes into a directory of its own, never into the one it was started from
    # (an empty hydra.run.dir would be Path('.')).
    if not str(directory).strip() or Path(directory).resolve() == Path.cwd().resolve():
        raise ConfigError(f"{key}={str(directory)!r} is the current directory; choose a "
                          "directory of its own for the run, e.g. outputs/my-run")
    directory = Path(directory)
    _refuse_system_directory(directory, key)
    try:
        try:
            directory.mkdir(parents=True, exist_ok=True)
        except FileExistsError:  # a file, or a symbolic link to nothing, holds the name
            raise ConfigError(f"{what} directory {str(directory)!r} exists and is not a "
                              f"directory (a file, or a link to nothing); choose a new "
                              f"{key}") from None
        _check_free_space(directory)
        traces = [name for name in _RUN_TRACES if (directory / name).exists()]
        if traces:
            raise ConfigError(f"{what} directory {str(directory)!r} already holds another "
                              f"run ({', '.join(traces)}); choose a new {key} or remove it")
        others = sorted(entry.name for entry in directory.iterdir())
        if others:  # not a run's: a run writes into a directory of its own, never among files
            raise ConfigError(f"{what} directory {str(directory)!r} is not empty (it holds "
                              f"{', '.join(repr(n) for n in others[:3])}"
                              f"{', ...' if len(others) > 3 else ''}); choose a new or "
                              f"empty {key}")
        handle = os.open(directory / CLAIM_NAME, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
    except FileExistsError:
        raise ConfigError(f"{what} directory {str(directory)!r} was claimed by another run "
                          f"started at the same time; choose a new {key}") from None
    except OSError as error:
        raise ConfigError(f"output directory {str(directory)!r} is not writable "
                          f"({error.strerror or error}); set hydra.run.dir (or "
                          "hydra.sweep.dir) to a writable place") from None
    try:
        with os.fdopen(handle, "w") as claim:
            claim.write(f"pid {os.getpid()} started "
                        f"{datetime.now(timezone.utc).isoformat(timespec='seconds')}\n")
    except OSError as error:  # a full disk: the claim exists but cannot say whose it is
        raise ConfigError(f"output directory {str(directory)!r} is not writable "
                          f"({error.strerror or error}); free space or set hydra.run.dir "
                          "(or hydra.sweep.dir) to another place") from None
    return directory


class OutputDirectoryCheck(Callback):
    """Before any job starts: validates the config (``orientflow.experiment.config``) and claims the
    run (or sweep) directory, refusing one that holds another run's files.

    Hydra turns exceptions of callbacks into warnings, so this one exits the process itself
    (exit status 1, the reason on stderr, nothing written).  A single run's job, which runs
    next in this process with the same config, takes the checked sections from here
    (:func:`checked_before`) instead of validating again.
    """

    # (the job's resolved config, its checked sections) of the last single run checked.
    checked: ClassVar[tuple[dict[Any, Any], schema.RunConfig] | None] = None

    @staticmethod
    def _check(config: DictConfig, directory: str, what: str) -> schema.RunConfig:
        try:
            checked = validate(config)
            claim_directory(directory, what)
        except ConfigError as error:
            print(f"orientflow: {error}", file=sys.stderr)
            raise SystemExit(1) from None
        return checked

    @staticmethod
    def _directory(config: DictConfig, key: str) -> str:
        """``hydra.<key>.dir`` resolved, or one sentence and exit 1 (an unset variable)."""
        try:
            return str(config.hydra[key].dir)
        except OmegaConfBaseException as error:
            reason = str(error).splitlines()[0] if str(error) else type(error).__name__
            print(f"orientflow: hydra.{key}.dir cannot be resolved: {reason}", file=sys.stderr)
            raise SystemExit(1) from None

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        # The run directory interpolates ${hydra:...}, which reads HydraConfig's config;
        # Hydra sets it (a read-only copy of the hydra node) right after this callback, so
        # until then the config itself does, uncopied.
        HydraConfig.instance().cfg = config  # type: ignore[assignment]
        checked = self._check(config, self._directory(config, "run"), "run")
        OutputDirectoryCheck.checked = (schema.job_container(config), checked)

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        HydraConfig.instance().set_config(config)  # (the sweeper reads it from here on)
        self._check(config, self._directory(config, "sweep"), "sweep")


def checked_before(container: dict[Any, Any]) -> schema.RunConfig | None:
    """The sections :class:`OutputDirectoryCheck` checked for the job whose resolved config
    is ``container`` (:func:`orientflow.experiment.config.job_container`), or
    :func:`compose_config` for the config it returned, once; None if it checked another
    config (a sweep's jobs, a config changed or built without either)."""
    found, OutputDirectoryCheck.checked = OutputDirectoryCheck.checked, None
    return found[1] if found is not None and found[0] == container else None


def validate(cfg: DictConfig) -> schema.RunConfig:
    """Check a composed config's values (:func:`orientflow.experiment.config.validate`, and the
    figure names of ``output.plots``); returns the checked sections, which :func:`run` hands
    to the workflow.  A run also builds its objects before it starts
    (:func:`orientflow.experiment.build.check_config`).

    Raises:
        ConfigError: naming the key.
    """
    checked = schema.validate(cfg)
    scene_figures.check_plot_names(checked.output.plots)
    return checked


def _add_uncertainty_report(files: dict[str, str], report: UncertaintyReport,
                            context: RunContext) -> None:
    """Put the fit's ``uncertainty.md`` into ``files``; a failure to format it costs the run
    that file only (a warning, with its traceback in the log), as the checks it reports on
    (:func:`orientflow.experiment.run.run_checks`)."""
    # Imported here, as the fit figures below: they bring the fitting layer's uncertainty
    # modules, which a run without a fit need not load (docs/speed.md).
    from orientflow.uncertainty_report import uncertainty_markdown

    try:
        files["uncertainty.md"] = uncertainty_markdown(report)
    except Exception as error:  # the fit and the scenes are kept whatever the report does
        log.exception("the uncertainty report could not be written")
        context.warnings.append(f"the uncertainty report after the fit failed "
                                f"({reason(error)}); the fit is kept, without it")


def _draw_run_figure(figure: RunFigure, output_dir: Path, dpi: int,
                     context: RunContext) -> None:
    """Draw a workflow's run-level figure; a failure is a warning, never the run's end."""
    # Imported on use: about 0.09 s of CPU on top of the app's (tests/test_lazy_imports.py).
    from orientflow.figures.fits import draw_run_figure

    path = output_dir / figure.file_name
    try:
        draw_run_figure(figure, path, dpi)
    except Exception as error:  # a figure never costs the run its result; the log keeps why
        _figure_failed(path, error, context)


def _figure_failed(path: Path, error: Exception, context: RunContext) -> None:
    """A figure that failed is a warning: one line for a file that could not be written
    (disk full, read-only; the partial file removed), the traceback in the log otherwise."""
    if isinstance(error, OSError):
        context.warnings.append(f"figure {path.name} failed: "
                                f"{artifacts.write_error(path, error)}")
        try:
            path.unlink(missing_ok=True)
        except OSError:
            pass
        return
    context.warnings.append(f"figure {path.name} failed: {error!r}")
    log.exception("figure %s failed", path.name)


def _write_plots(records: list[SceneRecord], plots: list[str], output_dir: Path, dpi: int,
                 context: RunContext) -> list[str]:
    written = []
    for record in records:
        if record.solution is None:  # nothing solved: nothing to draw
            continue
        for kind in plots:
            # A scene's name comes from its file: never a path, only a sanitised stem.
            path = output_dir / f"{artifacts.safe_stem(record.scene.name)}_{kind}.png"
            try:
                if scene_figures.PLOTS[kind](record.scene, record.solution, record.scores, path,
                                       dpi=dpi):
                    written.append(path.name)
            except Exception as error:  # a figure never costs the run its result
                _figure_failed(path, error, context)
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
    return _run(cfg, output_dir, choices)[0]


def _run(cfg: DictConfig, output_dir: str | Path,
         choices: dict[str, str] | None) -> tuple[Path, RunRecord]:
    """:func:`run`, which also returns the record it wrote to ``result.h5``."""
    started = time.perf_counter()
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    if (output_dir / artifacts.RESULT_NAME).exists():
        raise RunFailed(f"orientflow: {str(output_dir)!r} already holds another run's "
                        f"{artifacts.RESULT_NAME}; choose a new directory") from None
    context = RunContext(output_dir=output_dir, choices=dict(choices or {}))
    result_path = output_dir / artifacts.RESULT_NAME
    # The code and host as the run starts: a long run must not record a commit made while it
    # ran (the writer's own environment() is for results written outside a run).
    record = RunRecord(status=artifacts.STATUS_FAILED, metadata={
        **artifacts.environment(),
        "workflow": str(cfg.get("workflow", "")), "run_dir": str(output_dir.resolve()),
        "started_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "scene_label": _scene_label(cfg.get("scene")),
        **{f"choice_{group}": value for group, value in context.choices.items()},
    })

    def checkpoint(fit: Any, law: Any) -> None:
        # The fit is written before anything that runs after it (docs/artifacts.md); a
        # failure later keeps it in the failed result too.
        record.fit, record.law = fit, law
        record.status = artifacts.STATUS_CHECKPOINT
        record.warnings = list(context.warnings)
        record.timings = {**context.timings, "total_s": time.perf_counter() - started}
        try:
            artifacts.write_result(result_path, record)
        finally:  # until the run ends, what is recorded on failure is a failure
            record.status = artifacts.STATUS_FAILED
        log.info("fit written to %s", result_path)

    context.on_checkpoint = checkpoint

    def hard_stop(message: str) -> None:  # a plugin law defeated its time limit (lifetime)
        record.status, record.error, record.error_type = (
            artifacts.STATUS_FAILED, message, lifetime.LawTimeLimit.__name__)
        try:
            artifacts.write_result(result_path, record)
        except artifacts.ResultWriteError as write_error:
            _record_unwritable(output_dir, record, write_error)

    try:
        container = schema.job_container(cfg)
        record.config_yaml = schema.job_yaml(container)
        # Validated once (by the callback before a single run, else here); the workflow
        # reads the typed sections from its context.
        context.config = checked_before(container) or validate(cfg)
        level, plots = context.config.output.level, list(context.config.output.plots)
        # Every object the run builds is built once before any work (loading, solving), so a
        # bad value fails now, recorded, instead of after minutes of work.
        check_config(cfg, context.config)
        record.output_level = level
        with lifetime.on_hard_stop(hard_stop):
            outcome = run_workflow(cfg, context)
        record.scenes, record.law, record.fit = outcome.scenes, outcome.law, outcome.fit
        files = dict(outcome.files)
        if outcome.report is not None:
            _add_uncertainty_report(files, outcome.report, context)
        for file_name, text in files.items():
            artifacts.files.write_bytes_atomically(output_dir / file_name, text.encode())
        dpi = context.config.output.dpi
        if plots or outcome.figures:
            start = time.perf_counter()
            for figure in outcome.figures:
                _draw_run_figure(figure, output_dir, dpi, context)
            record.plots = _write_plots(outcome.scenes, plots, output_dir, dpi, context)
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
            artifacts.write_result(result_path, record)
        except artifacts.ResultWriteError as write_error:  # the original error is reported
            _record_unwritable(output_dir, record, write_error)
        if interrupted:
            raise RunInterrupted(f"orientflow: {record.error}") from None
        if isinstance(error, USER_ERRORS):
            raise RunFailed(f"orientflow: {record.error}") from None
        raise
    for message in context.warnings:
        log.warning(message)
    record.warnings = context.warnings
    record.timings = {**context.timings, "total_s": time.perf_counter() - started}
    try:
        path = artifacts.write_result(result_path, record)
    except artifacts.ResultWriteError as write_error:
        record.status, record.error = artifacts.STATUS_FAILED, str(write_error)
        record.error_type = type(write_error).__name__
        _record_unwritable(output_dir, record, write_error)
        raise RunFailed(f"orientflow: {write_error}") from None
    log.info("wrote %s", path)
    return path, record


def _record_unwritable(output_dir: Path, record: RunRecord,
                       write_error: artifacts.ResultWriteError) -> None:
    """``result.h5`` cannot be written: log why and leave the minimal failure record
    (:func:`orientflow.artifacts.write_failure_record`) where it can go."""
    log.error("%s", write_error)
    where = artifacts.write_failure_record(output_dir, {
        "error": record.error, "error_type": record.error_type,
        "write_error": str(write_error), "path": str(write_error.path),
        "errno": write_error.errno, "has_fit": record.fit is not None})
    log.error("failure recorded in %s", where)


def _choices(choices: Mapping[str, Any]) -> dict[str, str]:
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

    overrides = plain_experiment(overrides)
    check_override_keys(overrides)
    with compose_cache.cached_composition(), initialize_config_module(
            config_module="orientflow.conf", version_base="1.3"):
        cfg = compose("config", overrides=list(overrides), return_hydra_config=True)
    choices = _choices(cfg.hydra.runtime.choices)
    with open_dict(cfg):
        del cfg["hydra"]
    # Checked once: run() of this config takes the sections from here (checked_before).
    # validate first: it turns a bad interpolation into one sentence, job_container raises.
    checked = validate(cfg)
    OutputDirectoryCheck.checked = (schema.job_container(cfg), checked)
    return cfg, choices


def _watch_if_worker() -> None:
    """In a worker process of the ``orientflow`` command (a job of a joblib or submitit
    sweep, which runs in a process the launcher started), end when the launcher is gone:
    a killed sweep leaves no job running and writing results."""
    main_pid = os.environ.get(lifetime.MAIN_PID_VARIABLE)
    if main_pid and main_pid.isdigit() and main_pid != str(os.getpid()):
        lifetime.watch_main(int(main_pid))


@hydra.main(version_base="1.3", config_path="pkg://orientflow.conf", config_name="config")
def _hydra_app(cfg: DictConfig) -> float:
    _watch_if_worker()
    hydra_cfg = HydraConfig.get()
    try:
        record = _run(cfg, hydra_cfg.runtime.output_dir, _choices(hydra_cfg.runtime.choices))[1]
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
    # The return value is what Hydra's sweepers (e.g. Optuna) minimise: the mean Err (of
    # the record written; result.h5 stores these floats as they are).
    values = [scene.scores.err for scene in record.scenes if scene.scores is not None]
    return float(np.mean(values)) if values else math.nan


@contextlib.contextmanager
def _run_mode_without_composing() -> Iterator[None]:
    """Within: Hydra reads the run mode without composing the whole config for it.

    Hydra 1.3 composes the config twice for a run: once only to read ``hydra.mode``
    (``Hydra.get_mode``), once to run; the first costs a run about 0.3 s of CPU
    (docs/speed.md).  When no config Hydra can see and no override sets ``hydra.mode``
    (:func:`orientflow.experiment.overrides.sets_no_run_mode`), the answer is None, as that
    compose would return, and Hydra takes the mode from the command line (``-m`` or not).
    """
    from hydra._internal.hydra import Hydra

    composing = Hydra.get_mode

    def get_mode(self: Hydra, config_name: str | None, overrides: list[str]) -> Any:
        search_path = [e.path for e in self.config_loader.get_search_path().get_path()]
        if sets_no_run_mode(search_path, overrides):
            return None
        return composing(self, config_name, overrides)

    Hydra.get_mode = get_mode  # type: ignore[method-assign]
    try:
        yield
    finally:
        Hydra.get_mode = composing  # type: ignore[method-assign]


def _validate_printed_config(arguments: list[str]) -> None:
    """After ``--cfg``/``-c`` printed the config: check it as a run would (ranges, choices),
    so that ``--cfg job`` does not pass a config a run would refuse."""
    overrides = [a for a in arguments if "=" in a and not a.startswith("-")]
    compose_config(overrides)


@lifetime.command("orientflow")
def main() -> None:
    """Console entry point ``orientflow`` (and ``python -m orientflow``)."""
    arguments = sys.argv[1:] = plain_experiment(sys.argv[1:])
    # A log file that cannot be written (disk full) must not print a traceback per message;
    # the console handler still shows every message.
    logging.raiseExceptions = False
    # Workers of a sweep (hydra/launcher=joblib, submitit's local jobs) inherit this and
    # watch their parent (_watch_if_worker).
    os.environ[lifetime.MAIN_PID_VARIABLE] = str(os.getpid())
    try:
        check_override_keys(arguments)
    except ConfigError as error:
        print(f"orientflow: {error}", file=sys.stderr)
        raise SystemExit(1) from None
    try:
        printing = any(a in ("--cfg", "-c") or a.startswith("--cfg=") for a in arguments)
        if printing and "--resolve" in arguments:
            # Hydra would resolve while printing, and an unresolvable value is its traceback.
            _validate_printed_config(arguments)
        with _run_mode_without_composing(), compose_cache.cached_composition():
            _hydra_app()
        if printing:
            _validate_printed_config(arguments)
    except ConfigError as error:
        print(f"orientflow: {error}", file=sys.stderr)
        raise SystemExit(1) from None


def command() -> None:
    """The ``orientflow`` console script and ``python -m orientflow``: :func:`main`, then
    the process ends without the interpreter's teardown (a run's last 0.09 s of CPU)."""
    main()
    lifetime.exit_without_teardown(0)


if __name__ == "__main__":
    command()
