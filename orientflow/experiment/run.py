"""Running a workflow: what it may use (:class:`RunContext`), what it returns
(:class:`RunOutcome`: records and data, never files), and the steps workflows share.

A workflow is a module of :mod:`orientflow.experiment.workflows` with a function
``run(cfg, context) -> RunOutcome``; the config's ``workflow`` key names the module
(:func:`run_workflow`).  A workflow computes; the app (:mod:`orientflow.app`) writes what it
returns: ``result.h5``, the text files of :attr:`RunOutcome.files` and the figures of
:attr:`RunOutcome.figures`.
"""

from __future__ import annotations

import importlib
import logging
import pkgutil
import re
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from omegaconf import DictConfig

from orientflow.errors import ConfigError, FitInterrupted, OrientflowError, reason
from orientflow.experiment.build import build_optimizer, fit_options
from orientflow.experiment.config import RunConfig
from orientflow.laws.base import Law, eq320_excess
from orientflow.laws.inputs import FlowRow
from orientflow.scenes.scene import Scene
from orientflow.schemes.march import solve
from orientflow.schemes.numpy_march import solve_kinematics
from orientflow.schemes.options import solve_arguments
from orientflow.scores import Scores, score
from orientflow.solution import Solution

if TYPE_CHECKING:
    # The fitting layer is imported where a fit runs (fit_law, check_fit): with its
    # optimizers it brings scipy.optimize, about 0.2 s of CPU that a run without a fit need
    # not pay (docs/speed.md).
    from orientflow.experiment.requests import ConvergenceFigure, RunFigure, UncertaintyReport
    from orientflow.fitting.results import FitResult

log = logging.getLogger("orientflow")

WORKFLOW_PACKAGE = "orientflow.experiment.workflows"


@dataclass
class SceneRecord:
    """What one scene of a run produced.

    Attributes:
        scene: the scene solved.
        solution: its solution, or None if the run failed before solving it.
        scores: its scores, or None without a measurement.
        timings: seconds spent per stage for this scene, e.g. ``{"solve_s": 0.11}``.
        law_range: ``lam``/``psi`` minimum and maximum over the valid nodes, and whether
            they break thesis eq. 3.20 (:func:`law_range`).
    """

    scene: Scene
    solution: Solution | None = None
    scores: Scores | None = None
    timings: dict[str, float] = field(default_factory=dict)
    law_range: dict[str, float | bool] = field(default_factory=dict)


@dataclass
class RunContext:
    """What a workflow may use besides the config.

    Attributes:
        output_dir: the run directory (the app writes there; a workflow does not).
        choices: the config-group options chosen, e.g. ``{"law": "nadler", ...}``.
        timings: run-level seconds; workflows add ``load_s``, ``fit_s``, ``solve_s``.
        warnings: messages recorded in the result and logged.
        config: the run's checked config sections (the app validates them once); a
            workflow reads ``inlet``, ``score``, ``fit`` and ``checks`` from here.
        on_checkpoint: what :meth:`checkpoint` calls, ``(fit, law) -> None``; the app sets it
            to write ``result.h5`` with the fit (status ``checkpoint``), atomically.  None
            (a workflow run outside the app): nothing is written.
    """

    output_dir: Path
    choices: dict[str, str] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    config: RunConfig = field(default_factory=RunConfig)
    on_checkpoint: Callable[[FitResult, Law], None] | None = None

    def checkpoint(self, fit_result: FitResult) -> None:
        """Save ``fit_result`` (best law, history of every round) now, before anything that
        runs after the fit: a workflow calls this right after its fit, so that a failure or
        a kill later never loses the fit."""
        if self.on_checkpoint is not None:
            self.on_checkpoint(fit_result, fit_result.best_law)


@dataclass
class RunOutcome:
    """What a workflow returns.

    Attributes:
        scenes: the scenes with their solutions and scores.
        law: the law solved with (the fitted one after a fit).
        fit: the fit result, if the workflow fitted.
        files: text files for the run directory, ``{file name: content}``.
        report: the fit's uncertainty report, formatted and written by the app.
        figures: run-level figures for the app to draw (the per-scene ones are chosen by
            ``output.plots``).
    """

    scenes: list[SceneRecord]
    law: Law
    fit: FitResult | None = None
    files: dict[str, str] = field(default_factory=dict)
    report: UncertaintyReport | None = None
    figures: list[RunFigure] = field(default_factory=list)


