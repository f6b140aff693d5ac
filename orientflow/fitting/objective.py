"""The objective of a fit (:class:`FitObjective`) and the worker pool that evaluates it
(the evaluations themselves: :mod:`orientflow.fitting.evaluation`).

Everything that does not depend on the parameters is prepared once per scene: the cut to the
rows that can reach the analysis window (``window.fitting_scene``), the kinematics (cached on the
scene), the scored-node count and the failure penalty.  An evaluation that fails on a scene
(solver failure, non-finite score, non-realisable A, a law that rejects the parameters) gets a
finite penalty for that scene, is counted, logged and recorded in the history, and never stops
the fit.  ``num_workers > 1`` solves the (candidate, scene) pairs of a batch in parallel
processes; results are collected in order, so histories do not depend on the worker count.
"""

from __future__ import annotations

import logging
import os
import time
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from orientflow.errors import ConfigError
from orientflow.fitting.evaluation import (
    Outcome,
    Pair,
    SceneTask,
    evaluate_tasks,
    init_worker,
    worker_evaluate_tasks,
)
from orientflow.fitting.inlet import has_lifted_inlet, lifted_fraction
from orientflow.fitting.residuals import residual_difference
from orientflow.fitting.status import (
    CONSTRAINT_VIOLATED,
    LAW_REJECTED,
    OK,
    STATUS_NAMES,
)
from orientflow.laws.base import Law
from orientflow.lifetime import start_pool, worker_loss
from orientflow.scenes.scene import Scene
from orientflow.schemes.march import stagnant_nodes
from orientflow.schemes.options import SolveOptions, solve_arguments
from orientflow.scores import score
from orientflow.solution import Diagnostics, Solution

log = logging.getLogger(__name__)

# Largest possible value per scored node: Err adds |d_theta|/(2 pi) <= 1/4 (axial wrap) and
# |d_zeta| <= 1; E_A of realisable 2D trace-1 tensors is <= sqrt(2) / (1/sqrt(2)) = 2.
WORST_PER_NODE = {"err": 1.25, "e_a": 2.0}
# The residual of a failed scene, per entry (times 1 + severity): its two per node then cost
# more than the worst a solve can give (Err: 0.25^2 + 1^2; E_A: a norm of at most 2).
FAILED_RESIDUAL = {"err": 1.0, "e_a": 2.0}
# A law giving NaN has an infinite eq. 3.20 excess; its residual is capped here (in units
# of lam and psi, far beyond any bounded law's) so that the sum of squares stays finite.
MAX_CONSTRAINT_EXCESS = 1e3
# Solves remembered, in evaluations' worth: enough for a Jacobian and the steps after it.
SOLVE_MEMORY = 4


def _one_scheme(arguments: list[tuple[Any, SolveOptions]]) -> tuple[Any, list[SolveOptions]]:
    """The one scheme of a fit's ``(scheme, options)`` per scene, and the options."""
    schemes = {repr(scheme) for scheme, _ in arguments}
    if len(schemes) > 1:
        raise ConfigError(f"a fit solves every scene with one scheme, got {sorted(schemes)}")
    return (arguments[0][0] if arguments else None), [options for _, options in arguments]


