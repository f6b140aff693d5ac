"""The driver: march a scheme from the inlet row down, and own masks and failure policy."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from orientflow.laws import Law
from orientflow.scenes.scene import Scene
from orientflow.schemes.base import Scheme
from orientflow.schemes.explicit import Explicit, Heun
from orientflow.schemes.fsolve import ImplicitFsolve
from orientflow.schemes.implicit import CrankNicolson, Implicit
from orientflow.schemes.linearised import CrankNicolsonLinear, ImplicitLinear
from orientflow.schemes.problem import RowProblem
from orientflow.schemes.semi_lagrangian import SemiLagrangian
from orientflow.schemes.spaces import RowCoefficients, choose_space
from orientflow.solution import Diagnostics, Solution
from orientflow.tensors import Realisability, check_realisable

SCHEMES: dict[str, type[Scheme]] = {
    cls.name: cls for cls in (Explicit, Heun, Implicit, CrankNicolson, ImplicitFsolve,
                              ImplicitLinear, CrankNicolsonLinear, SemiLagrangian)
}


class SolverError(RuntimeError):
    """A march failed; the message names the scheme, the row and the column."""


def make_scheme(scheme: str | Scheme, **options) -> Scheme:
    """A scheme instance from its name (see ``SCHEMES``) and options, or the instance itself."""
    if isinstance(scheme, Scheme):
        return scheme
    if scheme not in SCHEMES:
        raise ValueError(f"unknown scheme {scheme!r}; choose one of {sorted(SCHEMES)}")
    return SCHEMES[scheme](**options)


def _take(batch, index):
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
                 problem: RowProblem, substeps: int, scheme: Scheme | None = None,
                 h: float = 0.0) -> None:
        self.L, self.u, self.v, self.v_threshold = L, u, v, v_threshold
        self.problem, self.substeps = problem, substeps
        self.scheme, self.h = scheme or Scheme(), h
        self._last, self._last_index = None, -1
        self._chunk, self._chunk_rows = None, range(0)

    def _prepare(self, L: np.ndarray, u: np.ndarray, v: np.ndarray, flowing: np.ndarray):
        inv_v = np.where(flowing, 1.0 / np.where(flowing, v, 1.0), 0.0)
        row = RowCoefficients(L=L, u=u, inv_v=inv_v, flowing=flowing)
        return row, self.scheme.prepare(self.problem, row, self.h)

    def _grid_row(self, i: int) -> tuple[RowCoefficients, object]:
        # Grid rows are prepared in chunks: vectorised, with memory bounded on large grids.
        if i not in self._chunk_rows:
            self._chunk_rows = range(i, min(i + _CHUNK_ROWS, self.v.shape[0]))
            rows = slice(self._chunk_rows.start, self._chunk_rows.stop)
            self._chunk = self._prepare(self.L[rows], self.u[rows], self.v[rows],
                                        self.v[rows] > self.v_threshold)
        row, prepared = self._chunk
        k = i - self._chunk_rows.start
        return _take(row, k), _take(prepared, k)

    def steps(self, i: int) -> list[tuple[RowCoefficients, object]]:
        """``substeps + 1`` (row, prepared) pairs from grid row ``i`` to row ``i + 1``."""
        if self.substeps == 1:
            first = self._last if self._last_index == i else self._grid_row(i)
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
        pairs = [(_take(row, k), _take(prepared, k)) for k in range(self.substeps + 1)]
        return pairs


def solve(
    scene: Scene,
    law: Law,
    scheme: str | Scheme = "implicit",
    *,
    substeps: int = 1,
    v_min: float = 1e-3,
    on_failure: str = "raise",
    exact_gradient: bool = False,
    space: str = "auto",
    divergence_bound: float = 10.0,
    max_courant: float | None = None,
    check: bool = True,
    compiled: bool | None = None,
    **scheme_options,
) -> Solution:
    """March the steady orientation field of ``scene`` under ``law`` from the inlet row down.

    Args:
        scene: the input (grid, velocity, grain, inlet row).
        law: parameter law giving ``(lam, psi)``.
        scheme: a name in ``SCHEMES`` or a :class:`Scheme` instance.
        substeps: steps per grid row; coefficients are interpolated linearly between rows.
        v_min: nodes with ``v <= v_min * max(v)`` are stagnant: never divided by, held at
            the value of the row above, and marked invalid (excluded from scores).
        on_failure: ``"raise"`` stops with :class:`SolverError` naming the row and column;
            ``"mask"`` holds the failed nodes at the value above, marks them invalid and
            goes on.  Either way no non-finite value is returned.
        exact_gradient: use the scene's exact velocity gradient instead of differences.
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
        raise ValueError(f"on_failure must be 'raise' or 'mask', got {on_failure!r}")
    if int(substeps) < 1:
        raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
    substeps = int(substeps)
    stepper = make_scheme(scheme, **scheme_options)
    options = dict(substeps=substeps, v_min=v_min, on_failure=on_failure,
                   exact_gradient=exact_gradient, space=space,
                   divergence_bound=divergence_bound, max_courant=max_courant, check=check)
    from orientflow.schemes import batch

    work = scene.shape[0] * scene.shape[1] * substeps
    if batch.use_compiled(stepper, work, space, compiled):
        (outcome,) = batch.solve_batch([(scene, law)], stepper, compiled=True, **options)
        if isinstance(outcome, SolverError):
            raise outcome
        return outcome
    return march_numpy(set_up(scene, law, stepper, **options))


