"""One solve prepared, and marched row by row with the scheme's numpy ``step``.

:func:`set_up` prepares what both marches need (:class:`Setup`: the kinematics, the state
space, the row problem, the stagnant mask, the failure policy); :func:`march_numpy` marches
it with the scheme's numpy step, the reference the compiled kernels are tested against
(:mod:`orientflow.schemes.compiled_march`); :func:`finish` turns the states of either
march into the :class:`~orientflow.solution.Solution`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np

from orientflow.errors import ConfigError, SolverError
from orientflow.gradients import max_speed
from orientflow.kinematics import Kinematics, kinematics_of
from orientflow.laws.base import Law
from orientflow.scenes.scene import Scene
from orientflow.schemes.base import Scheme
from orientflow.schemes.closure_space import with_closure
from orientflow.schemes.options import SolveOptions
from orientflow.schemes.policy import FailurePolicy
from orientflow.schemes.problem import RowProblem
from orientflow.schemes.spaces import PreparedRow, RowCoefficients, Space, choose_space
from orientflow.solution import Diagnostics, Solution
from orientflow.tensors import REALISABILITY_TOLERANCE, Realisability, check_realisable

_Batch = TypeVar("_Batch")


def _take(batch: _Batch, index: int) -> _Batch:
    """The entry ``index`` of a dataclass whose array fields share leading axes."""
    # Filled through __dict__: a frozen dataclass's __init__ costs more than the views.
    entry = object.__new__(type(batch))
    entry.__dict__.update({name: value[index] if isinstance(value, np.ndarray) else value
                           for name, value in batch.__dict__.items()})
    return entry


# Grid rows whose coefficients are prepared together (the thesis grid's 119 in one go).
_CHUNK_ROWS = 128


class _Rows:
    """Row coefficients at the grid rows and at fractional positions between them.

    Coefficients are prepared vectorised: once for all grid rows, or, with substeps, once
    per grid row for all of its fractional positions (L, u, v interpolated linearly in y).
    """

    def __init__(self, L: np.ndarray, u: np.ndarray, v: np.ndarray, v_threshold: float,
                 problem: RowProblem, substeps: int, scheme: Scheme[Any] | None = None,
                 h: float = 0.0) -> None:
        self.L, self.u, self.v, self.v_threshold = L, u, v, v_threshold
        self.problem, self.substeps = problem, substeps
        self.scheme, self.h = scheme, h
        self._last: PreparedRow | None = None
        self._last_index = -1
        self._chunk: PreparedRow | None = None
        self._chunk_rows = range(0)

    def _prepare(self, L: np.ndarray, u: np.ndarray, v: np.ndarray, flowing: np.ndarray
                 ) -> PreparedRow:
        inv_v = np.where(flowing, 1.0 / np.where(flowing, v, 1.0), 0.0)
        row = RowCoefficients(L=L, u=u, inv_v=inv_v, flowing=flowing)
        data = (self.problem.prepare(row) if self.scheme is None
                else self.scheme.prepare(self.problem, row, self.h))
        return PreparedRow(row, data)

    def _grid_row(self, i: int) -> PreparedRow:
        # Grid rows are prepared in chunks: vectorised, with memory bounded on large grids.
        if i not in self._chunk_rows:
            self._chunk_rows = range(i, min(i + _CHUNK_ROWS, self.v.shape[0]))
            rows = slice(self._chunk_rows.start, self._chunk_rows.stop)
            self._chunk = self._prepare(self.L[rows], self.u[rows], self.v[rows],
                                        self.v[rows] > self.v_threshold)
        assert self._chunk is not None
        row, prepared = self._chunk
        k = i - self._chunk_rows.start
        return PreparedRow(_take(row, k), _take(prepared, k))

    def steps(self, i: int) -> list[PreparedRow]:
        """``substeps + 1`` prepared rows from grid row ``i`` to row ``i + 1``."""
        if self.substeps == 1:
            first = (self._last if self._last is not None and self._last_index == i
                     else self._grid_row(i))
            pairs = [first, self._grid_row(i + 1)]
            self._last, self._last_index = pairs[-1], i + 1
            return pairs
        f = np.linspace(0.0, 1.0, self.substeps + 1)
        L = (1.0 - f)[:, None, None, None] * self.L[i] + f[:, None, None, None] * self.L[i + 1]
        u = (1.0 - f)[:, None] * self.u[i] + f[:, None] * self.u[i + 1]
        v = (1.0 - f)[:, None] * self.v[i] + f[:, None] * self.v[i + 1]
        # Exact end points, so a grid row's coefficients do not depend on the substep count.
        L[0], L[-1], u[0], u[-1], v[0], v[-1] = (self.L[i], self.L[i + 1], self.u[i],
                                                 self.u[i + 1], self.v[i], self.v[i + 1])
        # A node stagnant at either end row is held through the whole interval, so it keeps
        # exactly the value of the row above (never stepped with a tiny interpolated v).
        flowing = v > self.v_threshold
        flowing[1:-1] &= flowing[0] & flowing[-1]
        row, prepared = self._prepare(L, u, v, flowing)
        return [PreparedRow(_take(row, k), _take(prepared, k))
                for k in range(self.substeps + 1)]


@dataclass
class Setup:
    """What a solve prepares before marching (shared by the numpy and compiled paths).

    Attributes:
        scene, law, stepper: the inputs.
        kinematics: the velocity gradients; u, v: the velocity the march uses ``(ny, nx)``
            (the gradient estimator's smoothed field), mm/s.
        space: the state space; problem: the row equations.
        constant_parameters: ``(lam, psi)`` of a law that does not depend on A, else None.
        v_threshold: speed (mm/s) at or below which a node is stagnant.
        stagnant, failed: ``(ny, nx)`` masks (failed: marked so far, the policy's).
        diagnostics: filled while marching; policy: the per-step failure tests.
        h: step in y, mm; options: the solve's options.
    """

    scene: Scene
    law: Law
    stepper: Scheme[Any]
    kinematics: Kinematics
    u: np.ndarray
    v: np.ndarray
    space: Space
    problem: RowProblem
    constant_parameters: tuple[float, float] | None
    v_threshold: float
    stagnant: np.ndarray
    diagnostics: Diagnostics
    policy: FailurePolicy
    h: float
    options: SolveOptions

    @property
    def failed(self) -> np.ndarray:
        return self.policy.failed

    @property
    def substeps(self) -> int:
        return self.options.substeps

    @property
    def on_failure(self) -> str:
        return self.options.on_failure

    @property
    def divergence_bound(self) -> float:
        return float(self.options.divergence_bound)

    @property
    def check(self) -> bool:
        return bool(self.options.check)


def solve_kinematics(scene: Scene, options: SolveOptions) -> Kinematics:
    """The kinematics a solve of ``scene`` with ``options`` marches with: the options' own
    (:attr:`SolveOptions.kinematics`, checked to be of the scene's grid), else computed from
    the scene (:func:`orientflow.kinematics.kinematics_of`)."""
    given = options.kinematics
    if given is None:
        return kinematics_of(scene, exact=options.exact_gradient, gradient=options.gradient)
    if given.L.shape[:2] != scene.shape:
        raise ConfigError(f"solve.kinematics are of a {given.L.shape[0]} x "
                          f"{given.L.shape[1]} grid, but scene {scene.name!r} has "
                          f"{scene.shape[0]} x {scene.shape[1]} nodes")
    return given


def march_velocity(scene: Scene, kinematics: Kinematics, options: SolveOptions
                   ) -> tuple[np.ndarray, np.ndarray, float]:
    """``(u, v, v_threshold)``: the velocity ``(ny, nx)`` in mm/s the march transports with
    (the estimator's smoothed field, so that the advection, the 1/v and the gradient
    describe one field) and the speed (mm/s) at or below which a node is stagnant."""
    u = scene.u if kinematics.u is None else kinematics.u
    v = scene.v if kinematics.v is None else kinematics.v
    noise = (kinematics.noise_level if options.velocity_noise is None
             else float(options.velocity_noise))
    return u, v, max(options.v_min * float(np.max(v)), options.stagnant_noise * noise)


def set_up(scene: Scene, law: Law, stepper: Scheme[Any], options: SolveOptions) -> Setup:
    """Prepare one solve (see :func:`solve` and :class:`SolveOptions`).

    Raises:
        SolverError: ``on_failure="raise"`` and a node exceeds ``max_courant``.
    """
    substeps, v_min, on_failure = options.substeps, options.v_min, options.on_failure
    max_courant, space = options.max_courant, options.space
    velocity_noise = options.velocity_noise
    kinematics = solve_kinematics(scene, options)
    u, v, v_threshold = march_velocity(scene, kinematics, options)
    noise = kinematics.noise_level if velocity_noise is None else float(velocity_noise)
    state_space = with_closure(choose_space(kinematics, scene.A_inlet, space), options.closure)
    ny, nx = scene.shape
    problem = RowProblem(state_space, law, scene.r_g, nx, scene.dx, L=kinematics.L)
    stagnant = v <= v_threshold
    failed = np.zeros((ny, nx), dtype=bool)
    diagnostics = Diagnostics(scheme=stepper.name, closure=options.closure, substeps=substeps,
                              space="planar" if state_space.m == 4 else "general")
    diagnostics.gradient = dict(kinematics.settings)
    diagnostics.velocity_noise_mm_s = noise
    diagnostics.velocity_noise_fraction = noise / max(max_speed(scene.u, scene.v),
                                                      np.finfo(float).tiny)
    diagnostics.stagnant_threshold_mm_s = v_threshold
    diagnostics.n_stagnant_below_noise = int(np.count_nonzero(
        stagnant & (v > v_min * float(np.max(v)))))
    h = scene.dy / substeps
    courant = np.abs(u) / np.where(stagnant, np.inf, v) * h / scene.dx
    diagnostics.max_courant = float(courant.max(initial=0.0))
    if max_courant is not None and diagnostics.max_courant > max_courant:
        beyond = courant > max_courant
        row, column = (int(k) for k in np.argwhere(beyond)[0])
        if on_failure == "raise":
            raise SolverError(
                f"scheme {stepper.name!r} on scene {scene.name!r}: the Courant number "
                f"{courant[row, column]:.3g} at row {row}, column {column} exceeds "
                f"max_courant={max_courant:g} ({int(beyond.sum())} node(s)); use more "
                "substeps, an implicit scheme, or on_failure='mask'")
        failed |= beyond
    policy = FailurePolicy(options, stepper.name, scene.name, problem, diagnostics, h,
                           stagnant, failed)
    return Setup(scene, law, stepper, kinematics, u, v, state_space, problem,
                 problem.constant_parameters, v_threshold, stagnant, diagnostics, policy, h,
                 options)


def march_numpy(setup: Setup) -> Solution:
    """March one prepared solve row by row with the scheme's numpy ``step``."""
    scene, stepper, substeps = setup.scene, setup.stepper, setup.substeps
    state_space, problem, diagnostics, h = setup.space, setup.problem, setup.diagnostics, setup.h
    ny, nx = scene.shape
    start = time.perf_counter()
    rows = _Rows(setup.kinematics.L, setup.u, setup.v, setup.v_threshold, problem, substeps,
                 stepper, h)
    states = np.empty((ny, nx, state_space.m))
    s = state_space.pack(scene.A_inlet)
    states[0] = s
    share = setup.policy.inlet(s)  # untrusted shares (FailurePolicy.step)
    state = stepper.init(problem, h)
    for i in range(ny - 1):
        steps = rows.steps(i)
        if substeps > 1 and i > 0:
            state = stepper.restart(problem, h, state)  # the interval's rows are new data
        for k in range(substeps):
            old, new = steps[k], steps[k + 1]
            flowing = new.coefficients.flowing
            problem.set_row(i, k / substeps)
            result, state = stepper.step(problem, s, old, new, h, state)
            diagnostics.newton_iterations += result.iterations
            diagnostics.newton_iterations_max = max(diagnostics.newton_iterations_max,
                                                    result.iterations)
            s_new = result.s
            if not flowing.all():
                np.copyto(s_new, s, where=~flowing[:, None])
            s, share = setup.policy.step(i, k, s, s_new, flowing, share,
                                         old.coefficients, new.coefficients,
                                         result.converged, result.message, result.column)
        share = setup.policy.row(i, share)
        states[i + 1] = s
    return finish(setup, states, time.perf_counter() - start)


def finish(setup: Setup, states: np.ndarray, march_seconds: float,
           compiled: bool = False) -> Solution:
    """The :class:`Solution` of a march: A from the packed ``states`` ``(ny, nx, m)``, masks,
    counts and (with ``check``) the realisability of the valid nodes.

    ``compiled``: unpack and check planar states with the compiled kernels (same checks).
    """
    diagnostics = setup.diagnostics
    diagnostics.wall_time_s = march_seconds
    valid = ~setup.stagnant & ~setup.failed
    diagnostics.n_stagnant = int(setup.stagnant.sum())
    diagnostics.n_invalid = int((~valid).sum())
    if compiled:
        # Imported here: the kernel module imports numba (about 0.5 s of CPU), which only a
        # compiled march (that has loaded it already) asks for.
        from orientflow.schemes.kernels import shared as kernels

        A = np.empty((*states.shape[:-1], 3, 3))
        kernels.planar_unpack(states.reshape(-1, 4), A.reshape(-1, 3, 3))
        if setup.check:
            failing, trace_error, smallest, largest = kernels.planar_realisability(
                states.reshape(-1, 4), valid.reshape(-1), REALISABILITY_TOLERANCE)
            diagnostics.realisability = Realisability(
                n_nodes=int(failing.size), n_failing=int(failing.sum()), max_asymmetry=0.0,
                max_trace_error=float(trace_error), min_eigenvalue=float(smallest),
                max_eigenvalue=float(largest), failing=failing)
    else:
        A = setup.space.unpack(states)
        if setup.check:
            diagnostics.realisability = check_realisable(A[valid])
    return Solution(A=A, valid=valid, stagnant=setup.stagnant, diagnostics=diagnostics,
                    scene_name=setup.scene.name, law=repr(setup.law), scheme=setup.stepper.name)