def fraction_name(scene: Scene) -> str:
    """``f_inlet[<scene name>]``: the name of ``scene``'s inlet fraction in a fit."""
    return f"f_inlet[{scene.name}]"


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
                 reduce: str, solve_options: Sequence[SolveOptions | Mapping[str, Any]],
                 constraints: str,
                 constraint_weight: float, failure_penalty: float | None,
                 num_workers: int, progress_interval_s: float | None,
                 representation: str = "T", inlet_fraction: str = "fixed",
                 scheme: Any = None) -> None:
        self.scenes, self.law, self.objective, self.reduce = scenes, law, objective, reduce
        self.names = list(law.parameters)
        self.free_index = np.array([self.names.index(name) for name in free], dtype=int)
        self.base = law.vector()
        self.constraints, self.constraint_weight = constraints, float(constraint_weight)
        # Each scene's options typed once (SolveOptions, or solve's keyword arguments).
        scheme, typed = _one_scheme([solve_arguments(o, scheme) for o in solve_options])
        self.task = SceneTask(scenes, typed, objective, representation, inlet_fraction,
                              scheme)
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
        # The residual vector's tail: one entry per part of eq. 3.20 and sample (with
        # constraints), then the law's own penalty.
        self.n_constraint_residuals = (law.eq320_excesses(self.r_g_values).size
                                       if constraints != "none" else 0)
        self.scored_masks: list[np.ndarray] = []
        self.worst = np.array([self._worst_value(scene, options)
                               for scene, options in zip(scenes, typed, strict=True)])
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
        return np.concatenate([self.base[self.free_index],
                               [lifted_fraction(self.scenes[index])
                                for index in self.fraction_scenes]])

    def _worst_value(self, scene: Scene, solve_options: SolveOptions) -> float:
        """The largest value the objective can take on ``scene`` (a realisable solution);
        records the nodes it can score in ``scored_masks``."""
        # Score an isotropic field on the nodes a solve marks valid, to let the scores module
        # count the nodes it would score.  Valid is what the march decides (its smoothed
        # velocity and noise threshold; a fit's failed node fails the evaluation), not a
        # threshold on the raw velocity: that one dropped slow nodes every solve scores.
        flowing = ~stagnant_nodes(scene, solve_options)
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
                self.num_workers, initializer=init_worker, initargs=(self.task, os.getpid())))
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

    def residual_maps(self, Z: np.ndarray) -> list[list[Any]]:
        """Residual maps ``[k][scene]`` ``(ny, nx, 2)`` (NaN off the scored nodes; None where
        the solve fails, leaves the realisable set or scores non-finite) of the free vectors
        ``Z`` ``(k, n_free)``, each scene's inlet lifted with its fraction from ``z``.  All
        solves march as one batch (through the pool when there is one), and a solve the
        fit made is remembered, not repeated.  Not recorded in the history (for diagnostics
        such as the Jacobian of the local uncertainty)."""
        n_scenes = len(self.scenes)
        pairs = [(self.law.with_vector(self.full_vector(z)), index, fraction)
                 for z in np.atleast_2d(Z) for index, fraction in enumerate(self.fractions(z))]
        outcomes = self._solve_pairs(pairs, residuals=True)
        maps = [outcome.residuals if outcome.status == OK else None for outcome in outcomes]
        return [maps[k:k + n_scenes] for k in range(0, len(maps), n_scenes)]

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
            with worker_loss(f"evaluating law {self.law.name}"):
                solved = [outcome for chunk in self.pool.map(worker_evaluate_tasks, chunks)
                          for outcome in chunk]
        else:
            solved = evaluate_tasks(self.task, new, residuals)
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
        FAILED_RESIDUAL[objective]``, more than any solve can give.  Then, with
        ``constraints``, ``n_constraint_residuals`` residuals: each part of eq. 3.20 on each
        sample (:meth:`~orientflow.laws.base.Law.eq320_excesses`) times ``constraint_weight``
        and the square root of the sum of squares of a candidate failing everywhere (a
        smooth penalty); last, one residual whose square is the law's own penalty (e.g. a
        spline's smoothness).
        """
        return self._evaluate(np.atleast_2d(Z), residuals=True)

    def _evaluate(self, Z: np.ndarray, residuals: bool) -> tuple[np.ndarray, np.ndarray]:
        n_scenes = len(self.scenes)
        laws: list[Law | None] = []
        violations = np.zeros(len(Z))
        excesses = np.zeros((len(Z), self.n_constraint_residuals))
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
                parts = law.eq320_excesses(self.r_g_values)
                # eq320_violation's value, from the parts computed once.
                violations[k] = float(parts.sum(axis=1).max(initial=0.0))
                excesses[k] = parts.ravel()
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
                                                     excesses[k], own))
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
        the penalty entries at the end plainly."""
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        tail = self.n_constraint_residuals + 1
        pairs = residual_difference(self.objective,
                                    a[..., :-tail].reshape(*a.shape[:-1], -1, 2),
                                    b[..., :-tail].reshape(*b.shape[:-1], -1, 2))
        return np.concatenate([pairs.reshape(*pairs.shape[:-2], -1),
                               a[..., -tail:] - b[..., -tail:]], axis=-1)

    def _residual_vector(self, maps: list[np.ndarray | None], failed: np.ndarray,
                         severity: np.ndarray, excesses: np.ndarray, own: float) -> np.ndarray:
        """One candidate's residual vector (see :meth:`evaluate_residuals`); ``excesses``:
        its eq. 3.20 parts (:meth:`~orientflow.laws.base.Law.eq320_excesses`, flattened)."""
        parts = []
        for index, mask in enumerate(self.scored_masks):
            n = 2 * int(mask.sum())
            residual_map = maps[index]
            if failed[index] or residual_map is None:
                parts.append(np.full(n, (1.0 + severity[index])
                                     * FAILED_RESIDUAL[self.objective]))
                continue
            part = np.nan_to_num(residual_map[mask].ravel(), nan=0.0)
            if self.objective == "e_a":
                part = part / np.sqrt(max(n // 2, 1))
            parts.append(part)
        parts.append(self._penalty_tail(excesses, own))
        return np.concatenate(parts)

    def _penalty_tail(self, excesses: np.ndarray, own: float) -> np.ndarray:
        """The residual vector's tail ``(n_constraint_residuals + 1,)`` from a law's eq. 3.20
        parts (flattened) and its own penalty."""
        # eq. 3.20 as smooth penalties: one residual per part of the constraint and sample,
        # proportional to how far it is exceeded (scale: constraint_scale).  One residual per
        # part, not their maximum: where two parts are active at once (lam at 1 and psi at
        # 0), the linearised residuals hold both and a step slides along their edge; a
        # single maximum holds one, the step crosses the other and the trust region shrinks.
        return np.concatenate([
            self.constraint_scale * np.minimum(excesses, MAX_CONSTRAINT_EXCESS),
            [np.sqrt(max(own, 0.0))]])

    def penalty_residuals(self, z: np.ndarray) -> np.ndarray:
        """The penalty entries at the end of :meth:`evaluate_residuals`' vector at the free
        vector ``z``, ``(n_constraint_residuals + 1,)`` (no solve; the local uncertainty
        takes them from here, so that it holds the penalties exactly as the fit does)."""
        law = self.law.with_vector(self.full_vector(z))
        excesses = (law.eq320_excesses(self.r_g_values).ravel() if self.constraints != "none"
                    else np.zeros(0))
        return self._penalty_tail(excesses, law.penalty())

    @property
    def constraint_scale(self) -> float:
        """The eq. 3.20 residual of :meth:`evaluate_residuals` per unit of violation (0
        without ``constraints``): a smooth penalty, a residual proportional to the violation,
        scaled so that a violation of ``1 / constraint_weight`` costs the sum of squares of
        a candidate that fails on every scene (as in the objective, where the penalty is
        linear: a kink least squares cannot slide along)."""
        if self.constraints == "none":
            return 0.0
        worst_cost = 0.0
        for mask in self.scored_masks:
            n = 2 * int(mask.sum())
            worst_cost += n * FAILED_RESIDUAL[self.objective] ** 2 / (
                max(n // 2, 1) if self.objective == "e_a" else 1)
        return float(np.sqrt(worst_cost) * self.constraint_weight)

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
            n = min(objective.size, len(self.rows["constraint_violation"]))
            best = int(np.argmin(objective[:n])) if n else -1
            label = (self.value_label(objective[best], self.rows["constraint_violation"][best])
                     if n else "none yet")
            log.info("fit: %d evaluations, best %s, %d failures, %.1f s elapsed",
                     objective.size, label, self.n_failures, now - self.start)

    def value_label(self, value: float, violation: float) -> str:
        """An objective ``value`` named for the log, e.g. ``"mean err 131.7"``; when the
        candidate's eq. 3.20 ``violation`` was penalised, the name says the penalty is in it
        (else a candidate outside the constraints reads as a larger Err)."""
        name = f"{self.reduce} {self.objective}"
        if self.constraints != "none" and violation > 0:
            name += " with the eq. 3.20 penalty"
        return f"{name} {value:.6g}"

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

