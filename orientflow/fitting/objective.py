"""The objective of a fit (:class:`FitObjective`) and the worker pool that evaluates it.

Everything that does not depend on the parameters is prepared once per scene: the cut to the
rows that can reach the analysis window (``window.fitting_scene``), the kinematics (cached on the
scene), the scored-node count and the failure penalty.  An evaluation that fails on a scene
(solver failure, non-finite score, non-realisable A, a law that rejects the parameters) gets a
finite penalty for that scene, is counted, logged and recorded in the history, and never stops
the fit.  ``num_workers > 1`` solves the (candidate, scene) pairs of a batch in parallel
processes; results are collected in order, so histories do not depend on the worker count.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import signal
import time
from collections import OrderedDict
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from orientflow.fitting.status import (
    CONSTRAINT_VIOLATED,
    LAW_REJECTED,
    NON_FINITE,
    NON_REALISABLE,
    OK,
    SOLVER_FAILED,
    STATUS_NAMES,
)
from orientflow.laws.base import Law
from orientflow.lifetime import start_pool, watch_parent
from orientflow.scenes.scene import Scene
from orientflow.schemes.march import SolverError, solve
from orientflow.solution import Diagnostics, Solution

log = logging.getLogger(__name__)

# Largest possible value per scored node: Err adds |d_theta|/(2 pi) <= 1/4 (axial wrap) and
# |d_zeta| <= 1; E_A of realisable 2D trace-1 tensors is <= sqrt(2) / (1/sqrt(2)) = 2.
WORST_PER_NODE = {"err": 1.25, "e_a": 2.0}
# The residual of a failed scene, per entry (times 1 + severity): its two per node then cost
# more than the worst a solve can give (Err: 0.25^2 + 1^2; E_A: a norm of at most 2).
FAILED_RESIDUAL = {"err": 1.0, "e_a": 2.0}
# Solves remembered, in evaluations' worth: enough for a Jacobian and the steps after it.
SOLVE_MEMORY = 4


def fraction_name(scene: Scene) -> str:
    """``f_inlet[<scene name>]``: the name of ``scene``'s inlet fraction in a fit."""
    return f"f_inlet[{scene.name}]"


# -- evaluating one (law, scene) pair; module level so worker processes can run it ----------
@dataclass
class _SceneTask:
    scenes: list[Scene]
    solve_options: list[dict[str, Any]]
    objective: str
    representation: str = "T"
    # "profile": every evaluation re-estimates each lifted scene's inlet fraction for the
    # candidate law (orientflow.fitting.inlet), so f is fitted jointly with the law.
    inlet_fraction: str = "fixed"


_WORKER_TASK: _SceneTask | None = None


def _init_worker(task: _SceneTask, parent_pid: int | None = None) -> None:
    global _WORKER_TASK
    _WORKER_TASK = task
    # Ctrl-C reaches the whole process group; the parent alone handles it (it stops the fit
    # and ends the workers), so workers print no traceback of their own.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if parent_pid is not None:  # a parent killed with SIGKILL cannot end its workers
        watch_parent(parent_pid)


class Outcome(NamedTuple):
    """What evaluating one law on one scene gives.

    ``severity`` in [0, 1] grades a failure (the share of non-realisable nodes; 1 for a
    failed march or a non-finite score) so that the penalty leads an optimizer out of a
    failing region.  ``residuals``: the per-node residual map ``(ny, nx, 2)`` behind the
    objective (:meth:`orientflow.scores.Scores.residuals`, NaN off the scored nodes), when
    asked for and the evaluation succeeded; else None.
    """

    value: float
    status: int
    message: str
    severity: float
    seconds: float
    residuals: np.ndarray | None = None


# One solve of a fit: (law, scene index, inlet fraction or None to keep the scene's inlet).
Pair = tuple[Law, int, float | None]


def _scene_of(task: _SceneTask, index: int, fraction: float | None) -> Scene:
    """Scene ``index`` of ``task``, its inlet lifted again with ``fraction`` if given."""
    scene = task.scenes[index]
    if fraction is None:
        return scene
    from orientflow.fitting.inlet import relift

    return relift(scene, fraction)


