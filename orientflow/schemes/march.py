"""The driver of the march: :func:`solve_batch` solves many problems, :func:`solve` one.

:func:`solve_batch` prepares every ``(scene, law)`` problem
(:func:`~orientflow.schemes.numpy_march.set_up`), then marches the problems whose scheme
names compiled code (``Scheme.kernel``) on the planar space and that share ``(ny, nx,
substeps)`` together in one compiled march
(:func:`~orientflow.schemes.compiled_march.march_compiled`), and every other problem alone
with the scheme's numpy step (:func:`~orientflow.schemes.numpy_march.march_numpy`).  Each
problem's nodes see exactly the arithmetic of a separate solve, so a batch is bit-identical
to separate solves (tested).  :func:`solve` is the batch driver on one problem.  The failure
policy is :mod:`orientflow.schemes.policy`, the options :mod:`orientflow.schemes.options`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from orientflow.errors import SolverError
from orientflow.laws.base import Law
from orientflow.scenes.scene import Scene
from orientflow.schemes import kernels
from orientflow.schemes.base import Scheme
from orientflow.schemes.compiled_march import fused_law, march_compiled
from orientflow.schemes.numpy_march import (
    Setup,
    march_numpy,
    march_velocity,
    set_up,
    solve_kinematics,
)
from orientflow.schemes.options import SolveOptions
from orientflow.schemes.registry import make_scheme
from orientflow.schemes.spaces import PlanarSpace
from orientflow.solution import Solution

Problem = tuple[Scene, Law] | tuple[Scene, Law, dict[str, Any] | SolveOptions]
DEFAULT_SCHEME = "semi_lagrangian"


def has_compiled_step(stepper: Scheme) -> bool:
    """Whether ``stepper``'s class names compiled code (asking imports nothing)."""
    return type(stepper).kernel is not None


def solve(scene: Scene, law: Law, scheme: str | Scheme[Any] = DEFAULT_SCHEME,
          options: SolveOptions | None = None, **overrides: Any) -> Solution:
    """March the steady orientation field of ``scene`` under ``law`` from the inlet row down.

    Args:
        scene: the input (grid, velocity, grain, inlet row).
        law: parameter law giving ``(lam, psi)``.
        scheme: a name in ``SCHEMES`` (with its default settings) or a :class:`Scheme`
            instance (its settings, e.g. ``CrankNicolsonLinear(x_order=4)``); the default
            ``"semi_lagrangian"`` returns realisable tensors for any velocity field.
        options: how to march (:class:`~orientflow.schemes.options.SolveOptions`; None: the
            defaults).
        **overrides: fields of ``options`` to replace (``substeps=4``); anything that is not
            a field is refused.

    Returns:
        The :class:`Solution`, A of shape ``(ny, nx, 3, 3)``.

    Raises:
        ConfigError: an unknown or invalid option, or an unknown scheme.
        SolverError: ``on_failure="raise"`` and a step failed.
    """
    (outcome,) = solve_batch([(scene, law)], scheme, options, **overrides)
    if isinstance(outcome, SolverError):
        raise outcome
    return outcome


def stagnant_nodes(scene: Scene, options: SolveOptions | None = None, **overrides: Any
                   ) -> np.ndarray:
    """The nodes ``(ny, nx)`` that a solve of ``scene`` with these options marks stagnant
    (not solved, invalid); they do not depend on the law or the scheme, so a problem's
    ``"scheme"`` key among ``overrides`` is ignored."""
    overrides.pop("scheme", None)
    chosen = SolveOptions.of(options, **overrides)
    _, v, v_threshold = march_velocity(scene, solve_kinematics(scene, chosen), chosen)
    return np.asarray(v <= v_threshold)


def solve_batch(problems: Sequence[Problem], scheme: str | Scheme | None = None,
                options: SolveOptions | None = None, **overrides: Any
                ) -> list[Solution | SolverError]:
    """Solve every ``(scene, law[, own])`` problem with ``scheme`` and ``options``.

    Args:
        problems: the problems; a problem's ``own`` mapping overrides, for that problem,
            fields of ``options`` and (key ``"scheme"``) the scheme; an ``own``
            :class:`SolveOptions` replaces ``options`` for that problem (its ``compiled``
            aside: one decision for the batch).
        scheme: a name in ``SCHEMES`` or a :class:`Scheme` instance, shared by all (None:
            the default of :func:`orientflow.solve`).
        options: the :class:`SolveOptions` of every problem (None: the defaults);
            ``compiled`` True or False uses the compiled kernels (where the scheme has them)
            or not, None decides by :func:`orientflow.schemes.kernels.wanted` on each
            group's size.
        **overrides: fields of ``options`` to replace.

    Returns:
        One entry per problem, in order: its :class:`Solution`, or the :class:`SolverError`
        that stopped it (``on_failure="raise"``); a failing problem never stops the others.
    """
    if scheme is None:
        scheme = DEFAULT_SCHEME
    shared = SolveOptions.of(options, **overrides)
    compiled = shared.compiled
    results: list[Solution | SolverError | None] = [None] * len(problems)
    groups: dict[tuple, list[tuple[int, Setup]]] = {}
    steppers: dict[tuple, Scheme] = {}
    for index, problem in enumerate(problems):
        scene, law = problem[0], problem[1]
        own = problem[2] if len(problem) > 2 else {}
        if isinstance(own, SolveOptions):  # the problem's own options, whole
            stepper, solve_options = make_scheme(scheme), own
        else:
            own = dict(own)
            stepper = make_scheme(own.pop("scheme", scheme))
            own.pop("compiled", None)  # one decision for the whole batch
            solve_options = SolveOptions.of(shared, **own)
        # Steppers of one class and settings are interchangeable: march them together.
        key = (type(stepper), repr(sorted(stepper.options().items())))
        stepper = steppers.setdefault(key, stepper)
        try:
            setup = set_up(scene, law, stepper, solve_options)
        except SolverError as error:
            results[index] = error
            continue
        # The kernels are the quadratic closure's: another closure marches with numpy.
        if (not has_compiled_step(stepper) or not isinstance(setup.space, PlanarSpace)
                or solve_options.closure != "quadratic"):
            results[index] = _solve_one(setup)
            continue
        # Laws that need no Python (constant, or compiled) march apart, in the fused
        # compiled loop: the same kernels inlined there round differently in the last bit
        # than called stepwise.
        groups.setdefault((key, scene.shape, setup.substeps, fused_law(setup)), []).append(
            (index, setup))
    for (_, shape, substeps, _), members in groups.items():
        stepper = members[0][1].stepper
        work = len(members) * shape[0] * shape[1] * substeps
        kernel = stepper.compiled_step() if kernels.wanted(work, compiled) else None
        if kernel is None:
            for index, setup in members:
                results[index] = _solve_one(setup)
            continue
        outcomes = march_compiled([setup for _, setup in members], kernel)
        for (index, _), outcome in zip(members, outcomes, strict=True):
            results[index] = outcome
    solved: list[Solution | SolverError] = []
    for index, result in enumerate(results):
        if result is None:
            raise RuntimeError(f"solve_batch: problem {index} was not solved")
        solved.append(result)
    return solved


def _solve_one(setup: Setup) -> Solution | SolverError:
    try:
        return march_numpy(setup)
    except SolverError as error:
        return error
