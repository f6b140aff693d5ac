"""The driver: march a scheme from the inlet row down, and own masks and failure policy."""

from __future__ import annotations

import time

import numpy as np

from orientflow.errors import ConfigError, SolverError
from orientflow.laws import Law
from orientflow.scenes.scene import Scene
from orientflow.schemes.base import Scheme
from orientflow.schemes.explicit import Explicit, Heun
from orientflow.schemes.fsolve import ImplicitFsolve
from orientflow.schemes.implicit import CrankNicolson, Implicit
from orientflow.schemes.linearised import CrankNicolsonLinear, ImplicitLinear
from orientflow.schemes.problem import RowProblem
from orientflow.schemes.spaces import RowCoefficients, choose_space
from orientflow.solution import Diagnostics, Solution
from orientflow.tensors import check_realisable

SCHEMES: dict[str, type[Scheme]] = {
    cls.name: cls for cls in (Explicit, Heun, Implicit, CrankNicolson, ImplicitFsolve,
                              ImplicitLinear, CrankNicolsonLinear)
}


def make_scheme(scheme: str | Scheme, **options) -> Scheme:
    """A scheme instance from its name (see ``SCHEMES``) and options, or the instance itself."""
    if isinstance(scheme, Scheme):
        return scheme
    if scheme not in SCHEMES:
        raise ConfigError(f"unknown scheme {scheme!r}; choose one of {sorted(SCHEMES)}")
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
                 problem: RowProblem, substeps: int) -> None:
        self.L, self.u, self.v, self.v_threshold = L, u, v, v_threshold
        self.problem, self.substeps = problem, substeps
        self._last, self._last_index = None, -1
        self._chunk, self._chunk_rows = None, range(0)

    def _prepare(self, L: np.ndarray, u: np.ndarray, v: np.ndarray, flowing: np.ndarray):
        inv_v = np.where(flowing, 1.0 / np.where(flowing, v, 1.0), 0.0)
        row = RowCoefficients(L=L, u=u, inv_v=inv_v, flowing=flowing)
        return row, self.problem.prepare(row)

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
        **scheme_options: passed to the scheme (e.g. ``tol``, ``max_iterations``).

    Returns:
        The :class:`Solution`, A of shape ``(ny, nx, 3, 3)``.
    """
    if on_failure not in ("raise", "mask"):
        raise ConfigError(f"on_failure must be 'raise' or 'mask', got {on_failure!r}")
    if int(substeps) < 1:
        raise ConfigError(f"substeps must be a positive integer, got {substeps!r}")
    substeps = int(substeps)
    stepper = make_scheme(scheme, **scheme_options)
    kinematics = scene.kinematics(exact=exact_gradient)
    state_space = choose_space(kinematics, scene.A_inlet, space)
    ny, nx = scene.shape
    start = time.perf_counter()
    problem = RowProblem(state_space, law, scene.r_g, nx, scene.dx)
    v_threshold = v_min * float(np.max(scene.v))
    rows = _Rows(kinematics.L, scene.u, scene.v, v_threshold, problem, substeps)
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
            bad = ~np.all(np.isfinite(s_new), axis=1) | (
                np.abs(np.nan_to_num(s_new, nan=np.inf)).max(axis=1) > divergence_bound)
            if bad.any():
                column = int(np.argmax(bad))
                what = (f"values diverged (non-finite or beyond {divergence_bound:g}) at "
                        f"{int(bad.sum())} node(s), first at column {column}")
            else:
                column = result.column
                what = f"{result.message}, worst at column {column}"
            if on_failure == "raise":
                raise SolverError(
                    f"scheme {stepper.name!r} failed stepping from row {i} to row {i + 1} "
                    f"(substep {k + 1} of {substeps}) at column {column} of scene "
                    f"{scene.name!r}: {what}; try scheme='implicit', more substeps, "
                    "or on_failure='mask'")
            diagnostics.newton_failures += int(not result.converged)
            diagnostics.diverged_nodes += int(bad.sum())
            if i + 1 not in diagnostics.failed_rows:
                diagnostics.failed_rows.append(i + 1)
            hold = bad if result.converged else np.ones(nx, dtype=bool)
            s_new[hold] = s[hold]
            failed[i + 1] |= hold & flowing
            s = s_new
        states[i + 1] = s
    diagnostics.wall_time_s = time.perf_counter() - start

    A = state_space.unpack(states)
    valid = ~stagnant & ~failed
    diagnostics.n_stagnant = int(stagnant.sum())
    diagnostics.n_invalid = int((~valid).sum())
    if check:
        diagnostics.realisability = check_realisable(A[valid])
    return Solution(A=A, valid=valid, stagnant=stagnant, diagnostics=diagnostics,
                    scene_name=scene.name, law=repr(law), scheme=stepper.name)
