"""The driver: march a scheme from the inlet row down, and own masks and failure policy."""

from __future__ import annotations

import time

import numpy as np

from orientflow.laws import Law
from orientflow.scenes.scene import Scene
from orientflow.schemes.base import Scheme
from orientflow.schemes.explicit import Explicit, Heun
from orientflow.schemes.fsolve import ImplicitFsolve
from orientflow.schemes.implicit import CrankNicolson, Implicit
from orientflow.schemes.problem import RowProblem
from orientflow.schemes.spaces import RowCoefficients, choose_space
from orientflow.solution import Diagnostics, Solution
from orientflow.tensors import check_realisable

SCHEMES: dict[str, type[Scheme]] = {
    cls.name: cls for cls in (Explicit, Heun, Implicit, CrankNicolson, ImplicitFsolve)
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


class _Rows:
    """Row coefficients at fractional row positions, linearly interpolated in y."""

    def __init__(self, L: np.ndarray, u: np.ndarray, v: np.ndarray, v_threshold: float,
                 space) -> None:
        self.L, self.u, self.v, self.v_threshold, self.space = L, u, v, v_threshold, space

    def at(self, i: int, fraction: float) -> tuple[RowCoefficients, object]:
        if fraction == 0.0:
            L, u, v = self.L[i], self.u[i], self.v[i]
        else:
            L = (1.0 - fraction) * self.L[i] + fraction * self.L[i + 1]
            u = (1.0 - fraction) * self.u[i] + fraction * self.u[i + 1]
            v = (1.0 - fraction) * self.v[i] + fraction * self.v[i + 1]
        flowing = v > self.v_threshold
        inv_v = np.where(flowing, 1.0 / np.where(flowing, v, 1.0), 0.0)
        row = RowCoefficients(L=L, u=u, inv_v=inv_v, flowing=flowing)
        return row, self.space.prepare(row)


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
        check: compute the realisability check of the result (a few ms).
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
    kinematics = scene.kinematics(exact=exact_gradient)
    state_space = choose_space(kinematics, scene.A_inlet, space)
    ny, nx = scene.shape
    problem = RowProblem(state_space, law, scene.r_g, nx, scene.dx)
    v_threshold = v_min * float(np.max(scene.v))
    rows = _Rows(kinematics.L, scene.u, scene.v, v_threshold, state_space)
    stagnant = scene.v <= v_threshold
    failed = np.zeros((ny, nx), dtype=bool)
    diagnostics = Diagnostics(scheme=stepper.name, substeps=substeps,
                              space="planar" if state_space.m == 4 else "general")
    h = scene.dy / substeps

    states = np.empty((ny, nx, state_space.m))
    s = state_space.pack(scene.A_inlet)
    states[0] = s
    start = time.perf_counter()
    for i in range(ny - 1):
        new = rows.at(i, 0.0)
        for k in range(substeps):
            old, new = new, rows.at(i, (k + 1) / substeps)
            flowing = new[0].flowing
            courant = np.abs(new[0].u * new[0].inv_v).max(initial=0.0) * h / scene.dx
            diagnostics.max_courant = max(diagnostics.max_courant, float(courant))
            result = stepper.step(problem, s, old, new, h)
            diagnostics.newton_iterations += result.iterations
            diagnostics.newton_iterations_max = max(diagnostics.newton_iterations_max,
                                                    result.iterations)
            s_new = result.s
            s_new[~flowing] = s[~flowing]
            bad = ~np.all(np.isfinite(s_new), axis=1) | (
                np.abs(np.nan_to_num(s_new, nan=np.inf)).max(axis=1) > divergence_bound)
            if not result.converged or bad.any():
                column = int(np.argmax(bad)) if bad.any() else -1
                what = (result.message if not result.converged else
                        f"values diverged (non-finite or beyond {divergence_bound:g}) at "
                        f"{int(bad.sum())} node(s), first at column {column}")
                if on_failure == "raise":
                    raise SolverError(
                        f"scheme {stepper.name!r} failed stepping from row {i} to row {i + 1} "
                        f"(substep {k + 1} of {substeps}) of scene {scene.name!r}: {what}; "
                        "try scheme=implicit, more substeps, or on_failure=mask")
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
