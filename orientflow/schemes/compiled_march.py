"""The compiled march: prepared problems of one grid shape marched together.

:func:`march_compiled` stacks the problems (:class:`~orientflow.schemes.numpy_march.Setup`)
along a leading batch axis and marches them in one row loop with a scheme's compiled step
(:class:`~orientflow.schemes.kernels.CompiledStep`): one kernel call per stage for all of
them.  A law that depends on A is evaluated before each stage: in its compiled form
(:meth:`orientflow.laws.base.Law.compiled_form`, every shipped law) inside the kernels
(:mod:`orientflow.schemes.kernels.laws`), else with numpy, one law call per stage for each
group of problems that share a law object (a fit evaluation's scenes; their ``r_g`` is
passed as a column).  Problems whose laws need no Python (constant or compiled) march in
one compiled call altogether (:mod:`orientflow.schemes.kernels.march`).
A row a kernel flags goes through the same failure policy as the numpy march
(:class:`~orientflow.schemes.policy.FailurePolicy`).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from orientflow.errors import SolverError
from orientflow.laws.base import Law
from orientflow.laws.inputs import FlowRow
from orientflow.schemes.kernels import CompiledStep
from orientflow.schemes.numpy_march import Setup, finish
from orientflow.schemes.problem import flow_row
from orientflow.schemes.spaces import RowCoefficients
from orientflow.solution import Solution


def fused_law(setup: Setup) -> bool:
    """Whether ``setup``'s law needs no Python between the kernels' steps: it does not
    depend on A (its ``(lam, psi)`` are constants) or it offers a compiled form
    (:meth:`orientflow.laws.base.Law.compiled_form`)."""
    return setup.constant_parameters is not None or setup.law.compiled_form() is not None


def _compiled_laws(setups: list[Setup], kinds: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray] | None:
    """Mark in ``kinds`` ``(P,)`` the code of every A-dependent law's compiled form
    (:mod:`orientflow.schemes.kernels.laws`) and return ``(parameters (P, K), flow (P, 3,
    ny, nx))`` for the kernels, or None when no law has one."""
    # Imported here: a kernel module imports numba (see march_compiled).
    from orientflow.schemes.kernels import laws as kernel_laws

    forms: dict[int, tuple[str, np.ndarray] | None] = {}
    rows: dict[int, np.ndarray] = {}
    for p, setup in enumerate(setups):
        if setup.constant_parameters is not None:
            continue
        if id(setup.law) not in forms:  # a fit evaluation's scenes share their law
            forms[id(setup.law)] = setup.law.compiled_form()
        form = forms[id(setup.law)]
        if form is None:
            continue
        kind, values = form
        if kind not in kernel_laws.KINDS:
            raise ValueError(f"law {setup.law.name}: compiled form {kind!r} is none of "
                             f"{sorted(kernel_laws.KINDS)}")
        kinds[p] = kernel_laws.KINDS[kind]
        rows[p] = np.concatenate([[setup.scene.r_g], np.asarray(values, dtype=float)])
    if not rows:
        return None
    parameters = np.zeros((len(setups), max(row.size for row in rows.values())))
    for p, row in rows.items():
        parameters[p, :row.size] = row
    reading = [p for p in rows if kinds[p] in kernel_laws.READS_FLOW]
    ny, nx = setups[0].scene.shape
    # Only a law that reads the kinematics touches these (a placeholder otherwise).
    flow = np.zeros((len(setups), 3, ny, nx) if reading else (len(setups), 3, 1, 1))
    for p in reading:
        inputs = setups[p].problem.flow
        assert inputs is not None  # RowProblem computes them for a law that reads them
        flow[p] = inputs.strain_rate, inputs.vorticity, inputs.flow_type
    return parameters, flow


def _law_groups(setups: list[Setup], kinds: np.ndarray) -> list[tuple[Law, np.ndarray, Any]]:
    """Problems whose law depends on A and has no compiled form (``kinds`` 0), grouped by
    law object: ``(law, indices, r_g)`` with ``r_g`` a float when the group shares it, else
    a ``(G, 1)`` column."""
    groups: dict[int, list[int]] = {}
    for p, setup in enumerate(setups):
        if setup.constant_parameters is None and kinds[p] == 0:
            groups.setdefault(id(setup.law), []).append(p)
    out = []
    for members in groups.values():
        r_g = np.array([setups[p].scene.r_g for p in members], dtype=float)
        shared_r_g = float(r_g[0]) if np.all(r_g == r_g[0]) else r_g[:, None]
        out.append((setups[members[0]].law, np.array(members), shared_r_g))
    return out


def _evaluate(law: Law, r_g: Any, A: np.ndarray, shape: tuple[int, int],
              flow: FlowRow | None = None) -> tuple[np.ndarray, np.ndarray] | None:
    """``(lam, psi)`` of shape ``shape`` for the states ``A`` ``(G, nx, 3, 3)`` (and the
    kinematic inputs ``flow`` of ``(G, nx)`` arrays), or None when the law does not broadcast
    over a column of r_g."""
    try:
        lam, psi = law(r_g, A, flow)
        if np.shape(lam) != shape:
            lam = np.broadcast_to(lam, shape)
        if np.shape(psi) != shape:
            psi = np.broadcast_to(psi, shape)
        return lam, psi
    except (TypeError, ValueError):
        if np.ndim(r_g) == 0:
            raise
        return None


def march_compiled(setups: list[Setup], kernel: CompiledStep
                   ) -> list[Solution | SolverError]:
    """March prepared problems of one grid shape and substep count together with the stage
    step ``kernel`` (see :meth:`orientflow.schemes.base.Scheme.compiled_step`)."""
    # Imported here, as every kernel module: it imports numba (about 0.5 s of CPU), which a
    # process that never marches compiled does not pay.
    from orientflow.schemes.kernels import laws as kernel_laws
    from orientflow.schemes.kernels import march as kernels_march

    # (Kernel modules too: numba, as above.)
    from orientflow.schemes.kernels.semi_lagrangian import fill_grid_rows
    from orientflow.schemes.kernels.shared import GRID, GRID_ROWS

    start = time.perf_counter()
    n_problems = len(setups)
    ny, nx = setups[0].scene.shape
    substeps = setups[0].substeps
    space = setups[0].space
    fields = np.empty((n_problems, GRID + GRID_ROWS, ny, nx))
    scalars = np.empty((n_problems, 4))
    states = np.empty((n_problems, ny, nx, 4))
    lam = np.empty((n_problems, nx))
    psi = np.empty((n_problems, nx))
    carry = np.zeros((n_problems, 3, nx))  # what a stage hands the next (the kernels say)
    invalid = np.zeros((n_problems, nx))  # untrusted shares (FailurePolicy.step)
    # The problems' failed masks live in one stack the kernels mark (the setups see views).
    failed = np.stack([setup.failed for setup in setups])
    counts = np.zeros((n_problems, 2), dtype=np.int64)  # dependent nodes, handed back
    active = np.ones(n_problems, dtype=bool)
    errors: list[SolverError | None] = [None] * n_problems
    for p, setup in enumerate(setups):
        L = setup.kinematics.L
        fields[p, 0], fields[p, 1] = L[..., 0, 0], L[..., 0, 1]
        fields[p, 2], fields[p, 3] = L[..., 1, 0], L[..., 1, 1]
        fields[p, 4], fields[p, 5] = setup.u, setup.v
        fields[p, 6] = L[..., 2, 2]  # the hoop rate of axisymmetric flow (0 in planar)
        scalars[p] = (setup.v_threshold, setup.scene.dx, setup.h, setup.divergence_bound)
        states[p, 0] = space.pack(setup.scene.A_inlet)
        setup.policy.failed = failed[p]
        if setup.constant_parameters is not None:
            lam[p], psi[p] = setup.constant_parameters
        try:
            invalid[p] = setup.policy.inlet(states[p, 0])
        except SolverError as error:
            errors[p], active[p] = error, False
    fill_grid_rows(fields, scalars)

    kinds = np.zeros(n_problems, dtype=np.int64)  # kernel_laws.CONSTANT unless marked
    compiled_laws = _compiled_laws(setups, kinds)
    law_parameters, flow = compiled_laws or (np.zeros((n_problems, 1)),
                                             np.zeros((n_problems, 3, 1, 1)))
    dependent = _law_groups(setups, kinds)
    fractions = np.linspace(0.0, 1.0, substeps + 1)
    old = states[:, 0].copy()
    stage_in, stage_out = np.empty((n_problems, nx, 4)), np.empty((n_problems, nx, 4))

    scheme_code = kernel.fused
    policy = (fractions, active, invalid, counts, errors)
    if not dependent and scheme_code is not None:
        i, k = 0, 0
        while i < ny - 1:
            i, k, landed = kernels_march.march_rows(
                scheme_code, states, old, stage_in, stage_out, i, k, substeps, fractions,
                fields, scalars, lam, psi, carry, active, invalid, failed, counts, kinds,
                law_parameters, flow)
            if landed < 0:
                break
            candidate = stage_in if landed == 0 else stage_out
            _failures(setups, i, k, old, candidate, *policy)
            old[:] = candidate
            i, k = (i + 1, 0) if k == substeps - 1 else (i, k + 1)
            if k == 0:
                states[:, i] = old
    else:
        tensors = np.empty((n_problems, nx, 3, 3))
        for i in range(ny - 1):
            for k in range(substeps):
                state = old
                for stage, step in enumerate(kernel.stages):
                    if compiled_laws is not None:
                        kernel_laws.evaluate_rows(kinds, law_parameters, flow, state, i,
                                                  fractions[k], lam, psi, active)
                    for law, members, r_g in dependent:
                        _parameters(law, members, r_g, setups, state, tensors, lam, psi, nx,
                                    i, fractions[k])
                    out = stage_out if state is stage_in else stage_in
                    bad = step(old, state, out, i, fractions[k], fractions[k + 1],
                               k == substeps - 1, fields, scalars, lam, psi, carry, active,
                               invalid, failed, counts)
                    state = out
                    if stage == len(kernel.stages) - 1 and bad:
                        _failures(setups, i, k, old, state, *policy)
                old[:] = state
            states[:, i + 1] = old
    for p, setup in enumerate(setups):
        setup.diagnostics.dependent_nodes += int(counts[p, 0])
    seconds = (time.perf_counter() - start) / n_problems
    return [failure if (failure := errors[p]) is not None
            else finish(setup, states[p], seconds, compiled=True)
            for p, setup in enumerate(setups)]


def _parameters(law, members, r_g, setups, old, tensors, lam, psi, nx, i: int = 0,
                fraction: float = 0.0) -> None:
    """Fill ``lam, psi`` rows of ``members`` from the law at their states ``old``
    (``tensors``: a ``(P, nx, 3, 3)`` buffer) and, for a law that reads the kinematics, at
    fraction ``fraction`` of the interval below grid row ``i``."""
    from orientflow.schemes.kernels.shared import planar_unpack  # numba: see march_compiled

    planar_unpack(old.reshape(-1, 4), tensors.reshape(-1, 3, 3))
    A = tensors if members.size == len(setups) else tensors[members]
    rows = ([flow_row(setups[p].problem.flow, i, fraction) for p in members]
            if law.depends_on_flow else None)
    flow = (FlowRow(*(np.stack([getattr(row, name) for row in rows]) for name in
                      ("strain_rate", "vorticity", "flow_type"))) if rows else None)
    values = _evaluate(law, r_g, A, (members.size, nx), flow)
    if values is None:  # a law written for a scalar r_g: one call per problem
        for n, p in enumerate(members):
            lam[p], psi[p] = (np.broadcast_to(x, (nx,)) for x in law(
                setups[p].scene.r_g, tensors[p], rows[n] if rows else None))
        return
    lam[members], psi[members] = values


def _row(setup: Setup, i: int, f: float) -> RowCoefficients:
    """The (interpolated) row at fraction ``f`` of interval ``i`` of ``setup``'s march as the
    numpy path has it (the failure policy reads ``u``, ``inv_v`` and ``flowing``)."""
    u, v, L, threshold = setup.u, setup.v, setup.kinematics.L, setup.v_threshold
    if f == 0.0:
        u_f, v_f, L_f = u[i], v[i], L[i]
    elif f == 1.0:
        u_f, v_f, L_f = u[i + 1], v[i + 1], L[i + 1]
    else:
        u_f, v_f = (1.0 - f) * u[i] + f * u[i + 1], (1.0 - f) * v[i] + f * v[i + 1]
        L_f = (1.0 - f) * L[i] + f * L[i + 1]
    flowing = v_f > threshold
    if 0.0 < f < 1.0:
        flowing &= (v[i] > threshold) & (v[i + 1] > threshold)
    inv_v = np.where(flowing, 1.0 / np.where(flowing, v_f, 1.0), 0.0)
    return RowCoefficients(L=L_f, u=u_f, inv_v=inv_v, flowing=flowing)


def _failures(setups, i, k, old, new, fractions, active, invalid, counts, errors) -> None:
    """The Python failure policy (:meth:`orientflow.schemes.policy.FailurePolicy.step`) for every
    problem whose new row the kernels handed back (``counts[:, 1]``: diverged or not
    realisable)."""
    substeps = fractions.size - 1
    for p in np.flatnonzero(counts[:, 1]):
        counts[p, 1] = 0
        setup = setups[p]
        row_old = _row(setup, i, fractions[k])
        row_new = _row(setup, i, fractions[k + 1])
        try:
            new[p], invalid[p] = setup.policy.step(i, k, old[p], new[p].copy(),
                                                   row_new.flowing, invalid[p].copy(),
                                                   row_old, row_new)
            if k == substeps - 1:
                invalid[p] = setup.policy.row(i, invalid[p])
        except SolverError as error:
            errors[p] = error
            active[p] = False
            new[p] = old[p]
