"""Several inlet rows of one problem marched together with numpy, as one march.

The inlet-fraction estimate (:mod:`orientflow.fitting.inlet`) solves one scene with one law
for several inlet rows that differ only in their out-of-plane share.  Everything a
semi-Lagrangian step computes from the kinematics (departure points, interpolation
stencils, and for a law that does not depend on A the propagators) is the same for all of
them, and the numpy march's cost is mostly Python per row, not arithmetic per node: so
:class:`InletBatch` steps all the inlets' rows in the same numpy calls, a batch axis
beside the node axis, and a batch of k inlets costs far less than k solves.

Each inlet's nodes see the arithmetic of its own solve (the same numpy functions on the
same values; only the array shapes differ), and each has its own failure policy
(:class:`~orientflow.schemes.policy.FailurePolicy`): a row where any inlet has a failing
node is handed to the policies one inlet at a time, so masks, counts and messages are
those of separate solves.  Only what that sharing needs is supported
(:func:`supports`): the semi-Lagrangian scheme with its own step, a law whose
``(lam, psi)`` do not depend on A, the quadratic closure, one substep; anything else is
solved one by one (:func:`orientflow.schemes.march.solve_batch`).
"""

from __future__ import annotations

import copy
import dataclasses
import time

import numpy as np

from orientflow.schemes.characteristics import departure_points, linear_at
from orientflow.schemes.closure_space import closed
from orientflow.schemes.kernels import DEPENDENCE_SHARE
from orientflow.schemes.numpy_march import Setup, _Rows, finish
from orientflow.schemes.policy import FailurePolicy
from orientflow.schemes.semi_lagrangian import (
    CharacteristicRow,
    SemiLagrangian,
    interpolate_limited,
    react,
)
from orientflow.schemes.spaces import PlanarSpace, RowCoefficients
from orientflow.solution import Solution
from orientflow.tensors import REALISABILITY_TOLERANCE


def supports(setup: Setup) -> bool:
    """Whether :class:`InletBatch` can march ``setup``'s problem with several inlets."""
    return (type(setup.stepper) is SemiLagrangian and setup.substeps == 1
            and setup.constant_parameters is not None and closed(setup.space) is None)


class InletBatch:
    """One prepared problem whose inlets are marched several at a time (:meth:`march`);
    the rows' coefficients are prepared once, for every march."""

    def __init__(self, setup: Setup) -> None:
        """``setup``: a prepared solve (:func:`~orientflow.schemes.numpy_march.set_up`) for
        which :func:`supports` holds."""
        if not supports(setup):
            raise ValueError(f"an inlet batch cannot march scheme {setup.stepper.name!r} "
                             "with this law, closure and substeps")
        self.setup = setup
        self.rows = _Rows(setup.kinematics.L, setup.u, setup.v, setup.v_threshold,
                          setup.problem, 1, setup.stepper, setup.h)

    def march(self, inlets: np.ndarray) -> list[Solution]:
        """March the problem from each of the inlet rows ``inlets`` ``(k, nx, 3, 3)``.

        Every inlet must lie in the setup's state space (planar or general; the caller
        checks it).  Returns one :class:`Solution` per inlet, in order, each as
        :func:`~orientflow.schemes.numpy_march.march_numpy` of the scene with that inlet
        returns it (the same arithmetic node by node: tested bit for bit).

        Raises:
            SolverError: ``on_failure="raise"`` and a step of any inlet failed.
        """
        setup, rows = self.setup, self.rows
        scene, problem, space, h = setup.scene, setup.problem, setup.space, setup.h
        ny, nx = scene.shape
        k = inlets.shape[0]
        start = time.perf_counter()
        # Each inlet's failed mask is a view into one stack, so a row's marks are one call.
        failed = np.repeat(setup.policy.failed[None], k, axis=0)
        members = [_member(setup, failed[b]) for b in range(k)]
        states = np.empty((k, ny, nx, space.m))
        states[:, 0] = space.pack(inlets)
        shares = np.stack([member.policy.inlet(states[b, 0])
                           for b, member in enumerate(members)])
        planar = isinstance(space, PlanarSpace)
        constant = setup.constant_parameters
        realisable = constant is not None and constant[1] >= 0.0
        courant = h / problem.dx
        for i in range(ny - 1):
            old, new = rows.steps(i)
            old_row, new_row = old.data, new.data
            assert isinstance(old_row, CharacteristicRow)
            assert isinstance(new_row, CharacteristicRow)
            assert old_row.propagator is not None and new_row.propagator is not None
            flowing = new.coefficients.flowing
            problem.set_row(i, 0.0)
            # The scheme's step (SemiLagrangian.step), component-major (m, k, nx).
            xi = departure_points(old_row.u_v, new_row.u_v, new_row.midpoint, courant,
                                  clamp=False)
            s = np.ascontiguousarray(np.moveaxis(states[:, i], -1, 0))
            s = _react(s, old_row.propagator, planar, realisable)
            s = interpolate_limited(s, xi, planar)
            s = _react(s, new_row.propagator, planar, realisable)
            s_new = np.ascontiguousarray(np.moveaxis(s, 0, -1))  # (k, nx, m)
            s_old = states[:, i]
            if not flowing.all():
                np.copyto(s_new, s_old, where=~flowing[None, :, None])
            shares = _policy_step(members, i, s_old, s_new, flowing, shares,
                                  old.coefficients, new.coefficients, xi)
            # FailurePolicy.row of every inlet.
            shares = np.where(failed[:, i + 1], 1.0, shares)
            failed[:, i + 1] |= (shares > DEPENDENCE_SHARE) & ~setup.stagnant[i + 1]
            states[:, i + 1] = s_new
        seconds = (time.perf_counter() - start) / k
        return [finish(member, states[b], seconds) for b, member in enumerate(members)]