class WorkflowModule(Protocol):
    """What a module of :mod:`orientflow.experiment.workflows` provides."""

    def run(self, cfg: DictConfig, context: RunContext) -> RunOutcome: ...


def workflow_names() -> list[str]:
    """The workflows there are: the modules of :mod:`orientflow.experiment.workflows`."""
    package = importlib.import_module(WORKFLOW_PACKAGE)
    return sorted(module.name for module in pkgutil.iter_modules(package.__path__)
                  if not module.name.startswith("_"))


def run_workflow(cfg: DictConfig, context: RunContext) -> RunOutcome:
    """Run the workflow ``cfg.workflow`` names (default ``solve_and_score``): the function
    ``run`` of the module ``orientflow.experiment.workflows.<name>``.

    Raises:
        ConfigError: no such module.
    """
    name = str(cfg.get("workflow", "solve_and_score"))
    module_name = f"{WORKFLOW_PACKAGE}.{name}"
    module: WorkflowModule | None = None
    if re.fullmatch(r"[a-z][a-z0-9_]*", name):
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as error:
            if error.name != module_name:
                raise
    if module is None:
        raise ConfigError(f"workflow {name!r} is unknown: {WORKFLOW_PACKAGE} has no module of "
                          f"that name; choose one of {workflow_names()}")
    return module.run(cfg, context)


def synthetic_label(scenes: list[Scene]) -> str:
    """`` (SYNTHETIC scenes)`` when every scene says so in its provenance, else ``""``."""
    synthetic = bool(scenes) and all(scene.provenance.get("synthetic") for scene in scenes)
    return " (SYNTHETIC scenes)" if synthetic else ""


def convergence_figure(fit_result: FitResult, scenes: list[Scene]) -> ConvergenceFigure:
    """The convergence figure of a fit to ``scenes``."""
    # The requests are loaded with a fit (their dataclasses cost 4 ms of CPU, requests.py).
    from orientflow.experiment.requests import ConvergenceFigure

    return ConvergenceFigure(fit_result, f"Fit of {fit_result.best_law.name}"
                             + synthetic_label(scenes)
                             + f"\n{', '.join(fit_result.scene_names)}")


def law_range(law: Law, scene: Scene, solution: Solution,
              options: dict[str, Any] | None = None) -> dict[str, float | bool]:
    """``lam``/``psi`` extremes over the valid nodes and whether they break thesis eq. 3.20
    (:func:`orientflow.laws.base.eq320_excess`: ``0 < lam sign(r_g) < 1``, ``psi > 0``),
    which the thesis's own fit violates.  ``options``: the solve's options (for a law that
    reads the kinematics, computed as the solve computed them)."""
    A = solution.A[solution.valid]
    if A.shape[0] == 0:
        return {}
    flow = None
    if law.depends_on_flow:
        kinematics = solve_kinematics(scene, solve_arguments(options)[1])
        flow = FlowRow.from_gradient(kinematics.L[solution.valid])
    lam, psi = (np.broadcast_to(v, A.shape[:1]) for v in law(scene.r_g, A, flow))
    out: dict[str, float | bool] = {
        "lam_min": float(lam.min()), "lam_max": float(lam.max()),
        "psi_min": float(psi.min()), "psi_max": float(psi.max())}
    out["expectation_violated"] = bool((eq320_excess(lam, psi, scene.r_g) > 0).any())
    return out


def with_kinematics(scenes: list[Scene], options: dict[str, Any]) -> list[dict[str, Any]]:
    """Each scene's solve options: ``options`` with the scene's kinematics (``kinematics``,
    as a solve with ``options`` makes them: exact, or by its gradient estimator), computed
    once per run, here.  The inlet estimate, the fit (which cuts them to the rows it solves,
    :func:`orientflow.fitting.window.fitting_scene`), the final solve and the law-range
    check of a scene all take these, so none computes the kinematics again.  A scene's
    inlet may change in the run (:func:`orientflow.fitting.inlet.prepare_inlets`); its
    velocity, and so its kinematics, do not."""
    typed = solve_arguments(options)[1]
    return [{**options, "kinematics": solve_kinematics(scene, typed)} for scene in scenes]


def each_scene(options: Mapping[str, Any] | Sequence[Mapping[str, Any]], n_scenes: int
               ) -> list[dict[str, Any]]:
    """One dict of solve options per scene: ``options`` itself a list of them
    (:func:`with_kinematics`), or one dict shared by all."""
    if isinstance(options, Mapping):
        return [dict(options)] * n_scenes
    if len(options) != n_scenes:
        raise ValueError(f"{len(options)} solve options for {n_scenes} scenes")
    return [dict(o) for o in options]


