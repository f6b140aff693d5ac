"""Fit a law's parameters to one or several measured scenes.

:func:`fit` minimises Err (thesis 3.3, the thesis's objective) or E_A (eq. 4.5), averaged or
summed over scenes, with any :class:`~orientflow.optimisers.Optimizer`.  Everything that does
not depend on the parameters is prepared once per scene: the cut to the rows that can reach
the analysis window (:func:`fitting_scene`), the kinematics (cached on the scene), the
scored-node count and the failure penalty.  An evaluation that fails on a scene
(solver failure, non-finite score, non-realisable A, a law that rejects the parameters) gets
a finite penalty for that scene, is counted, logged and recorded in the history, and never
stops the fit.  ``num_workers > 1`` solves the (candidate, scene) pairs of a batch in parallel
processes; results are collected in order, so histories do not depend on the worker count.

:func:`thesis_comparison` is the thesis's Chapter 4 as one call: score Nadler, fit linear-zeta
jointly on the four cases, score the fitted law per case, and tabulate like Tables 4.1-4.3;
:func:`thesis_workflow` is the same as the app's ``thesis`` workflow.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import signal
import threading
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from orientflow.errors import ConfigError, FitInterrupted
from orientflow.gradients import DEFAULT_GRADIENT
from orientflow.laws import FlowRow, Law
from orientflow.optimisers import OPTIMIZERS, Optimizer
from orientflow.scenes.scene import Scene
from orientflow.schemes.march import SolverError, solve
from orientflow.solution import Diagnostics, Solution

log = logging.getLogger(__name__)

OBJECTIVES = ("err", "e_a")
REDUCTIONS = ("mean", "sum")
CONSTRAINTS = ("none", "penalty", "hard")

# Per-scene evaluation status, stored in the history ("status" holds the first non-zero one).
OK, SOLVER_FAILED, NON_FINITE, NON_REALISABLE, CONSTRAINT_VIOLATED, LAW_REJECTED = range(6)
STATUS_NAMES = {OK: "ok", SOLVER_FAILED: "solver failed", NON_FINITE: "non-finite score",
                NON_REALISABLE: "non-realisable A", CONSTRAINT_VIOLATED: "eq. 3.20 violated",
                LAW_REJECTED: "law rejected the parameters"}

# Largest possible value per scored node: Err adds |d_theta|/(2 pi) <= 1/4 (axial wrap) and
# |d_zeta| <= 1; E_A of realisable 2D trace-1 tensors is <= sqrt(2) / (1/sqrt(2)) = 2.
WORST_PER_NODE = {"err": 1.25, "e_a": 2.0}

# Realisable tensors covering zeta in [0, 1] (uniaxial prolate and oblate, planar biaxial)
# on which a law is checked against eq. 3.20.
_t = np.linspace(0.0, 1.0, 21)
_prolate = [np.diag([1 / 3 + 2 * t / 3, 1 / 3 - t / 3, 1 / 3 - t / 3]) for t in _t]
_oblate = [np.diag([1 / 3 - t / 3, 1 / 3 + t / 6, 1 / 3 + t / 6]) for t in _t]
_planar = [np.diag([0.5 + t / 2, 0.5 - t / 2, 0.0]) for t in _t]
EQ320_SAMPLES = np.array(_prolate + _oblate + _planar)
del _t, _prolate, _oblate, _planar
# Kinematic samples for a law that reads them: |D'| and |W| each in {0, 0.1, 1, 10, 100} 1/s.
_rates = np.array([0.0, 0.1, 1.0, 10.0, 100.0])
_strain, _spin = (a.ravel() for a in np.meshgrid(_rates, _rates))
_total = _strain + _spin
EQ320_FLOW = FlowRow(_strain, _spin, np.where(_total > 0, (_strain - _spin) / np.where(
    _total > 0, _total, 1.0), 0.0))
EQ320_FLOW_SIZE = _strain.size
del _rates, _strain, _spin, _total


def eq320_violation(law: Law, r_g_values: Sequence[float]) -> float:
    """How far ``law`` is from thesis eq. 3.20 on the given shape ratios.

    Eq. 3.20: ``0 < lam < 1`` for r_g > 0, ``-1 < lam < 0`` for r_g < 0, ``psi > 0``.  The law
    is evaluated on realisable tensors covering zeta in [0, 1]; the result is the largest
    excess beyond those limits (0 when the law satisfies them everywhere), in units of lam
    and psi.
    """
    worst = 0.0
    # A law of the kinematics is checked on every pair of orientation and flow samples.
    samples, flow = ((EQ320_SAMPLES[:, None], EQ320_FLOW) if law.depends_on_flow
                     else (EQ320_SAMPLES, None))
    shape = samples.shape[:-2] if flow is None else (len(EQ320_SAMPLES), EQ320_FLOW_SIZE)
    for r_g in r_g_values:
        lam, psi = law(float(r_g), samples, flow)
        lam = np.broadcast_to(np.asarray(lam, dtype=float), shape)
        psi = np.broadcast_to(np.asarray(psi, dtype=float), shape)
        signed = lam * np.sign(r_g) if r_g != 0 else np.abs(lam)
        excess = np.maximum(signed - 1.0, 0.0) + np.maximum(-psi, 0.0)
        if r_g != 0:
            excess += np.maximum(-signed, 0.0)
        worst = max(worst, float(np.nan_to_num(excess, nan=np.inf).max()))
    return worst


@dataclass
class FitResult:
    """The outcome of :func:`fit`.

    Attributes:
        best_law: the law at the best evaluated parameters.
        best_value: its objective.
        history: one row per evaluation, in evaluation order: ``"parameters"``
            ``(n_eval, n_par)`` (all of the law's parameters, ``parameter_names`` order),
            ``"objective"`` ``(n_eval,)`` (penalties included), ``"per_scene"``
            ``(n_eval, n_scenes)`` the objective per scene (NaN where that scene failed),
            ``"scene_status"`` ``(n_eval, n_scenes)``, ``"status"`` ``(n_eval,)`` int (0 ok,
            else the first failing scene's code, see ``STATUS_NAMES``), ``"time_s"``
            ``(n_eval,)`` solve + score time summed over scenes (s), ``"best_objective"``
            ``(n_eval,)`` running minimum, ``"constraint_violation"`` ``(n_eval,)``.
        parameter_names: the law's parameter names.
        free_parameters: the names that were fitted (the others were held).
        n_evaluations, n_failures: evaluations made and how many had a non-zero status.
        wall_time_s: fit wall time, s.
        optimizer_name, optimizer_options: what minimised.
        objective, reduce, constraints: the objective's definition.
        scene_names: the scenes fitted, ``per_scene`` column order.
        start_value: objective at the start point.
        stop_reason: why the optimiser stopped.
        failures: log lines of failed evaluations (the first 100).
        status_names: meaning of the status codes in the history.
    """

    best_law: Law
    best_value: float
    history: dict[str, np.ndarray]
    parameter_names: list[str]
    free_parameters: list[str]
    n_evaluations: int
    n_failures: int
    wall_time_s: float
    optimizer_name: str
    optimizer_options: dict[str, Any] = field(default_factory=dict)
    objective: str = "err"
    reduce: str = "mean"
    constraints: str = "none"
    scene_names: list[str] = field(default_factory=list)
    start_value: float = float("nan")
    stop_reason: str = ""
    failures: list[str] = field(default_factory=list)
    status_names: dict[int, str] = field(default_factory=lambda: dict(STATUS_NAMES))
    uncertainty: Any = None  # orientflow.uncertainty.LocalUncertainty, or None
    checks: dict[str, Any] = field(default_factory=dict)  # "profiles", "bootstrap"

    @property
    def best_parameters(self) -> dict[str, float]:
        return dict(self.best_law.values)

    def scalars(self) -> dict[str, float | int | str]:
        """Flat summary for the run's scalars: ``fit_<name>`` for every fitted parameter."""
        out: dict[str, float | int | str] = {
            "fit_best_value": self.best_value, "fit_start_value": self.start_value,
            "fit_n_evaluations": self.n_evaluations, "fit_n_failures": self.n_failures,
            "fit_wall_time_s": self.wall_time_s, "fit_optimizer": self.optimizer_name,
            "fit_objective": f"{self.reduce} {self.objective}", "fit_stop_reason":
            self.stop_reason,
        }
        out.update({f"fit_{name}": value for name, value in self.best_law.values.items()})
        return out


# -- evaluating one (law, scene) pair; module level so worker processes can run it ----------
@dataclass
class _SceneTask:
    scenes: list[Scene]
    solve_options: list[dict[str, Any]]
    objective: str
    representation: str = "T"
    # "profile": every evaluation re-estimates each lifted scene's inlet fraction for the
    # candidate law (orientflow.inlet), so f is fitted jointly with the law.
    inlet_fraction: str = "fixed"


_WORKER_TASK: _SceneTask | None = None
# How often a worker checks that the process that started it is still alive, s.
PARENT_POLL_S = 0.2


def _exit_when_orphaned(parent_pid: int) -> None:
    """Runs in a worker's daemon thread: end the worker as soon as its parent is gone.

    A parent killed with SIGKILL cannot stop its workers, and they would otherwise wait for
    work forever; the kernel re-parents an orphan, so ``getppid()`` changes.
    """
    while os.getppid() == parent_pid:
        time.sleep(PARENT_POLL_S)
    os._exit(1)


def _init_worker(task: _SceneTask, parent_pid: int | None = None) -> None:
    global _WORKER_TASK
    _WORKER_TASK = task
    # Ctrl-C reaches the whole process group; the parent alone handles it (it stops the fit
    # and ends the workers), so workers print no traceback of their own.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if parent_pid is not None:
        threading.Thread(target=_exit_when_orphaned, args=(parent_pid,), daemon=True,
                         name="orientflow-parent-watch").start()


def _influencing_rows(scene: Scene) -> int:
    """Rows ``0 .. r1 - 1`` can change the scores: the window's rows and all above it (the
    march goes downward, so nothing below the window reaches it)."""
    return scene.window[1] if scene.window is not None else scene.shape[0]


def fitting_scene(scene: Scene, solve_options: dict[str, Any]) -> tuple[Scene,
                                                                        dict[str, Any]]:
    """The part of ``scene`` a fit needs, and the solve options that solve it identically.

    The rows below the analysis window cannot reach it, so they are cut off once, here.  So
    that the kept rows solve exactly as in the full scene, the cut scene carries the full
    scene's kinematics (velocity gradient, smoothed velocity and noise level, as the gradient
    estimator of ``solve_options`` makes them from all rows, or exact; see
    :meth:`~orientflow.scenes.scene.Scene.top_rows`), and ``v_min`` is rescaled to the full
    scene's largest velocity.
    """
    rows = _influencing_rows(scene)
    if rows >= scene.shape[0]:
        return scene, dict(solve_options)
    exact = bool(solve_options.get("exact_gradient", False))
    gradient = solve_options.get("gradient", DEFAULT_GRADIENT)
    cut = scene.top_rows(rows, exact=exact, gradient=gradient)
    whole = scene.kinematics(exact=exact, gradient=gradient)
    options = dict(solve_options)
    options["v_min"] = (float(solve_options.get("v_min", 1e-3))
                        * float(np.max(scene.v if whole.v is None else whole.v))
                        / float(np.max(cut.kinematics(exact=exact, gradient=gradient).v
                                       if whole.v is not None else cut.v)))
    return cut, options


def _evaluate_scene(task: _SceneTask, law: Law, index: int
                    ) -> tuple[float, int, str, float, float]:
    """``(value, status, message, severity, seconds)`` of ``law`` on scene ``index``.

    ``severity`` in [0, 1] grades a failure (the share of non-realisable nodes; 1 for a
    failed march or a non-finite score) so that the penalty leads an optimiser out of a
    failing region.  Never raises for a failure of the model; a programming error still
    raises.
    """
    scene = task.scenes[index]
    start = time.perf_counter()
    if task.inlet_fraction == "profile":
        from orientflow.inlet import estimate_fraction, has_lifted_inlet, relift

        if has_lifted_inlet(scene):
            estimate = estimate_fraction(scene, law, task.solve_options[index],
                                         objective=task.objective,
                                         representation=task.representation)
            scene = relift(scene, estimate.fraction)
    try:
        with np.errstate(all="ignore"):
            solution = solve(scene, law, **task.solve_options[index])
    except (SolverError, FloatingPointError, np.linalg.LinAlgError) as error:
        solution = error
    return _outcome(task, index, solution, time.perf_counter() - start)


def _outcome(task: _SceneTask, index: int, solution: Solution | Exception, seconds: float
             ) -> tuple[float, int, str, float, float]:
    """The :func:`_evaluate_scene` tuple of a solve's result (or the error that stopped it)
    that took ``seconds``; scores it."""
    from orientflow.scores import score

    scene = task.scenes[index]
    if isinstance(solution, Exception):
        return np.nan, SOLVER_FAILED, str(solution), 1.0, seconds
    realisability = solution.diagnostics.realisability
    if not realisability.ok:
        return (np.nan, NON_REALISABLE, str(realisability),
                realisability.n_failing / max(realisability.n_nodes, 1), seconds)
    start = time.perf_counter()
    with np.errstate(all="ignore"):
        value = getattr(score(solution, scene, task.representation), task.objective)
    seconds += time.perf_counter() - start
    if not np.isfinite(value):
        return np.nan, NON_FINITE, f"{task.objective} = {value}", 1.0, seconds
    return float(value), OK, "", 0.0, seconds


def _evaluate_tasks(task: _SceneTask, pairs: list[tuple[Law, int]]
                    ) -> list[tuple[float, int, str, float, float]]:
    """:func:`_evaluate_scene` of every ``(law, scene index)`` pair, the solves marched
    together by :func:`~orientflow.schemes.batch.solve_batch` (bit-identical to separate
    solves; it batches what its scheme and grids allow and solves the rest one by one), with
    the compiled kernels where the scheme has them: a fit's many solves repay loading them."""
    from orientflow.schemes.batch import solve_batch

    if not pairs:
        return []
    if task.inlet_fraction == "profile":
        # Each candidate law re-lifts its scenes' inlets first: nothing to march together.
        return [_evaluate_scene(task, law, index) for law, index in pairs]
    start = time.perf_counter()
    try:
        with np.errstate(all="ignore"):
            solutions = solve_batch([(task.scenes[index], law, task.solve_options[index])
                                     for law, index in pairs], compiled=True)
    except (FloatingPointError, np.linalg.LinAlgError):
        return [_evaluate_scene(task, law, index) for law, index in pairs]
    # Solve time is shared out evenly: the batch marched its problems together.
    seconds = (time.perf_counter() - start) / len(pairs)
    return [_outcome(task, index, solution, seconds)
            for (_, index), solution in zip(pairs, solutions, strict=True)]


def _worker_evaluate_tasks(pairs: list[tuple[Law, int]]
                           ) -> list[tuple[float, int, str, float, float]]:
    return _evaluate_tasks(_WORKER_TASK, pairs)


def _worker_call(args: tuple[Any, Law, int]) -> Any:
    function, law, index = args
    return function(_WORKER_TASK, law, index)


class FitObjective:
    """The objective of a fit as a function of the free parameters, with its history.

    Built by :func:`fit`; callable as ``f(z) -> float`` and ``evaluate_batch(Z) -> values``
    for ``Z`` of shape ``(k, n_free)``.  Use as a context manager to own the worker pool.
    """

    def __init__(self, scenes: list[Scene], law: Law, free: list[str], *, objective: str,
                 reduce: str, solve_options: list[dict[str, Any]], constraints: str,
                 constraint_weight: float, failure_penalty: float | None,
                 num_workers: int, progress_interval_s: float | None,
                 representation: str = "T", inlet_fraction: str = "fixed") -> None:
        self.scenes, self.law, self.objective, self.reduce = scenes, law, objective, reduce
        self.names = list(law.parameters)
        self.free_index = np.array([self.names.index(name) for name in free], dtype=int)
        self.base = law.vector()
        self.constraints, self.constraint_weight = constraints, float(constraint_weight)
        self.task = _SceneTask(scenes, solve_options, objective, representation,
                               inlet_fraction)
        self.r_g_values = sorted({scene.r_g for scene in scenes})
        self.worst = np.array([self._worst_value(scene, options)
                               for scene, options in zip(scenes, solve_options, strict=True)])
        self.failure_values = (self.worst * 2.0 if failure_penalty is None
                               else np.full(len(scenes), float(failure_penalty)))
        self.num_workers = int(num_workers)
        self.progress_interval_s = progress_interval_s
        self.pool: ProcessPoolExecutor | None = None
        self.rows: dict[str, list] = {key: [] for key in (
            "parameters", "objective", "per_scene", "scene_status", "status", "time_s",
            "constraint_violation")}
        self.failures: list[str] = []
        self.n_failures = 0
        self.start = time.perf_counter()
        self._last_progress = self.start

    def _worst_value(self, scene: Scene, solve_options: dict[str, Any]) -> float:
        """The largest value the objective can take on ``scene`` (a realisable solution)."""
        if self.objective == "e_a":
            return WORST_PER_NODE["e_a"]
        from orientflow.scores import score

        # Score an isotropic field to let the scores module count the nodes it would score.
        v_min = float(solve_options.get("v_min", 1e-3))
        flowing = scene.v > v_min * float(np.max(scene.v))
        A = np.broadcast_to(np.eye(3) / 3.0, (*scene.shape, 3, 3)).copy()
        solution = Solution(A=A, valid=flowing, stagnant=~flowing, diagnostics=Diagnostics())
        return WORST_PER_NODE["err"] * score(solution, scene).n_nodes

    def _aggregate(self, values: np.ndarray) -> float:
        return float(values.mean() if self.reduce == "mean" else values.sum())

    def full_vector(self, z: np.ndarray) -> np.ndarray:
        x = self.base.copy()
        x[self.free_index] = z
        return x

    def __enter__(self) -> FitObjective:
        if self.num_workers > 1:
            self.pool = ProcessPoolExecutor(self.num_workers, initializer=_init_worker,
                                            initargs=(self.task, os.getpid()))
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if exc_type is not None:
            self.abandon()
        if self.pool is not None:
            self.pool.shutdown(cancel_futures=True)
            self.pool = None

    def abandon(self) -> None:
        """End the worker processes now, without waiting for their current evaluations."""
        if self.pool is None:
            return
        # ProcessPoolExecutor has no public way to stop running work; its _processes are
        # the worker processes (stable since Python 3.2).
        # Terminated workers break the pool; its manager thread then fails the pending
        # futures (cancelling them as well would make it raise InvalidStateError).
        for process in list(getattr(self.pool, "_processes", {}).values()):
            process.terminate()
        self.pool.shutdown(wait=True)
        self.pool = None

    def __call__(self, z: np.ndarray) -> float:
        return float(self.evaluate_batch(np.asarray(z, dtype=float)[None, :])[0])

    def map_scenes(self, function: Any, Z: np.ndarray) -> list[list[Any]]:
        """``function(task, law, index)`` for every scene of every free-parameter vector in
        ``Z`` ``(k, n_free)``, through the worker pool when there is one; ``[k][scene]`` in
        order.  Not recorded in the history (for diagnostics such as the Jacobian of
        :mod:`orientflow.uncertainty`); ``function`` must be a module-level function."""
        n_scenes = len(self.scenes)
        tasks = [(function, self.law.with_vector(self.full_vector(z)), index)
                 for z in np.atleast_2d(Z) for index in range(n_scenes)]
        if self.pool is not None:
            outcomes = list(self.pool.map(_worker_call, tasks, chunksize=max(
                1, len(tasks) // (4 * self.num_workers))))
        else:
            outcomes = [function(self.task, law, index) for _, law, index in tasks]
        return [outcomes[k:k + n_scenes] for k in range(0, len(outcomes), n_scenes)]

    def evaluate_batch(self, Z: np.ndarray) -> np.ndarray:
        """Objective values ``(k,)`` of the free-parameter vectors ``Z`` ``(k, n_free)``."""
        n_scenes = len(self.scenes)
        laws: list[Law | None] = []
        violations = np.zeros(len(Z))
        rejected: list[str] = []
        for k, z in enumerate(Z):
            try:
                law = self.law.with_vector(self.full_vector(z))
            except ValueError as error:
                laws.append(None)
                rejected.append(str(error))
                continue
            rejected.append("")
            if self.constraints != "none":
                violations[k] = eq320_violation(law, self.r_g_values)
            laws.append(None if self.constraints == "hard" and violations[k] > 0 else law)
        tasks = [(law, index) for law in laws if law is not None for index in range(n_scenes)]
        if self.pool is not None:
            # One batched march per chunk; a few chunks per worker balance the load.
            size = max(1, -(-len(tasks) // (2 * self.num_workers)))
            chunks = [tasks[k:k + size] for k in range(0, len(tasks), size)]
            outcomes = [outcome for chunk in self.pool.map(_worker_evaluate_tasks, chunks)
                        for outcome in chunk]
        else:
            outcomes = _evaluate_tasks(self.task, tasks)
        outcomes.reverse()
        values = np.empty(len(Z))
        for k, law in enumerate(laws):
            per_scene = np.full(n_scenes, np.nan)
            scene_status = np.zeros(n_scenes, dtype=int)
            severity = np.zeros(n_scenes)
            seconds = 0.0
            messages = []
            if law is None:
                scene_status[:] = LAW_REJECTED if rejected[k] else CONSTRAINT_VIOLATED
                messages.append(rejected[k] or f"eq. 3.20 violated by {violations[k]:.3g}")
            else:
                for index in range(n_scenes):
                    value, status, message, severity[index], elapsed = outcomes.pop()
                    per_scene[index], scene_status[index] = value, status
                    seconds += elapsed
                    if status != OK:
                        messages.append(f"scene {self.scenes[index].name!r}: "
                                        f"{STATUS_NAMES[status]}: {message}")
            failed = scene_status != OK
            charged = np.where(failed, self.failure_values * (1.0 + severity), per_scene)
            values[k] = self._aggregate(charged)
            if self.constraints != "none":
                values[k] += self.constraint_weight * violations[k] * self._aggregate(self.worst)
            if law is not None:
                values[k] += law.penalty()  # a law's own term, e.g. a spline's smoothness
            self._record(self.full_vector(Z[k]), values[k], per_scene, scene_status, seconds,
                         violations[k], messages)
        self._progress()
        return values

    def _record(self, x, value, per_scene, scene_status, seconds, violation, messages) -> None:
        status = int(scene_status[scene_status != OK][0]) if (scene_status != OK).any() else OK
        for key, item in (("parameters", x), ("objective", value), ("per_scene", per_scene),
                          ("scene_status", scene_status), ("status", status),
                          ("time_s", seconds), ("constraint_violation", violation)):
            self.rows[key].append(item)
        if status != OK:
            self.n_failures += 1
            line = (f"evaluation {len(self.rows['status']) - 1} at "
                    f"{self.law.with_vector(x) if status != LAW_REJECTED else x}: "
                    + "; ".join(messages))
            if len(self.failures) < 100:
                self.failures.append(line)
            # The first failures are shown in full, then only every hundredth.
            if self.n_failures <= 5 or self.n_failures % 100 == 0:
                log.warning("fit: failure %d (penalised): %s", self.n_failures, line[:500])

    def _progress(self, final: bool = False) -> None:
        now = time.perf_counter()
        if self.progress_interval_s is None and not final:
            return
        if final or now - self._last_progress >= self.progress_interval_s:
            self._last_progress = now
            objective = np.array(self.rows["objective"])
            best = objective.min() if objective.size else np.nan
            log.info("fit: %d evaluations, best %s %s %.6g, %d failures, %.1f s elapsed",
                     objective.size, self.reduce, self.objective, best, self.n_failures,
                     now - self.start)

    def history(self) -> dict[str, np.ndarray]:
        n_par, n_scenes = len(self.names), len(self.scenes)
        # Complete rows only: Ctrl-C may land between the appends of one row.
        n = min(len(values) for values in self.rows.values())
        rows = {key: values[:n] for key, values in self.rows.items()}
        history = {
            "parameters": np.array(rows["parameters"], dtype=float).reshape(-1, n_par),
            "objective": np.array(rows["objective"], dtype=float),
            "per_scene": np.array(rows["per_scene"], dtype=float).reshape(-1, n_scenes),
            "scene_status": np.array(rows["scene_status"], dtype=int).reshape(-1, n_scenes),
            "status": np.array(rows["status"], dtype=int),
            "time_s": np.array(rows["time_s"], dtype=float),
            "constraint_violation": np.array(rows["constraint_violation"], dtype=float),
        }
        history["best_objective"] = np.minimum.accumulate(history["objective"])
        return history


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
    from orientflow.scores import REPRESENTATIONS

    if representation not in REPRESENTATIONS:
        raise ConfigError(f"fit representation must be one of {sorted(REPRESENTATIONS)}, got "
                         f"{representation!r}")
    if inlet_fraction not in ("fixed", "profile"):
        raise ConfigError(f"fit inlet_fraction must be 'fixed' or 'profile', got "
                         f"{inlet_fraction!r}")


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


def fit(
    scenes: Sequence[Scene],
    law: Law,
    optimizer: Optimizer | str,
    *,
    objective: str = "err",
    reduce: str = "mean",
    solve_options: dict[str, Any] | None = None,
    num_workers: int = 1,
    free: Sequence[str] | None = None,
    bounds: dict[str, Sequence[float]] | None = None,
    constraints: str = "none",
    constraint_weight: float = 1.0,
    failure_penalty: float | None = None,
    progress_interval_s: float | None = 10.0,
    representation: str = "T",
    inlet_fraction: str = "fixed",
    uncertainty: bool = True,
) -> FitResult:
    """Fit ``law``'s parameters to the measurements of ``scenes``, starting from ``law``.

    Args:
        scenes: scenes with measurements; one parameter set is fitted to all of them.
        law: the law to fit; its current values are the start point.
        optimizer: an :class:`~orientflow.optimisers.Optimizer`, or a name in ``OPTIMIZERS``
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
        num_workers: processes solving the scenes of a batch in parallel (1: in-process).
        free: the parameters to fit (default all); the others are held at ``law``'s values.
        bounds: ``{name: (lower, upper)}`` narrowing the law's bounds for the fit.
        constraints: thesis eq. 3.20 (``0 < lam sign(r_g) < 1``, ``psi > 0``, checked on the
            scenes' r_g over zeta in [0, 1]): ``"none"``; ``"penalty"`` adds
            ``constraint_weight * violation * W`` to the objective (W: the worst possible
            objective value, so a weight of 1 charges a violation of 0.1 in lam a tenth of
            the worst fit); ``"hard"`` makes eq. 3.20 a bound: a violating candidate is not
            solved and costs the failure penalty plus the graded penalty, so the search can
            find its way back.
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
        inlet_fraction: ``"fixed"`` (each scene's inlet as given) or ``"profile"`` (the
            out-of-plane fraction of every round-trip-lifted inlet is re-estimated for each
            candidate law, :func:`orientflow.inlet.estimate_fraction`: a joint fit of f and
            the law, about 12 solves per scene and evaluation).
        uncertainty: after the fit, compute the local uncertainty at the best point
            (:func:`orientflow.uncertainty.local_uncertainty`: Jacobian of the residuals,
            covariance, standard errors, flat directions); logged, in ``result.uncertainty``.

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
    options = {**(solve_options or {}), "on_failure": "raise", "check": True}
    prepared = [fitting_scene(scene, options) for scene in scenes]
    fit_scenes = [cut for cut, _ in prepared]
    for cut, scene_options in prepared:
        cut.kinematics(exact=scene_options.get("exact_gradient", False),
                       gradient=scene_options.get("gradient", DEFAULT_GRADIENT))

    start = time.perf_counter()
    interrupted = False
    result = None
    with FitObjective(fit_scenes, law, free, objective=objective, reduce=reduce,
                      solve_options=[scene_options for _, scene_options in prepared],
                      constraints=constraints,
                      constraint_weight=constraint_weight, failure_penalty=failure_penalty,
                      num_workers=num_workers,
                      progress_interval_s=progress_interval_s,
                      representation=representation,
                      inlet_fraction=inlet_fraction) as fit_objective:
        x0 = law.vector()[fit_objective.free_index]
        try:
            result = optimizer.optimize(fit_objective, x0, lower, upper)
        except KeyboardInterrupt:
            # Ctrl-C: keep what was evaluated; the workers are ended, not waited for.
            interrupted = True
            fit_objective.abandon()
        fit_objective._progress(final=True)
        history = fit_objective.history()
        n_evaluations = int(history["objective"].size)
        local = None
        if uncertainty and not interrupted and n_evaluations:
            from orientflow.uncertainty import local_uncertainty

            try:
                local = local_uncertainty(fit_objective, history["parameters"][int(np.argmin(
                    history["objective"]))][fit_objective.free_index], lower, upper)
            except KeyboardInterrupt:
                interrupted = True
                fit_objective.abandon()
    if interrupted and n_evaluations == 0:
        raise FitInterrupted("fit interrupted by the user (Ctrl-C) before any evaluation "
                             "completed")
    best = int(np.argmin(history["objective"]))
    fit_result = FitResult(
        best_law=law.with_vector(history["parameters"][best]),
        best_value=float(history["objective"][best]), history=history,
        parameter_names=list(law.parameters), free_parameters=free,
        n_evaluations=n_evaluations, n_failures=fit_objective.n_failures,
        wall_time_s=time.perf_counter() - start, optimizer_name=optimizer.name,
        optimizer_options=optimizer.options(), objective=objective, reduce=reduce,
        constraints=constraints, scene_names=[scene.name for scene in scenes],
        start_value=float(history["objective"][0]),
        stop_reason="interrupted" if interrupted else result.stop_reason,
        failures=fit_objective.failures, uncertainty=local,
    )
    if interrupted:
        raise FitInterrupted(f"fit interrupted by the user (Ctrl-C) after {n_evaluations} "
                             f"evaluations (best {reduce} {objective} "
                             f"{fit_result.best_value:.6g}); the history so far is kept",
                             partial=fit_result)
    return fit_result


# -- the thesis's Chapter 4 as one call --------------------------------------------------
THESIS_SCENES = ("rice_10mm", "rice_15mm", "lentil_10mm", "lentil_15mm")


@dataclass
class ThesisComparison:
    """Nadler vs the fitted linear-zeta law per scene, shaped like thesis Tables 4.1-4.3.

    Attributes:
        scene_names: the cases, table column order.
        synthetic: True when every scene says so in its provenance.
        nadler, start, fitted: per-scene ``Scores`` of the Nadler law, the start law (Table
            4.1's values by default) and the fitted law.
        start_law: the fit's start point.
        fit: the joint :class:`FitResult`.
        r_g: shape ratio per scene.
        truths: each scene's ``provenance["truth"]`` (None where absent).
    """

    scene_names: list[str]
    synthetic: bool
    nadler: list[Any]
    start: list[Any]
    fitted: list[Any]
    start_law: Law
    fit: FitResult
    r_g: list[float]
    truths: list[Any] = field(default_factory=list)
    # Fits before the last when the inlets' f and the fit were alternated (inlet_rounds).
    earlier_rounds: list[FitResult] = field(default_factory=list)
    # The scenes the last round fitted, with the inlets it fitted with (the global checks
    # of the fit refit on these).
    fit_scenes: list[Scene] = field(default_factory=list)

    @property
    def improvement_percent(self) -> np.ndarray:
        """Table 4.3: ``100 (E_A Nadler - E_A fitted) / E_A Nadler`` per scene."""
        nadler = np.array([s.e_a for s in self.nadler])
        return 100.0 * (nadler - np.array([s.e_a for s in self.fitted])) / nadler

    def eq320(self) -> dict[str, float]:
        """Largest eq. 3.20 violation of the start and fitted laws on these scenes."""
        return {"start": eq320_violation(self.start_law, self.r_g),
                "fitted": eq320_violation(self.fit.best_law, self.r_g)}

    def scalars(self) -> dict[str, float]:
        """``e_a_nadler/<scene>``, ``e_a_fitted/<scene>``, ``improvement_percent/<scene>``,
        their means and the eq. 3.20 violations, for the run's scalars."""
        out: dict[str, float] = {}
        for k, name in enumerate(self.scene_names):
            out[f"e_a_nadler/{name}"] = self.nadler[k].e_a
            out[f"e_a_start/{name}"] = self.start[k].e_a
            out[f"e_a_fitted/{name}"] = self.fitted[k].e_a
            out[f"improvement_percent/{name}"] = float(self.improvement_percent[k])
        out["improvement_percent_mean"] = float(self.improvement_percent.mean())
        out.update({f"eq320_violation_{k}": v for k, v in self.eq320().items()})
        return out

    def truth(self) -> dict[str, float] | None:
        """The generating parameters when every scene was made by the same truth law of the
        fitted law's class (``provenance["truth"]``), else None."""
        truths = self.truths
        if not truths or any(t != truths[0] for t in truths):
            return None
        truth = truths[0] or {}
        if truth.get("law") != self.fit.best_law.name:
            return None
        return dict(truth.get("parameters", {})) or None

    def _truth_row(self, names: list[str]) -> list[str]:
        truth = self.truth()
        if truth is None or set(truth) != set(names):
            return []
        return ["| generating truth (scene provenance) | "
                + " | ".join(f"{truth[n]:.5g}" for n in names) + " | |"]

    def markdown(self) -> str:
        """The tables as Markdown, labelled SYNTHETIC when the scenes are."""
        label = "SYNTHETIC scenes" if self.synthetic else "scenes"
        fit = self.fit
        head = "| | " + " | ".join(self.scene_names) + " |"
        rule = "|---" * (len(self.scene_names) + 1) + "|"

        def row(title: str, values) -> str:
            return f"| {title} | " + " | ".join(values) + " |"

        names = fit.parameter_names
        violation = self.eq320()
        lines = [
            f"**Fitted parameters on {label}** (like thesis Table 4.1; one parameter set for "
            f"all cases, {fit.reduce} {fit.objective} over {len(self.scene_names)} scenes, "
            f"{fit.optimizer_name}, "
            + (f"{len(self.earlier_rounds) + 1} rounds with the inlets' f re-estimated "
               f"before each, {sum(r.n_evaluations for r in self.earlier_rounds)} + "
               if self.earlier_rounds else "")
            + f"{fit.n_evaluations} evaluations, {fit.n_failures} "
            f"penalised, stopped by {fit.stop_reason or 'budget'}, "
            f"{fit.wall_time_s + sum(r.wall_time_s for r in self.earlier_rounds):.0f} s)",
            "",
            "| | " + " | ".join(names) + " | eq. 3.20 violation |",
            "|---" * (len(names) + 2) + "|",
            "| start (thesis Table 4.1) | " + " | ".join(
                f"{self.start_law.values[n]:.5g}" for n in names)
            + f" | {violation['start']:.3g} |",
            f"| fitted ({label}) | " + " | ".join(
                f"{fit.best_law.values[n]:.5g}" for n in names)
            + f" | {violation['fitted']:.3g} |",
            *self._truth_row(names),
            "",
            f"**E_A per case on {label}** (like thesis Table 4.2; eq. 4.5 over the analysis "
            f"window, representation {self.fitted[0].representation}: "
            f"{'2D trace-1 T' if self.fitted[0].representation == 'T' else '2D traceless Q'}"
            "; each law with its own inlet out-of-plane fraction)",
            "",
            head, rule,
            row("E_A Nadler", [f"{100 * s.e_a:.2f} %" for s in self.nadler]),
            row("E_A linear-zeta, Table 4.1", [f"{100 * s.e_a:.2f} %" for s in self.start]),
            row("E_A linear-zeta, fitted", [f"{100 * s.e_a:.2f} %" for s in self.fitted]),
            row("Err Nadler", [f"{s.err:.1f}" for s in self.nadler]),
            row("Err linear-zeta, fitted", [f"{s.err:.1f}" for s in self.fitted]),
            "",
            f"**Improvement of the fitted law over Nadler on {label}** (like thesis Table "
            "4.3: (E_A Nadler - E_A fitted) / E_A Nadler)",
            "",
            head, rule,
            row("improvement", [f"{v:.2f} %" for v in self.improvement_percent]),
            "",
            f"Mean improvement {self.improvement_percent.mean():.2f} %."
            + (" These scenes are synthetic: their measurement was generated by a declared "
               "truth law (see each scene's provenance), so the numbers test the pipeline and "
               "say nothing about real rice or lentils." if self.synthetic else ""),
        ]
        return "\n".join(lines) + "\n"


def _score_all(scenes: Sequence[Scene], law: Law, solve_options: dict[str, Any],
               representation: str = "T", inlet_fraction: float | str = "keep") -> list:
    """Scores of ``law`` on every scene, the inlets chosen for ``law`` first
    (:func:`orientflow.inlet.prepare_inlets` with ``inlet_fraction``)."""
    from orientflow.inlet import prepare_inlets
    from orientflow.scores import score

    scenes = prepare_inlets(list(scenes), law, solve_options, inlet_fraction,
                            representation=representation)
    # The same (compiled where available) path as the fit's evaluations, so a scene's score
    # here is exactly the one the fit saw.
    return [score(solve(scene, law, **{"compiled": True, **solve_options}), scene,
                  representation)
            for scene in scenes]


def thesis_comparison(
    scenes: Sequence[Scene] | None = None,
    start: Law | None = None,
    optimizer: Optimizer | str = "nelder_mead",
    *,
    solve_options: dict[str, Any] | None = None,
    inlet: float | str = "fit",
    inlet_rounds: int = 1,
    **fit_options: Any,
) -> ThesisComparison:
    """Thesis Chapter 4 in one call: score Nadler, fit the linear-zeta law jointly to all
    scenes, score the fitted law per scene.

    Args:
        scenes: the cases (default: the packaged ``THESIS_SCENES``, which are SYNTHETIC).
        start: the law to fit, at its start values (default ``LinearZeta()``: Table 4.1).
        optimizer: see :func:`fit`.
        solve_options: keyword arguments of :func:`orientflow.solve` for scoring and fit.
        inlet: the out-of-plane fraction of round-trip-lifted inlets
            (:func:`orientflow.inlet.prepare_inlets`): ``"fit"`` (default: estimated per
            scene for each law scored, and for the start law before the fit), ``"keep"`` or
            a number.
        inlet_rounds: fits in a row, each from the previous best law with the inlets' f
            re-estimated for it (1: one fit with the start law's f).  The start point of
            every round is counted in its own history; the returned fit is the last round's.
        **fit_options: passed to :func:`fit` (objective, reduce, num_workers,
            representation, ...).

    Returns:
        The :class:`ThesisComparison`; ``.markdown()`` gives the tables.
    """
    from orientflow.inlet import prepare_inlets
    from orientflow.laws import LinearZeta, Nadler
    from orientflow.scenes import load_scene

    scenes = [load_scene(name) for name in THESIS_SCENES] if scenes is None else list(scenes)
    start = LinearZeta() if start is None else start
    options = dict(solve_options or {})
    representation = fit_options.get("representation", "T")
    nadler = _score_all(scenes, Nadler(), options, representation, inlet)
    start_scores = _score_all(scenes, start, options, representation, inlet)
    fit_scenes = prepare_inlets(scenes, start, options, inlet,
                                representation=representation)
    result = fit(fit_scenes, start, optimizer, solve_options=options, **fit_options)
    earlier = []
    for _ in range(int(inlet_rounds) - 1):
        earlier.append(result)
        # Alternate: the inlets' f for the law found so far, then fit again from it.
        fit_scenes = prepare_inlets(scenes, result.best_law, options, inlet,
                                    representation=representation)
        result = fit(fit_scenes, result.best_law, optimizer, solve_options=options,
                     **fit_options)
    fitted = _score_all(scenes, result.best_law, options, representation, inlet)
    return ThesisComparison(
        scene_names=[scene.name for scene in scenes],
        synthetic=all(bool(scene.provenance.get("synthetic")) for scene in scenes),
        nadler=nadler, start=start_scores, fitted=fitted, start_law=start, fit=result,
        r_g=[scene.r_g for scene in scenes],
        truths=[scene.provenance.get("truth") for scene in scenes], earlier_rounds=earlier,
        fit_scenes=list(fit_scenes),
    )


def write_convergence_plot(result: FitResult, output_dir: Any, scenes: Sequence[Scene],
                           warnings: list[str]) -> str | None:
    """Write ``convergence.png`` (best objective against evaluations) of ``result`` into
    ``output_dir``; returns the file name, or None after appending the error to
    ``warnings`` (a figure never costs a run its result)."""
    from pathlib import Path

    from orientflow.optimisers.plots import plot_convergence

    synthetic = bool(scenes) and all(scene.provenance.get("synthetic") for scene in scenes)
    path = Path(output_dir) / "convergence.png"
    try:
        plot_convergence({result.optimizer_name: result}, path,
                         title=f"Fit of {result.best_law.name}"
                         + (" (SYNTHETIC scenes)" if synthetic else "")
                         + f"\n{', '.join(result.scene_names)}",
                         ylabel=f"{result.reduce} {result.objective}")
    except Exception as error:  # a figure never costs a run its result; the log keeps why
        warnings.append(f"figure {path.name} failed: {error!r}")
        log.exception("figure %s failed", path.name)
        return None
    return path.name


def thesis_workflow(cfg: Any, context: Any) -> Any:
    """The ``thesis`` workflow of the app (``orientflow +experiment=thesis``).

    Runs :func:`thesis_comparison` on the run's scenes with ``cfg.law`` as the start and
    ``cfg.optimizer``; writes ``thesis_tables.md`` (the tables), ``thesis_tables.json``
    (:meth:`ThesisComparison.scalars`) and ``convergence.png`` into the run directory and
    logs the tables; returns the app's ``RunOutcome`` for the fitted law (so
    ``result.h5`` holds its per-scene scores and the fit history).
    """
    from orientflow import app

    start_time = time.perf_counter()
    scenes = app.load_scenes(cfg.scene)
    start = app.build_law(cfg.law)
    options = app.solve_options(cfg, app.build_scheme(cfg.scheme))
    if not cfg.optimizer.get("_target_"):
        raise app.ConfigError("the thesis workflow fits a law: choose an optimizer, e.g. "
                              "optimizer=nelder_mead")
    optimizer = app.build_optimizer(cfg.optimizer)
    context.timings["load_s"] = time.perf_counter() - start_time
    fit_options = dataclasses.asdict(app.schema.validate(cfg)["fit"])
    fit_options.setdefault("representation", str(cfg.get("score", {}).get("representation",
                                                                          "T")))
    inlet_fraction = (cfg.get("inlet") or {}).get("fraction", "keep")
    inlet_rounds = int((cfg.get("inlet") or {}).get("rounds", 1))
    start_time = time.perf_counter()
    comparison = thesis_comparison(scenes, start, optimizer, solve_options=options,
                                   inlet=inlet_fraction, inlet_rounds=inlet_rounds,
                                   **fit_options)
    context.timings["fit_s"] = time.perf_counter() - start_time
    tables = comparison.markdown()
    (context.output_dir / "thesis_tables.md").write_text(tables)
    (context.output_dir / "thesis_tables.json").write_text(
        json.dumps({"synthetic": comparison.synthetic, "scenes": comparison.scene_names,
                    **comparison.scalars()}, indent=1))
    write_convergence_plot(comparison.fit, context.output_dir, scenes, context.warnings)
    from orientflow.uncertainty import report_fit

    # The checks refit on the scenes (and inlets) of the fit's last round.
    report_fit(cfg, comparison.fit, comparison.fit_scenes, options, context)
    for name, value in comparison.eq320().items():
        if value > 0:
            context.warnings.append(f"the {name} law violates eq. 3.20 (|lam| < 1 with the "
                                    f"sign of r_g, psi > 0) by {value:.3g} on these scenes")
    log.info("thesis tables:\n%s", tables)
    start_time = time.perf_counter()
    from orientflow.inlet import prepare_inlets

    scenes = prepare_inlets(scenes, comparison.fit.best_law, options, inlet_fraction,
                            representation=fit_options["representation"])
    records = app.solve_scenes(scenes, comparison.fit.best_law, options, context)
    context.timings["solve_s"] = time.perf_counter() - start_time
    return app.RunOutcome(scenes=records, law=comparison.fit.best_law, fit=comparison.fit)