def _evaluate_scene(task: _SceneTask, law: Law, index: int, fraction: float | None = None,
                    residuals: bool = False) -> Outcome:
    """The :class:`Outcome` of ``law`` on scene ``index`` (inlet lifted with ``fraction``
    if given).  Never raises for a failure of the model; a programming error still raises.
    """
    scene = _scene_of(task, index, fraction)
    start = time.perf_counter()
    if task.inlet_fraction == "profile":
        from orientflow.fitting.inlet import estimate_fraction, has_lifted_inlet, relift

        if has_lifted_inlet(scene):
            estimate = estimate_fraction(scene, law, task.solve_options[index],
                                         objective=task.objective,
                                         representation=task.representation)
            scene = relift(scene, estimate.fraction)
    solution: Solution | Exception
    try:
        with np.errstate(all="ignore"):
            solution = solve(scene, law, **task.solve_options[index])
    except (SolverError, FloatingPointError, np.linalg.LinAlgError) as error:
        solution = error
    return _outcome(task, scene, index, solution, time.perf_counter() - start, residuals)


def _outcome(task: _SceneTask, scene: Scene, index: int, solution: Solution | Exception,
             seconds: float, residuals: bool = False) -> Outcome:
    """The :class:`Outcome` of a solve of ``scene`` (scene ``index`` of ``task``, or it
    re-lifted) that took ``seconds``, or of the error that stopped it; scores it."""
    from orientflow.scores import score

    if isinstance(solution, Exception):
        return Outcome(np.nan, SOLVER_FAILED, str(solution), 1.0, seconds)
    realisability = solution.diagnostics.realisability
    if realisability is None:
        raise ValueError("a fit solves with check=True: the solution has no realisability "
                         "check")
    if not realisability.ok:
        return Outcome(np.nan, NON_REALISABLE, str(realisability),
                       realisability.n_failing / max(realisability.n_nodes, 1), seconds)
    start = time.perf_counter()
    with np.errstate(all="ignore"):
        scores = score(solution, scene, task.representation)
        value = getattr(scores, task.objective)
    seconds += time.perf_counter() - start
    if not np.isfinite(value):
        return Outcome(np.nan, NON_FINITE, f"{task.objective} = {value}", 1.0, seconds)
    residual_map = None
    if residuals and scores is not None:
        residual_map = np.full((*scene.shape, 2), np.nan)
        residual_map[scores.scored] = scores.residuals(task.objective)
    return Outcome(float(value), OK, "", 0.0, seconds, residual_map)


def _evaluate_tasks(task: _SceneTask, pairs: list[Pair], residuals: bool = False
                    ) -> list[Outcome]:
    """The :class:`Outcome` of every ``(law, scene index, fraction)`` pair, the solves
    marched together by :func:`~orientflow.schemes.batch.solve_batch` (bit-identical to
    separate solves; it batches what its scheme and grids allow and solves the rest one by
    one), with the compiled kernels where the scheme has them: a fit's many solves repay
    loading them."""
    from orientflow.schemes.batch import solve_batch

    if not pairs:
        return []
    if task.inlet_fraction == "profile":
        # Each candidate law re-lifts its scenes' inlets first: nothing to march together.
        return [_evaluate_scene(task, law, index, fraction, residuals)
                for law, index, fraction in pairs]
    start = time.perf_counter()
    scenes = [_scene_of(task, index, fraction) for _, index, fraction in pairs]
    try:
        with np.errstate(all="ignore"):
            solutions = solve_batch([(scene, law, task.solve_options[index]) for scene,
                                     (law, index, _) in zip(scenes, pairs, strict=True)],
                                    compiled=True)
    except (FloatingPointError, np.linalg.LinAlgError):
        return [_evaluate_scene(task, law, index, fraction, residuals)
                for law, index, fraction in pairs]
    # Solve time is shared out evenly: the batch marched its problems together.
    seconds = (time.perf_counter() - start) / len(pairs)
    return [_outcome(task, scene, index, solution, seconds, residuals)
            for scene, (_, index, _), solution in zip(scenes, pairs, solutions, strict=True)]


