"""Evaluating candidate laws on a fit's scenes: one ``(law, scene, inlet fraction)`` solve
and its score (:class:`Outcome`), batches of them marched together, and the worker-process
side of a fit's pool.  Module level, so that worker processes can run it;
:class:`~orientflow.fitting.objective.FitObjective` drives it.
"""

from __future__ import annotations

import signal
import time
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from orientflow.fitting.inlet import estimate_fraction, has_lifted_inlet, relift
from orientflow.fitting.status import (
    NON_FINITE,
    NON_REALISABLE,
    OK,
    SOLVER_FAILED,
)
from orientflow.laws.base import Law
from orientflow.lifetime import watch_parent
from orientflow.scenes.scene import Scene
from orientflow.schemes.march import SolverError, solve, solve_batch
from orientflow.schemes.options import SolveOptions
from orientflow.scores import score
from orientflow.solution import Solution


@dataclass
class SceneTask:
    scenes: list[Scene]
    solve_options: list[SolveOptions]
    objective: str
    representation: str = "T"
    # "profile": every evaluation re-estimates each lifted scene's inlet fraction for the
    # candidate law (orientflow.fitting.inlet), so f is fitted jointly with the law.
    inlet_fraction: str = "fixed"
    # The scheme of every solve (a name or a Scheme; None: orientflow.solve's default).
    scheme: Any = None


_WORKER_TASK: SceneTask | None = None


def init_worker(task: SceneTask, parent_pid: int | None = None) -> None:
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


# Scenes re-lifted lately, by (id of the scene, fraction): (the scene, the re-lifted one).
# A Jacobian solves each scene with one fraction for every law column, and a new Scene
# checks all of its arrays (about 7 ms for a thesis scene, as much as a fifth of a solve).
_RELIFTED: OrderedDict[tuple[int, float], tuple[Scene, Scene]] = OrderedDict()
RELIFTED_MEMORY = 64


def _scene_of(task: SceneTask, index: int, fraction: float | None) -> Scene:
    """Scene ``index`` of ``task``, its inlet lifted again with ``fraction`` if given (a
    re-lifted scene is remembered: solves only read a scene)."""
    scene = task.scenes[index]
    if fraction is None:
        return scene
    key = (id(scene), float(fraction))
    known = _RELIFTED.get(key)
    # The scene itself is kept with its key, so a recycled id cannot match another scene.
    if known is not None and known[0] is scene:
        _RELIFTED.move_to_end(key)
        return known[1]
    relifted = relift(scene, fraction)
    _RELIFTED[key] = (scene, relifted)
    while len(_RELIFTED) > RELIFTED_MEMORY:
        _RELIFTED.popitem(last=False)
    return relifted


def evaluate_scene(task: SceneTask, law: Law, index: int, fraction: float | None = None,
                    residuals: bool = False) -> Outcome:
    """The :class:`Outcome` of ``law`` on scene ``index`` (inlet lifted with ``fraction``
    if given).  Never raises for a failure of the model; a programming error still raises.
    """
    scene = _scene_of(task, index, fraction)
    start = time.perf_counter()
    if task.inlet_fraction == "profile":
        if has_lifted_inlet(scene):
            estimate = estimate_fraction(scene, law, task.solve_options[index],
                                         scheme=task.scheme, objective=task.objective,
                                         representation=task.representation)
            scene = relift(scene, estimate.fraction)
    solution: Solution | Exception
    try:
        with np.errstate(all="ignore"):
            solution = solve(scene, law, task.scheme, task.solve_options[index])
    except (SolverError, FloatingPointError, np.linalg.LinAlgError) as error:
        solution = error
    return _outcome(task, scene, index, solution, time.perf_counter() - start, residuals)


def _outcome(task: SceneTask, scene: Scene, index: int, solution: Solution | Exception,
             seconds: float, residuals: bool = False) -> Outcome:
    """The :class:`Outcome` of a solve of ``scene`` (scene ``index`` of ``task``, or it
    re-lifted) that took ``seconds``, or of the error that stopped it; scores it."""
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


def evaluate_tasks(task: SceneTask, pairs: list[Pair], residuals: bool = False
                    ) -> list[Outcome]:
    """The :class:`Outcome` of every ``(law, scene index, fraction)`` pair, the solves
    marched together by :func:`~orientflow.schemes.march.solve_batch` (bit-identical to
    separate solves; it batches what its scheme and grids allow and solves the rest one by
    one), with the compiled kernels where the scheme has them: a fit's many solves repay
    loading them."""
    if not pairs:
        return []
    if task.inlet_fraction == "profile":
        # Each candidate law re-lifts its scenes' inlets first: nothing to march together.
        return [evaluate_scene(task, law, index, fraction, residuals)
                for law, index, fraction in pairs]
    start = time.perf_counter()
    scenes = [_scene_of(task, index, fraction) for _, index, fraction in pairs]
    try:
        with np.errstate(all="ignore"):
            solutions = solve_batch([(scene, law, task.solve_options[index]) for scene,
                                     (law, index, _) in zip(scenes, pairs, strict=True)],
                                    task.scheme, compiled=True)
    except (FloatingPointError, np.linalg.LinAlgError):
        return [evaluate_scene(task, law, index, fraction, residuals)
                for law, index, fraction in pairs]
    # Solve time is shared out evenly: the batch marched its problems together.
    seconds = (time.perf_counter() - start) / len(pairs)
    return [_outcome(task, scene, index, solution, seconds, residuals)
            for scene, (_, index, _), solution in zip(scenes, pairs, solutions, strict=True)]


def _worker_task() -> SceneTask:
    """The task of this worker process (set by :func:`init_worker`)."""
    if _WORKER_TASK is None:
        raise RuntimeError("not a fit's worker process: init_worker did not run")
    return _WORKER_TASK


def worker_evaluate_tasks(job: tuple[list[Pair], bool]) -> list[Outcome]:
    pairs, residuals = job
    return evaluate_tasks(_worker_task(), pairs, residuals)