def _member(setup: Setup, failed: np.ndarray) -> Setup:
    """``setup`` with a failure policy and diagnostics of its own, marking ``failed``."""
    diagnostics = copy.deepcopy(setup.diagnostics)
    policy = FailurePolicy(setup.options, setup.stepper.name, setup.scene.name, setup.problem,
                           diagnostics, setup.h, setup.stagnant, failed)
    return dataclasses.replace(setup, diagnostics=diagnostics, policy=policy)


def _react(s: np.ndarray, propagator: np.ndarray, planar: bool, realisable: bool
           ) -> np.ndarray:
    """:func:`~orientflow.schemes.semi_lagrangian.react` of states ``(m, k, nx)`` with one
    row's propagator ``(m, m, nx)``, shared by the batch."""
    m, k, nx = s.shape
    tiled = np.broadcast_to(propagator[:, :, None, :], (m, m, k, nx)).reshape(m, m, k * nx)
    return react(s.reshape(m, k * nx), tiled, planar, realisable).reshape(m, k, nx)


def _policy_step(members: list[Setup], i: int, s_old: np.ndarray, s_new: np.ndarray,
                 flowing: np.ndarray, shares: np.ndarray, row_old: RowCoefficients,
                 row_new: RowCoefficients, foot: np.ndarray) -> np.ndarray:
    """:meth:`FailurePolicy.step` of every inlet (states ``(k, nx, m)``, shares ``(k,
    nx)``): batched while no inlet has a failing node on this row, else each inlet's own
    policy (the same rules, counts and messages as separate solves).  ``foot``: the row's
    departure points, unclamped; the policy's own are the same (``u * inv_v`` is the
    scheme's ``u_v``, its midpoint guess the scheme's), computed once.  Returns the
    shares."""
    k, nx, m = s_new.shape
    policy = members[0].policy
    flat = s_new.reshape(k * nx, m)
    suspect = not float(np.abs(flat).max()) <= policy.divergence_bound
    if not suspect:
        outside = policy.problem.space.non_realisable(flat, REALISABILITY_TOLERANCE)
        suspect = bool((outside.reshape(k, nx) & flowing).any())
    if suspect:
        for b, member in enumerate(members):
            s_new[b], shares[b] = member.policy.step(i, 0, s_old[b], s_new[b], flowing,
                                                     shares[b], row_old, row_new)
        return shares
    # FailurePolicy.carried and carried_share, on the batch's shares.
    if shares.any():
        carried = linear_at(shares, np.minimum(np.maximum(foot, 0.0), nx - 1.0))
        before, after = foot < 0.0, foot > nx - 1.0
        if before.any() or after.any():
            carried[:, before] = np.maximum(shares[:, 0], shares[:, 1])[:, None]
            carried[:, after] = np.maximum(shares[:, nx - 2], shares[:, nx - 1])[:, None]
    else:
        carried = np.zeros_like(shares)
    dependent = (carried > DEPENDENCE_SHARE) & flowing
    for member, count in zip(members, dependent.sum(axis=1).tolist(), strict=True):
        member.diagnostics.dependent_nodes += count
    return np.where(~flowing, 1.0, carried)
