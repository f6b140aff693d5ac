"""The driver: march a scheme from the inlet row down, and own masks and failure policy."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np

from orientflow.errors import ConfigError, SolverError
from orientflow.gradients import DEFAULT_GRADIENT, GradientEstimator, max_speed
from orientflow.kinematics import Kinematics
from orientflow.laws.base import Law
from orientflow.scenes.scene import Scene
from orientflow.schemes.base import Scheme
from orientflow.schemes.explicit import Explicit, Heun
from orientflow.schemes.fsolve import ImplicitFsolve
from orientflow.schemes.implicit import CrankNicolson, Implicit
from orientflow.schemes.linearised import CrankNicolsonLinear, ImplicitLinear
from orientflow.schemes.problem import RowProblem
from orientflow.schemes.semi_lagrangian import SemiLagrangian, departure_points, midpoint_guess
from orientflow.schemes.spaces import PreparedRow, RowCoefficients, Space, choose_space
from orientflow.solution import Diagnostics, Solution
from orientflow.tensors import REALISABILITY_TOLERANCE, Realisability, check_realisable

SCHEMES: dict[str, type[Scheme[Any]]] = {
    cls.name: cls for cls in (Explicit, Heun, Implicit, CrankNicolson, ImplicitFsolve,
                              ImplicitLinear, CrankNicolsonLinear, SemiLagrangian)
}




class _FailurePolicy:
    """The two per-step tests of :func:`solve` beyond divergence, under ``on_failure``.

    - A flowing node whose new state is not realisable (eigenvalue outside [0, 1], trace not
      1, to ``REALISABILITY_TOLERANCE``) is a failure: ``"raise"`` stops naming the row and
      column; ``"mask"`` holds it at the value above, marks it invalid and counts it.
    - Dependence: a flowing node whose departure point ``x_j - h u_j / v_j`` on the row above
      is nearest to an invalid node (failed, itself dependent, or stagnant) is marked
      invalid and counted, under either policy (it is not a failure of the step: its value
      is the march's, computed from data that cannot be trusted).  The nearest node is the
      one the characteristic through the node comes from, so the mark follows the
      characteristics downstream, as far as they carry the untrusted value, and does not
      spread sideways with the width of a scheme's stencil.
    """

    def __init__(self, on_failure: str, scheme: str, scene: str, substeps: int,
                 problem: RowProblem, diagnostics: Diagnostics) -> None:
        self.raise_ = on_failure == "raise"
        self.scheme, self.scene, self.substeps = scheme, scene, substeps
        self.problem, self.diagnostics = problem, diagnostics
        self.columns = np.arange(problem.nx)

    def non_realisable(self, s_new: np.ndarray, s_old: np.ndarray, flowing: np.ndarray,
                       row: int, substep: int = 0, inherited: np.ndarray | None = None
                       ) -> np.ndarray:
        """``(nx,)`` flowing nodes of ``s_new`` that are not realisable, held at ``s_old``.

        Nodes in ``inherited`` (already marked dependent) are held too but counted as
        dependent: they carry a failure from upstream (e.g. a non-realisable inlet node).
        """
        outside = self.problem.space.non_realisable(s_new, REALISABILITY_TOLERANCE) & flowing
        if not outside.any():
            return outside
        if inherited is not None and not self.raise_:
            s_new[outside & inherited] = s_old[outside & inherited]
            outside &= ~inherited
            if not outside.any():
                return outside
        column = int(np.argmax(outside))
        smallest, largest = self.problem.space.eigenvalue_range(s_new[column:column + 1])
        what = (f"{int(outside.sum())} node(s) not realisable, first at column {column} "
                f"(eigenvalues in [{smallest[0]:.3g}, {largest[0]:.3g}])")
        psi = np.broadcast_to(self.problem.parameters(s_old)[1], outside.shape)[column]
        why = (f"; the law gives psi = {psi:.3g} < 0 there, which drives the model itself "
               "out of the realisable set" if psi < 0 else "")
        if self.raise_:
            where = ("the inlet row" if row == 0 else
                     f"stepping from row {row - 1} to row {row} (substep {substep + 1} of "
                     f"{self.substeps})")
            # The realisable scheme helps only where the law keeps psi >= 0; below that the
            # law itself leaves the realisable set.
            remedy = ("a law with psi >= 0 (thesis eq. 3.20) or " if psi < 0 else
                      "scheme='semi_lagrangian' (realisable by construction for psi >= 0) or "
                      if self.scheme != "semi_lagrangian" else "")
            raise SolverError(
                f"scheme {self.scheme!r} returned a non-realisable tensor {where} at column "
                f"{column} of scene {self.scene!r}: {what}{why}; use {remedy}"
                "on_failure='mask'")
        self.diagnostics.non_realisable_nodes += int(outside.sum())
        if row not in self.diagnostics.failed_rows:
            self.diagnostics.failed_rows.append(row)
        if s_new is not s_old:
            s_new[outside] = s_old[outside]
        return outside

    def dependent(self, invalid_old: np.ndarray, row_old: RowCoefficients,
                  row_new: RowCoefficients, h: float, candidates: np.ndarray) -> np.ndarray:
        """``(nx,)`` candidate nodes whose departure point is nearest an invalid old node."""
        if not invalid_old.any():
            return np.zeros_like(candidates)
        courant = h / self.problem.dx
        u_v_new = row_new.u * row_new.inv_v
        foot = departure_points(row_old.u * row_old.inv_v, u_v_new,
                                midpoint_guess(u_v_new, courant), courant)
        nearest = np.rint(foot).astype(np.intp)
        dependent = invalid_old[nearest] & candidates
        self.diagnostics.dependent_nodes += int(dependent.sum())
        return dependent


def make_scheme(scheme: str | Scheme[Any], **options: Any) -> Scheme[Any]:
    """A scheme instance from its name (see ``SCHEMES``) and options, or the instance itself."""
    if isinstance(scheme, Scheme):
        return scheme
    if scheme not in SCHEMES:
        raise ConfigError(f"unknown scheme {scheme!r}; choose one of {sorted(SCHEMES)}")
    return SCHEMES[scheme](**options)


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


def solve(
    scene: Scene,
    law: Law,
    scheme: str | Scheme[Any] = "semi_lagrangian",
    *,
    substeps: int = 1,
    v_min: float = 1e-3,
    on_failure: str = "raise",
    exact_gradient: bool = False,
    gradient: str | GradientEstimator | None = DEFAULT_GRADIENT,
    stagnant_noise: float = 1.0,
    velocity_noise: float | None = None,
    space: str = "auto",
    divergence_bound: float = 10.0,
    max_courant: float | None = None,
    check: bool = True,
    compiled: bool | None = None,
    **scheme_options: Any,
) -> Solution:
    """March the steady orientation field of ``scene`` under ``law`` from the inlet row down.

    Args:
        scene: the input (grid, velocity, grain, inlet row).
        law: parameter law giving ``(lam, psi)``.
        scheme: a name in ``SCHEMES`` or a :class:`Scheme` instance; the default
            ``"semi_lagrangian"`` returns realisable tensors for any velocity field.
        substeps: steps per grid row; coefficients are interpolated linearly between rows.
        v_min: nodes with ``v <= max(v_min * max(v), stagnant_noise * noise level)`` are
            stagnant: never divided by, held at the value of the row above, and marked
            invalid (excluded from scores).  ``v`` is the velocity the march uses (after the
            gradient estimator's smoothing).
        on_failure: ``"raise"`` stops with :class:`SolverError` naming the row and column;
            ``"mask"`` holds the failed nodes at the value above, marks them invalid and
            goes on.  Either way no non-finite value is returned.
        exact_gradient: use the scene's exact velocity gradient (and raw ``u, v``) instead
            of estimating them.
        gradient: the velocity-gradient estimator (a name in
            :data:`orientflow.gradients.GRADIENT_ESTIMATORS` or an instance; None is plain
            finite differences).  Its smoothed ``u, v`` are also the ones the march advects
            with and divides by.  The default ``"auto"`` smooths only noisy fields.
        stagnant_noise: nodes whose downward velocity is below this many times the noise
            level of ``u, v`` are stagnant: there the speed, or its downward part, is not
            known from the data.  0 disables the rule.
        velocity_noise: the noise level of ``u, v`` (standard deviation per component,
            mm/s); None uses the scene's estimate (``scene.velocity_noise``).
        space: ``"auto"`` (planar when possible), ``"planar"`` or ``"general"``.
        divergence_bound: a component of A beyond this magnitude counts as divergence.
        max_courant: if set, a flowing node whose Courant number ``|u/v| h/dx`` (h the
            step, ``dy / substeps``) exceeds it is a failure under ``on_failure``: raise
            naming its row and column, or mark it invalid.  None (default) checks nothing:
            the damping of the psi term keeps the explicit schemes stable beyond their
            advective limit on many scenes, so the limit is the user's choice.
        check: compute the realisability check of the result (a few ms).
        compiled: march with the scheme's compiled kernels (True), with its numpy ``step``
            (False), or as ``ORIENTFLOW_NUMBA`` says (None; default ``auto``: compiled for
            marches big enough to repay loading them, see
            :mod:`orientflow.schemes.kernels`).  Both agree to round-off.
        **scheme_options: passed to the scheme (e.g. ``tol``, ``max_iterations``).

    Returns:
        The :class:`Solution`, A of shape ``(ny, nx, 3, 3)``.
    """
    if on_failure not in ("raise", "mask"):
        raise ConfigError(f"on_failure must be 'raise' or 'mask', got {on_failure!r}")
    if int(substeps) < 1:
        raise ConfigError(f"substeps must be a positive integer, got {substeps!r}")
    substeps = int(substeps)
    if not (isinstance(stagnant_noise, (int, float)) and stagnant_noise >= 0):
        raise ConfigError(f"stagnant_noise must be a number >= 0, got {stagnant_noise!r}")
    stepper = make_scheme(scheme, **scheme_options)
    options: dict[str, Any] = dict(
        substeps=substeps, v_min=v_min, on_failure=on_failure, exact_gradient=exact_gradient,
        gradient=gradient, stagnant_noise=stagnant_noise, velocity_noise=velocity_noise,
        space=space, divergence_bound=divergence_bound, max_courant=max_courant, check=check)
    from orientflow.schemes import batch

    work = scene.shape[0] * scene.shape[1] * substeps
    if batch.use_compiled(stepper, work, space, compiled):
        (outcome,) = batch.solve_batch([(scene, law)], stepper, compiled=True, **options)
        if isinstance(outcome, SolverError):
            raise outcome
        return outcome
    return march_numpy(set_up(scene, law, stepper, **options))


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
        stagnant, failed: ``(ny, nx)`` masks (failed: marked so far).
        diagnostics: filled while marching; policy: the per-step failure tests.
        h: step in y, mm; substeps, on_failure, divergence_bound, check: the options.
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
    failed: np.ndarray
    diagnostics: Diagnostics
    policy: _FailurePolicy
    h: float
    substeps: int
    on_failure: str
    divergence_bound: float
    check: bool


def _march_velocity(scene: Scene, kinematics: Any, v_min: float, stagnant_noise: float,
                    velocity_noise: float | None) -> tuple[np.ndarray, np.ndarray, float]:
    """``(u, v, v_threshold)``: the velocity the march transports with (the estimator's
    smoothed field, so that the advection, the 1/v and the gradient describe one field) and
    the speed (mm/s) at or below which a node is stagnant."""
    u = scene.u if kinematics.u is None else kinematics.u
    v = scene.v if kinematics.v is None else kinematics.v
    noise = kinematics.noise_level if velocity_noise is None else float(velocity_noise)
    return u, v, max(v_min * float(np.max(v)), stagnant_noise * noise)


def stagnant_nodes(scene: Scene, *, v_min: float = 1e-3, exact_gradient: bool = False,
                   gradient: str | GradientEstimator | None = DEFAULT_GRADIENT,
                   stagnant_noise: float = 1.0, velocity_noise: float | None = None,
                   **other_options: Any) -> np.ndarray:
    """The nodes ``(ny, nx)`` a solve of ``scene`` with these :func:`solve` options marks
    stagnant (not solved, invalid); they do not depend on the law.  Other options are
    accepted and ignored, so a solve's whole option dict can be passed."""
    kinematics = scene.kinematics(exact=exact_gradient, gradient=gradient)
    _, v, v_threshold = _march_velocity(scene, kinematics, v_min, stagnant_noise,
                                        velocity_noise)
    return np.asarray(v <= v_threshold)


def set_up(scene: Scene, law: Law, stepper: Scheme[Any], *, substeps: int = 1, v_min: float = 1e-3,
           on_failure: str = "raise", exact_gradient: bool = False,
           gradient: str | GradientEstimator | None = DEFAULT_GRADIENT,
           stagnant_noise: float = 1.0, velocity_noise: float | None = None,
           space: str = "auto", divergence_bound: float = 10.0,
           max_courant: float | None = None, check: bool = True) -> Setup:
    """Prepare one solve (see :func:`solve` for the arguments, validated there).

    Raises:
        SolverError: ``on_failure="raise"`` and a node exceeds ``max_courant``.
    """
    kinematics = scene.kinematics(exact=exact_gradient, gradient=gradient)
    u, v, v_threshold = _march_velocity(scene, kinematics, v_min, stagnant_noise,
                                        velocity_noise)
    noise = kinematics.noise_level if velocity_noise is None else float(velocity_noise)
    state_space = choose_space(kinematics, scene.A_inlet, space)
    ny, nx = scene.shape
    problem = RowProblem(state_space, law, scene.r_g, nx, scene.dx, L=kinematics.L)
    stagnant = v <= v_threshold
    failed = np.zeros((ny, nx), dtype=bool)
    diagnostics = Diagnostics(scheme=stepper.name, substeps=substeps,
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
    policy = _FailurePolicy(on_failure, stepper.name, scene.name, substeps, problem,
                            diagnostics)
    return Setup(scene, law, stepper, kinematics, u, v, state_space, problem,
                 problem.constant_parameters, v_threshold, stagnant, failed, diagnostics,
                 policy, h, substeps, on_failure, float(divergence_bound), bool(check))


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
    invalid = inlet_policy(setup, s)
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
            s, invalid = step_policy(setup, i, k, s, s_new, flowing, invalid,
                                     old.coefficients, new.coefficients, result.converged,
                                     result.message, result.column)
        invalid = row_policy(setup, i, invalid)
        states[i + 1] = s
    return finish(setup, states, time.perf_counter() - start)


def inlet_policy(setup: Setup, s: np.ndarray) -> np.ndarray:
    """Inlet nodes that are not realisable (e.g. the thesis lift's A33 < 0) fall under the
    policy like any other (raise naming the column, or marked with what they feed); returns
    the invalid nodes ``(nx,)`` of the inlet state, which the first step starts from."""
    setup.failed[0] |= setup.policy.non_realisable(s, s, flowing=~setup.stagnant[0], row=0)
    return setup.failed[0] | setup.stagnant[0]


def step_policy(setup: Setup, i: int, k: int, s: np.ndarray, s_new: np.ndarray,
                flowing: np.ndarray, invalid: np.ndarray, row_old: RowCoefficients,
                row_new: RowCoefficients, converged: bool = True, message: str = "",
                column: int = -1) -> tuple[np.ndarray, np.ndarray]:
    """The failure policy after one step from grid row ``i`` (substep ``k``): ``(s_new,
    invalid)`` with diverged nodes held (or raised), non-realisable nodes held (or raised),
    and the invalid nodes of the new state: failed, dependent (their characteristic comes
    from an invalid node of ``invalid``) or not flowing."""
    diagnostics, policy, h = setup.diagnostics, setup.policy, setup.h
    divergence_bound, nx = setup.divergence_bound, s.shape[0]
    largest = float(np.abs(s_new).max())
    # NaN fails the comparison, so only a suspect row pays for the per-node check.
    failed_here = np.zeros(nx, dtype=bool)
    if not (converged and largest <= divergence_bound):
        bad = ~np.all(np.isfinite(s_new), axis=1) | (
            np.abs(np.nan_to_num(s_new, nan=np.inf)).max(axis=1) > divergence_bound)
        if bad.any():
            column = int(np.argmax(bad))
            what = (f"values diverged (non-finite or beyond {divergence_bound:g}) at "
                    f"{int(bad.sum())} node(s), first at column {column}")
        else:
            what = f"{message}, worst at column {column}"
        if setup.on_failure == "raise":
            raise SolverError(
                f"scheme {setup.stepper.name!r} failed stepping from row {i} to row "
                f"{i + 1} (substep {k + 1} of {setup.substeps}) at column {column} of scene "
                f"{setup.scene.name!r}: {what}; try scheme='semi_lagrangian', more "
                "substeps, or on_failure='mask'")
        diagnostics.newton_failures += int(not converged)
        diagnostics.diverged_nodes += int(bad.sum())
        if i + 1 not in diagnostics.failed_rows:
            diagnostics.failed_rows.append(i + 1)
        hold = bad if converged else np.ones(nx, dtype=bool)
        s_new[hold] = s[hold]
        failed_here = hold & flowing
    dependent = policy.dependent(invalid, row_old, row_new, h, flowing & ~failed_here)
    failed_here |= policy.non_realisable(s_new, s, flowing & ~failed_here, row=i + 1,
                                         substep=k, inherited=dependent)
    failed_here |= dependent
    return s_new, failed_here | ~flowing


def row_policy(setup: Setup, i: int, invalid: np.ndarray) -> np.ndarray:
    """Mark the invalid flowing nodes of grid row ``i + 1`` failed; returns the invalid
    nodes the next step starts from (those marked before the march feed too)."""
    failed = setup.failed
    failed[i + 1] |= invalid & ~setup.stagnant[i + 1]
    return invalid | failed[i + 1]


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
        from orientflow.schemes import kernels_shared as kernels

        A = np.empty((*states.shape[:-1], 3, 3))
        kernels.planar_unpack(states.reshape(-1, 4), A.reshape(-1, 3, 3))
        if setup.check:
            failing, trace_error, smallest, largest = kernels.planar_realisability(
                states[valid], REALISABILITY_TOLERANCE)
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