def _worker_task() -> _SceneTask:
    """The task of this worker process (set by :func:`_init_worker`)."""
    if _WORKER_TASK is None:
        raise RuntimeError("not a fit's worker process: _init_worker did not run")
    return _WORKER_TASK


def _worker_evaluate_tasks(job: tuple[list[Pair], bool]) -> list[Outcome]:
    pairs, residuals = job
    return _evaluate_tasks(_worker_task(), pairs, residuals)


def _with_fraction(task: _SceneTask, index: int, fraction: float | None) -> _SceneTask:
    """``task`` with scene ``index``'s inlet lifted again with ``fraction`` (if given)."""
    if fraction is None:
        return task
    scenes = list(task.scenes)
    scenes[index] = _scene_of(task, index, fraction)
    return dataclasses.replace(task, scenes=scenes)


def _worker_call(args: tuple[Any, Law, int, float | None]) -> Any:
    function, law, index, fraction = args
    return function(_with_fraction(_worker_task(), index, fraction), law, index)


class FitObjective:
    """The objective of a fit as a function of the free parameters, with its history.

    Built by :func:`~orientflow.fitting.driver.fit`; callable as ``f(z) -> float``,
    ``evaluate_batch(Z) -> values`` and ``evaluate_residuals(Z) -> (values, residuals)``
    for ``Z`` of shape ``(k, n_free)``.  Use as a context manager to own the worker pool.

    The free vector ``z`` is the law's free parameters and, with ``inlet_fraction="fit"``,
    one inlet fraction f per round-trip-lifted scene after them (``free_names`` in order,
    the fractions named ``f_inlet[<scene>]``).  A solve depends on the law and on its own
    scene's f only, so solves are remembered by (law, scene, f): a step in one scene's f
    re-solves that scene alone.
    """

    def __init__(self, scenes: list[Scene], law: Law, free: list[str], *, objective: str,
                 reduce: str, solve_options: list[dict[str, Any]], constraints: str,
                 constraint_weight: float, failure_penalty: float | None,
                 num_workers: int, progress_interval_s: float | None,
                 representation: str = "T", inlet_fraction: str = "fixed") -> None:
        from orientflow.fitting.inlet import has_lifted_inlet, lifted_fraction

        self.scenes, self.law, self.objective, self.reduce = scenes, law, objective, reduce
        self.names = list(law.parameters)
        self.free_index = np.array([self.names.index(name) for name in free], dtype=int)
        self.base = law.vector()
        self.constraints, self.constraint_weight = constraints, float(constraint_weight)
        self.task = _SceneTask(scenes, solve_options, objective, representation,
                               inlet_fraction)
        # The scenes whose inlet fraction is a parameter, and every scene's fraction when
        # it is held (NaN: a given 3D inlet, or re-estimated per candidate by "profile").
        self.fraction_scenes = ([index for index, scene in enumerate(scenes)
                                 if has_lifted_inlet(scene)]
                                if inlet_fraction == "fit" else [])
        self.held_fractions = np.array([
            lifted_fraction(scene) if inlet_fraction == "fixed" and has_lifted_inlet(scene)
            else np.nan for scene in scenes])
        self.free_names = [self.names[i] for i in self.free_index] + [
            fraction_name(scenes[index]) for index in self.fraction_scenes]
        self.r_g_values = sorted({scene.r_g for scene in scenes})
        self.scored_masks: list[np.ndarray] = []
        self.worst = np.array([self._worst_value(scene, options)
                               for scene, options in zip(scenes, solve_options, strict=True)])
        self.failure_values = (self.worst * 2.0 if failure_penalty is None
                               else np.full(len(scenes), float(failure_penalty)))
        self.num_workers = int(num_workers)
        self.progress_interval_s = progress_interval_s
        self.pool: ProcessPoolExecutor | None = None
        self.rows: dict[str, list] = {key: [] for key in (
            "parameters", "inlet_fraction", "objective", "per_scene", "scene_status",
            "status", "time_s", "constraint_violation")}
        self.failures: list[str] = []
        self.n_failures = 0
        self.n_solves = 0
        self._solved: OrderedDict[tuple, Outcome] = OrderedDict()
        self.start = time.perf_counter()
        self._last_progress = self.start

    @property
    def n_law(self) -> int:
        """How many entries of the free vector are the law's (the rest are fractions)."""
        return int(self.free_index.size)

    def start_vector(self) -> np.ndarray:
        """The free vector at the start: the law's values and each fitted scene's current
        inlet fraction, ``(n_free,)``."""
        from orientflow.fitting.inlet import lifted_fraction

        return np.concatenate([self.base[self.free_index],
                               [lifted_fraction(self.scenes[index])
                                for index in self.fraction_scenes]])

    def _worst_value(self, scene: Scene, solve_options: dict[str, Any]) -> float:
        """The largest value the objective can take on ``scene`` (a realisable solution);
        records the nodes it can score in ``scored_masks``."""
        from orientflow.scores import score

        # Score an isotropic field to let the scores module count the nodes it would score.
        v_min = float(solve_options.get("v_min", 1e-3))
        flowing = scene.v > v_min * float(np.max(scene.v))
        A = np.broadcast_to(np.eye(3) / 3.0, (*scene.shape, 3, 3)).copy()
        solution = Solution(A=A, valid=flowing, stagnant=~flowing, diagnostics=Diagnostics())
        scores = score(solution, scene)
        if scores is None:  # _check_options refuses a scene without a measurement
            raise ValueError(f"scene {scene.name!r} has no measurement to fit against")
        self.scored_masks.append(scores.scored)
        if self.objective == "e_a":
            return WORST_PER_NODE["e_a"]
        return WORST_PER_NODE["err"] * scores.n_nodes

    def _aggregate(self, values: np.ndarray) -> float:
        return float(values.mean() if self.reduce == "mean" else values.sum())

    def full_vector(self, z: np.ndarray) -> np.ndarray:
        """All of the law's parameters ``(n_par,)`` at the free vector ``z`` (its fractions,
        if any, are not the law's)."""
        x = self.base.copy()
        x[self.free_index] = np.asarray(z)[:self.n_law]
        return x

    def fractions(self, z: np.ndarray) -> list[float | None]:
        """Each scene's inlet fraction at ``z``: the fitted ones from ``z``, None for a scene
        that keeps its inlet."""
        out: list[float | None] = [None] * len(self.scenes)
        for k, index in enumerate(self.fraction_scenes):
            out[index] = float(np.clip(z[self.n_law + k], 0.0, 1.0))
        return out

    def __enter__(self) -> FitObjective:
        if self.num_workers > 1:
            self.pool = start_pool(ProcessPoolExecutor(
                self.num_workers, initializer=_init_worker, initargs=(self.task, os.getpid())))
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
        ``Z`` ``(k, n_free)`` (each scene's inlet lifted with its fraction from ``z``), through
        the worker pool when there is one; ``[k][scene]`` in order.  Not recorded in the
        history (for diagnostics such as the Jacobian of the local uncertainty);
        ``function`` must be a module-level function."""
        n_scenes = len(self.scenes)
        tasks = [(function, self.law.with_vector(self.full_vector(z)), index, fraction)
                 for z in np.atleast_2d(Z)
                 for index, fraction in enumerate(self.fractions(z))]
        if self.pool is not None:
            outcomes = list(self.pool.map(_worker_call, tasks, chunksize=max(
                1, len(tasks) // (4 * self.num_workers))))
        else:
            outcomes = [function(_with_fraction(self.task, index, fraction), law, index)
                        for _, law, index, fraction in tasks]
        return [outcomes[k:k + n_scenes] for k in range(0, len(outcomes), n_scenes)]

    def _solve_pairs(self, pairs: list[Pair], residuals: bool) -> list[Outcome]:
        """The outcomes of ``pairs``, solving only those not remembered (in one batch, through
        the pool when there is one)."""
        keys = [(law.vector().tobytes(), index, fraction) for law, index, fraction in pairs]
        todo: dict[tuple, Pair] = {}
        for key, pair in zip(keys, pairs, strict=True):
            known = self._solved.get(key)
            if (known is None or (residuals and known.status == OK
                                  and known.residuals is None)) and key not in todo:
                todo[key] = pair
        new = list(todo.values())
        if self.pool is not None and new:
            # One batched march per chunk; a few chunks per worker balance the load.
            size = max(1, -(-len(new) // (2 * self.num_workers)))
            chunks = [(new[k:k + size], residuals) for k in range(0, len(new), size)]
            solved = [outcome for chunk in self.pool.map(_worker_evaluate_tasks, chunks)
                      for outcome in chunk]
        else:
            solved = _evaluate_tasks(self.task, new, residuals)
        self.n_solves += len(new)
        for key, outcome in zip(todo, solved, strict=True):
            self._solved[key] = outcome
        outcomes = []
        for key in keys:
            outcome = self._solved[key]
            self._solved.move_to_end(key)
            # A remembered solve costs nothing now: charge its time once.
            outcomes.append(outcome if key in todo else outcome._replace(seconds=0.0))
            todo.pop(key, None)
        while len(self._solved) > SOLVE_MEMORY * len(self.scenes) * (len(self.free_names) + 2):
            self._solved.popitem(last=False)
        return outcomes

    def evaluate_batch(self, Z: np.ndarray) -> np.ndarray:
        """Objective values ``(k,)`` of the free-parameter vectors ``Z`` ``(k, n_free)``."""
        return self._evaluate(np.atleast_2d(Z), residuals=False)[0]

    def evaluate_residuals(self, Z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Objective values ``(k,)`` and residual vectors ``(k, m)`` of ``Z`` ``(k, n_free)``.

        The residuals are those of :meth:`orientflow.scores.Scores.residuals` on every scene's
        scorable nodes, in scene order (a node the solve leaves unscored contributes 0); for
        E_A a scene's are divided by the square root of its node count, so that each scene
        weighs as in its mean.  A failed scene's residuals are all ``(1 + severity) *
        FAILED_RESIDUAL[objective]``, more than any solve can give.  One last residual holds
        the penalties: its square is a law's own term (e.g. a spline's smoothness) plus, with
        ``constraints``, ``(constraint_weight * violation)^2`` times the sum of squares of a
        candidate failing everywhere (a smooth penalty for eq. 3.20).
        """
        return self._evaluate(np.atleast_2d(Z), residuals=True)

    def _evaluate(self, Z: np.ndarray, residuals: bool) -> tuple[np.ndarray, np.ndarray]:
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
                violations[k] = law.eq320_violation(self.r_g_values)
            laws.append(None if self.constraints == "hard" and violations[k] > 0 else law)
        fractions = [self.fractions(z) for z in Z]
        pairs = [(law, index, fractions[k][index]) for k, law in enumerate(laws)
                 if law is not None for index in range(n_scenes)]
        outcomes = self._solve_pairs(pairs, residuals)
        outcomes.reverse()
        values = np.empty(len(Z))
        vectors = []
        for k, candidate in enumerate(laws):
            per_scene = np.full(n_scenes, np.nan)
            scene_status = np.zeros(n_scenes, dtype=int)
            severity = np.zeros(n_scenes)
            seconds = 0.0
            messages = []
            maps: list[np.ndarray | None] = [None] * n_scenes
            if candidate is None:
                scene_status[:] = LAW_REJECTED if rejected[k] else CONSTRAINT_VIOLATED
                messages.append(rejected[k] or f"eq. 3.20 violated by {violations[k]:.3g}")
            else:
                for index in range(n_scenes):
                    outcome = outcomes.pop()
                    per_scene[index], scene_status[index] = outcome.value, outcome.status
                    severity[index], maps[index] = outcome.severity, outcome.residuals
                    seconds += outcome.seconds
                    if outcome.status != OK:
                        messages.append(f"scene {self.scenes[index].name!r}: "
                                        f"{STATUS_NAMES[outcome.status]}: {outcome.message}")
            failed = scene_status != OK
            charged = np.where(failed, self.failure_values * (1.0 + severity), per_scene)
            values[k] = self._aggregate(charged)
            own = candidate.penalty() if candidate is not None else 0.0  # e.g. smoothness
            constraint = (self.constraint_weight * violations[k] * self._aggregate(self.worst)
                          if self.constraints != "none" else 0.0)
            values[k] += constraint + own
            if residuals:
                vectors.append(self._residual_vector(maps, failed, severity,
                                                     violations[k], own))
            used = np.array([self.held_fractions[index] if f is None else f
                             for index, f in enumerate(fractions[k])])
            self._record(self.full_vector(Z[k]), used, values[k], per_scene, scene_status,
                         seconds, violations[k], messages)
        self._progress()
        return values, np.array(vectors)

    def residual_difference(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """``a - b`` of residual vectors ``(..., m)`` (:meth:`evaluate_residuals`), each
        node's pair as :func:`~orientflow.fitting.residuals.residual_difference` takes it
        (Err's angle modulo the axial period, so a difference never jumps across the wrap);
        the penalty entry at the end plainly."""
        from orientflow.fitting.residuals import residual_difference

        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        pairs = residual_difference(self.objective, a[..., :-1].reshape(*a.shape[:-1], -1, 2),
                                    b[..., :-1].reshape(*b.shape[:-1], -1, 2))
        return np.concatenate([pairs.reshape(*pairs.shape[:-2], -1),
                               a[..., -1:] - b[..., -1:]], axis=-1)

    def _residual_vector(self, maps: list[np.ndarray | None], failed: np.ndarray,
                         severity: np.ndarray, violation: float, own: float) -> np.ndarray:
        """One candidate's residual vector (see :meth:`evaluate_residuals`)."""
        parts = []
        worst_cost = 0.0  # sum of squares of a candidate that fails on every scene
        for index, mask in enumerate(self.scored_masks):
            n = 2 * int(mask.sum())
            worst_cost += n * FAILED_RESIDUAL[self.objective] ** 2 / (
                max(n // 2, 1) if self.objective == "e_a" else 1)
            residual_map = maps[index]
            if failed[index] or residual_map is None:
                parts.append(np.full(n, (1.0 + severity[index])
                                     * FAILED_RESIDUAL[self.objective]))
                continue
            part = np.nan_to_num(residual_map[mask].ravel(), nan=0.0)
            if self.objective == "e_a":
                part = part / np.sqrt(max(n // 2, 1))
            parts.append(part)
        # eq. 3.20 as a smooth penalty: a residual proportional to the violation, scaled so
        # that a violation of 1 / constraint_weight costs the worst fit (as in the objective,
        # where the penalty is linear: a kink least squares cannot slide along).
        constraint = (np.sqrt(worst_cost) * self.constraint_weight * violation
                      if self.constraints != "none" else 0.0)
        parts.append(np.array([np.sqrt(constraint ** 2 + max(own, 0.0))]))
        return np.concatenate(parts)

    def _record(self, x, fractions, value, per_scene, scene_status, seconds, violation,
                messages) -> None:
        status = int(scene_status[scene_status != OK][0]) if (scene_status != OK).any() else OK
        for key, item in (("parameters", x), ("inlet_fraction", fractions),
                          ("objective", value), ("per_scene", per_scene),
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
        if final or (self.progress_interval_s is not None
                     and now - self._last_progress >= self.progress_interval_s):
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
            "inlet_fraction": np.array(rows["inlet_fraction"], dtype=float).reshape(
                -1, n_scenes),
            "per_scene": np.array(rows["per_scene"], dtype=float).reshape(-1, n_scenes),
            "scene_status": np.array(rows["scene_status"], dtype=int).reshape(-1, n_scenes),
            "status": np.array(rows["status"], dtype=int),
            "time_s": np.array(rows["time_s"], dtype=float),
            "constraint_violation": np.array(rows["constraint_violation"], dtype=float),
        }
        history["best_objective"] = np.minimum.accumulate(history["objective"])
        return history