def solve_scenes(scenes: list[Scene], law: Law,
                 options: Mapping[str, Any] | Sequence[Mapping[str, Any]],
                 context: RunContext) -> list[SceneRecord]:
    """Solve and score every scene with ``law`` and its solve options (``options``: one per
    scene, or one for all); per-scene timings in each record."""
    records = []
    for scene, scene_options in zip(scenes, each_scene(options, len(scenes)), strict=True):
        start = time.perf_counter()
        solution = solve(scene, law, **scene_options)
        solved = time.perf_counter()
        scores = score(solution, scene, context.config.score.representation)
        record = SceneRecord(scene=scene, solution=solution, scores=scores, timings={
            "solve_s": solved - start, "score_s": time.perf_counter() - solved,
            "march_s": solution.diagnostics.wall_time_s})
        record.law_range = law_range(law, scene, solution, scene_options)
        diagnostics = solution.diagnostics
        # Masked nodes that only follow a stagnant node (the walls and dead zones of a
        # measured field) are expected: logged, and warned about only when they take more
        # than a fiftieth of the window out of the scores (the packaged scenes lose at most
        # 31 of 3286 nodes, which moves E_A by at most 0.1 point).
        window = scene.window_mask()
        in_window = int((~solution.valid & ~solution.stagnant & window).sum())
        masked = diagnostics.masked_summary(in_window)
        if masked and (in_window > 0.02 * window.sum() or diagnostics.had_failures):
            context.warnings.append(f"{scene.name}: {masked}")
        elif masked:
            log.info("%s: %s", scene.name, masked)
        if record.law_range.get("expectation_violated"):
            context.warnings.append(
                f"{scene.name}: the law gives lam in [{record.law_range['lam_min']:.3g}, "
                f"{record.law_range['lam_max']:.3g}], psi in [{record.law_range['psi_min']:.3g}"
                f", {record.law_range['psi_max']:.3g}], outside 0 < lam sign(r_g) < 1, "
                "psi > 0 (eq. 3.20)")
        summary = (f"err {scores.err:.4g}, E_A {100 * scores.e_a:.2f} % ({scores.representation}"
                   f" form) over {scores.n_nodes} nodes" if scores is not None
                   else "no measurement, not scored")
        summary += (f"; {diagnostics.non_realisable_nodes} non-realisable and "
                    f"{diagnostics.n_masked} masked node(s)")
        log.info("%s: solved in %.2f s (%s), %s", scene.name, record.timings["solve_s"],
                 diagnostics.scheme, summary)
        records.append(record)
    return records


def fit_law(cfg: DictConfig, scenes: list[Scene], law: Law,
            options: Mapping[str, Any] | Sequence[Mapping[str, Any]],
            config: RunConfig) -> FitResult:
    """Fit ``law`` jointly to ``scenes`` with the optimizer of ``cfg.optimizer``
    (:func:`orientflow.fitting.driver.fit` with the ``fit`` section of ``config``).
    ``options``: the solve options, one per scene (with their kinematics,
    :func:`with_kinematics`) or one for all."""
    if not any(s.measurement is not None for s in scenes):
        raise ConfigError("optimizer is set but no scene of the run has a measurement to "
                          "fit against")
    if not law.parameters:
        raise ConfigError(f"law {law.name} has no free parameters to fit; choose another law "
                          "or optimizer=none")
    # Imported on use: the fit driver costs about 0.08 s of CPU on top of the app's import
    # (tests/test_lazy_imports.py keeps it out of a run without a fit).
    from orientflow.fitting.driver import fit

    optimizer = build_optimizer(cfg.optimizer)
    log.info("fitting %s to %s with %s", law.name, [s.name for s in scenes],
             type(optimizer).__name__)
    per_scene = each_scene(options, len(scenes))
    shared = {key: value for key, value in per_scene[0].items() if key != "kinematics"}
    kinematics = [o["kinematics"] for o in per_scene if o.get("kinematics") is not None]
    return fit(scenes, law, optimizer, solve_options=shared,
               kinematics=kinematics if len(kinematics) == len(scenes) else None,
               **fit_options(config))