def march_numpy(setup: Setup) -> Solution:
    """March one prepared solve row by row with the scheme's numpy ``step``."""
    scene, stepper, substeps = setup.scene, setup.stepper, setup.substeps
    divergence_bound = setup.divergence_bound
    start = time.perf_counter()
    state_space, diagnostics, h = setup.space, setup.diagnostics, setup.h
    ny, nx = scene.shape
    problem = RowProblem(state_space, setup.law, scene.r_g, nx, scene.dx)
    rows = _Rows(setup.kinematics.L, scene.u, scene.v, setup.v_threshold, problem, substeps,
                 stepper, h)
    states = np.empty((ny, nx, state_space.m))
    s = state_space.pack(scene.A_inlet)
    states[0] = s
    for i in range(ny - 1):
        steps = rows.steps(i)
        for k in range(substeps):
            old, new = steps[k], steps[k + 1]
            flowing = new[0].flowing
            result = stepper.step(problem, s, old, new, h)
            diagnostics.newton_iterations += result.iterations
            diagnostics.newton_iterations_max = max(diagnostics.newton_iterations_max,
                                                    result.iterations)
            s_new = result.s
            if not flowing.all():
                np.copyto(s_new, s, where=~flowing[:, None])
            largest = float(np.abs(s_new).max())
            # NaN fails the comparison, so only a suspect row pays for the per-node check.
            if result.converged and largest <= divergence_bound:
                s = s_new
                continue
            s = apply_failure_policy(setup, i, k, s, s_new, flowing, result.converged,
                                     result.message, result.column)
        states[i + 1] = s
    return finish(setup, states, time.perf_counter() - start)


@dataclass
class Setup:
    """What a solve prepares before marching (shared by the numpy and compiled paths).

    Attributes:
        scene, law, stepper: the inputs.
        kinematics: the scene's velocity gradients.
        space: the state space.
        constant_parameters: ``(lam, psi)`` of a law that does not depend on A, else None.
        v_threshold: speed (mm/s) at or below which a node is stagnant.
        stagnant, failed: ``(ny, nx)`` masks (failed: nodes beyond ``max_courant`` so far).
        diagnostics: filled while marching.
        h: step in y, mm; substeps, on_failure, divergence_bound, check: the options.
    """

    scene: Scene
    law: Law
    stepper: Scheme
    kinematics: object
    space: object
    constant_parameters: tuple[float, float] | None
    v_threshold: float
    stagnant: np.ndarray
    failed: np.ndarray
    diagnostics: Diagnostics
    h: float
    substeps: int
    on_failure: str
    divergence_bound: float
    check: bool