def run_checks(cfg: DictConfig, fit_result: FitResult, scenes: list[Scene],
               solve_options: dict[str, Any], context: RunContext
               ) -> tuple[UncertaintyReport | None, list[RunFigure]]:
    """:func:`check_fit`, whose failure costs the run only its checks: any error but a
    config error (``checks.profile`` naming a parameter the fit did not free) becomes a
    warning in ``result.h5`` and the log (with its traceback), and the run goes on with its
    fit.  Ctrl-C still stops the run."""
    try:
        return check_fit(cfg, fit_result, scenes, solve_options, context)
    except (ConfigError, FitInterrupted):
        raise
    except Exception as error:  # the fit is kept whatever the checks do
        if isinstance(error, OrientflowError):  # its message is the whole story
            log.warning("the checks after the fit failed: %s", error)
        else:
            log.exception("the checks after the fit failed")
        context.warnings.append(f"the uncertainty and checks after the fit failed "
                                f"({reason(error)}); the fit is kept, without them")
        return None, []


def check_fit(cfg: DictConfig, fit_result: FitResult, scenes: list[Scene],
              solve_options: dict[str, Any], context: RunContext
              ) -> tuple[UncertaintyReport | None, list[RunFigure]]:
    """What a run does after a fit: log the local uncertainty and its warnings (which go
    into ``result.h5``), run the global checks ``cfg.checks`` asks for (profiles of
    ``checks.profile``, a bootstrap of ``checks.bootstrap`` replicates; stored on
    ``fit_result``) through the executor ``checks.executor``.

    Returns:
        ``(report, figures)``: the request for the fit's ``uncertainty.md`` (None without a
        local uncertainty; the app formats it) and, unless ``checks.figures`` is false, the
        figures of the checks run.

    Raises:
        ConfigError: ``checks.profile`` names a parameter the fit did not free.
    """
    # Imported on use, out of a run without checks (tests/test_lazy_imports.py): the requests
    # cost 4 ms of CPU, the executors (multiprocessing, concurrent.futures) 13 ms,
    from orientflow.experiment.requests import BootstrapFigure, ProfilesFigure, UncertaintyReport
    from orientflow.fitting.executors import make_executor

    # and the uncertainty modules about 0.09 s on top of the app's import.
    from orientflow.fitting.uncertainty import parametric_bootstrap, profile

    u = fit_result.uncertainty
    if u is not None:
        log.info("%s", u.summary())
        context.warnings.extend(u.warnings())
    checks, fit_config = context.config.checks, context.config.fit
    profiled, replicates = list(checks.profile), checks.bootstrap
    figures: list[RunFigure] = []
    label = (f"{fit_result.best_law.name} on {', '.join(fit_result.scene_names)}"
             + synthetic_label(scenes))
    if profiled or replicates:
        unknown = [name for name in profiled if name not in fit_result.free_parameters]
        if unknown:
            raise ConfigError(f"checks.profile names {unknown}, which are not free "
                              f"parameters of the fit ({fit_result.free_parameters})")
        optimizer_cfg = cfg.optimizer.copy()
        if checks.budget is not None:
            optimizer_cfg.budget = checks.budget
        optimizer = build_optimizer(optimizer_cfg)
        refit_options = {"solve_options": solve_options, "bounds": fit_config.bounds,
                         "constraint_weight": fit_config.constraint_weight,
                         "failure_penalty": fit_config.failure_penalty}
        start = time.perf_counter()
        with make_executor(checks.executor, checks.num_workers, checks.address) as executor:
            log.info("global checks on %s", executor.describe())
            if profiled:
                profiles = [profile(fit_result, scenes, name, optimizer=optimizer,
                                    points=checks.profile_points,
                                    width=checks.profile_width,
                                    executor=executor, fit_options=refit_options)
                            for name in profiled]
                fit_result.profiles = profiles
                context.warnings.extend(w for p in profiles for w in p.warnings())
                if checks.figures:
                    figures.append(ProfilesFigure(profiles, label))
            if replicates:
                boot = parametric_bootstrap(
                    fit_result, scenes, optimizer=optimizer, n_replicates=replicates,
                    seed=checks.seed, executor=executor, fit_options=refit_options,
                    standard_errors=checks.bootstrap_standard_errors)
                fit_result.bootstrap = boot
                if checks.figures:
                    figures.append(BootstrapFigure(boot, u, label))
        context.timings["checks_s"] = time.perf_counter() - start
    report = UncertaintyReport(fit_result, label, replicates) if u is not None else None
    return report, figures