def set_up(scene: Scene, law: Law, stepper: Scheme, *, substeps: int = 1, v_min: float = 1e-3,
           on_failure: str = "raise", exact_gradient: bool = False, space: str = "auto",
           divergence_bound: float = 10.0, max_courant: float | None = None,
           check: bool = True) -> Setup:
    """Validate the options and prepare one solve (see :func:`solve` for the arguments).

    Raises:
        SolverError: ``on_failure="raise"`` and a node exceeds ``max_courant``.
    """
    if on_failure not in ("raise", "mask"):
        raise ValueError(f"on_failure must be 'raise' or 'mask', got {on_failure!r}")
    if int(substeps) < 1:
        raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
    substeps = int(substeps)
    kinematics = scene.kinematics(exact=exact_gradient)
    state_space = choose_space(kinematics, scene.A_inlet, space)
    ny, nx = scene.shape
    constant_parameters = None
    if not law.depends_on_A:  # as RowProblem does: one evaluation, at the isotropic state
        lam, psi = law(scene.r_g, state_space.unpack(state_space.isotropic))
        constant_parameters = (float(lam), float(psi))
    v_threshold = v_min * float(np.max(scene.v))
    stagnant = scene.v <= v_threshold
    failed = np.zeros((ny, nx), dtype=bool)
    diagnostics = Diagnostics(scheme=stepper.name, substeps=substeps,
                              space="planar" if state_space.m == 4 else "general")
    h = scene.dy / substeps
    courant = np.abs(scene.u) / np.where(stagnant, np.inf, scene.v) * h / scene.dx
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
    return Setup(scene, law, stepper, kinematics, state_space, constant_parameters,
                 v_threshold, stagnant, failed, diagnostics, h, substeps, on_failure,
                 float(divergence_bound), bool(check))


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
        from orientflow.schemes import kernels

        A = np.empty((*states.shape[:-1], 3, 3))
        kernels.planar_unpack(states.reshape(-1, 4), A.reshape(-1, 3, 3))
        if setup.check:
            failing, trace_error, smallest, largest = kernels.planar_realisability(
                states[valid], 1e-8)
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


def apply_failure_policy(setup: Setup, i: int, k: int, s: np.ndarray, s_new: np.ndarray,
                         flowing: np.ndarray, converged: bool, message: str = "",
                         column: int = -1) -> np.ndarray:
    """The row after a suspect step from grid row ``i`` (substep ``k``): ``s_new`` ``(nx, m)``
    with its diverged nodes (non-finite or beyond the bound; all nodes if the solve did not
    converge) held at ``s`` and marked failed, recorded in the diagnostics.

    Raises:
        SolverError: with ``on_failure="raise"``, naming the row and column.
    """
    bound, diagnostics = setup.divergence_bound, setup.diagnostics
    bad = ~np.all(np.isfinite(s_new), axis=1) | (
        np.abs(np.nan_to_num(s_new, nan=np.inf)).max(axis=1) > bound)
    if bad.any():
        column = int(np.argmax(bad))
        what = (f"values diverged (non-finite or beyond {bound:g}) at "
                f"{int(bad.sum())} node(s), first at column {column}")
    else:
        what = f"{message}, worst at column {column}"
    if setup.on_failure == "raise":
        raise SolverError(
            f"scheme {setup.stepper.name!r} failed stepping from row {i} to row {i + 1} "
            f"(substep {k + 1} of {setup.substeps}) at column {column} of scene "
            f"{setup.scene.name!r}: {what}; try scheme='implicit', more substeps, "
            "or on_failure='mask'")
    diagnostics.newton_failures += int(not converged)
    diagnostics.diverged_nodes += int(bad.sum())
    if i + 1 not in diagnostics.failed_rows:
        diagnostics.failed_rows.append(i + 1)
    hold = bad if converged else np.ones(s_new.shape[0], dtype=bool)
    s_new[hold] = s[hold]
    setup.failed[i + 1] |= hold & flowing
    return s_new
