"""The whole march in one compiled call, for batches whose laws need no Python.

With constant ``(lam, psi)``, or laws in their compiled form (:mod:`.laws`, evaluated
here before each stage at that stage's input states), nothing needs Python between steps,
so the row loop runs compiled too (:func:`march_rows`); it stops at the first step where a
problem diverged and hands that step back to the driver's failure policy
(:func:`orientflow.schemes.compiled_march.march_compiled`), which then resumes it.
"""

from __future__ import annotations

from orientflow.schemes.kernels import jit
from orientflow.schemes.kernels.explicit import FUSED as EXPLICIT
from orientflow.schemes.kernels.explicit import explicit_step
from orientflow.schemes.kernels.laws import evaluate_rows
from orientflow.schemes.kernels.semi_lagrangian import react_and_advect, react_and_land
from orientflow.schemes.kernels.shared import copy_states


@jit
def march_rows(scheme, states, old, first, second, i0, k0, substeps, fractions, fields,
               scalars, lam, psi, carry, active, invalid, failed, counts, kinds, law_parameters,
               flow):
    """March steps from (grid row ``i0``, substep ``k0``) to the last row.

    Args:
        scheme: ``EXPLICIT`` or ``SEMI_LAGRANGIAN``.
        states: ``(P, ny, nx, 4)``, out: each grid row as it is reached.
        old: ``(P, nx, 4)`` the current state, updated in place.
        first, second: ``(P, nx, 4)`` work rows.
        i0, k0: the step to start from.
        substeps, fractions: substeps per row and their ``substeps + 1`` fractions.
        fields, scalars, lam, psi, carry, active, invalid, failed, counts: as for the
            stage kernels; ``lam, psi`` hold the constant laws' values.
        kinds, law_parameters, flow: the problems' compiled laws
            (:func:`orientflow.schemes.kernels.laws.evaluate_rows`), whose ``lam, psi`` are
            filled before each stage.

    Returns:
        ``(i, k, candidate)``: the step where a problem's row needs the Python failure
        policy (its candidate new row is work row ``candidate``, 0 = first, 1 = second;
        ``old`` is the step's start; the other problems' rows are done), or
        ``(ny - 1, 0, -1)`` when the march reached the last row.
    """
    ny = states.shape[1]
    for i in range(i0, ny - 1):
        for k in range(k0 if i == i0 else 0, substeps):
            f_old, f_new = fractions[k], fractions[k + 1]
            last = k == substeps - 1
            evaluate_rows(kinds, law_parameters, flow, old, i, f_old, lam, psi, active)
            if scheme == EXPLICIT:
                bad = explicit_step(old, old, first, i, f_old, f_new, last, fields, scalars,
                                    lam, psi, carry, active, invalid, failed, counts)
                landed = 0
            else:
                react_and_advect(old, old, first, i, f_old, f_new, last, fields, scalars, lam,
                                 psi, carry, active, invalid, failed, counts)
                # The landing half's law at the interpolated states (as the numpy scheme).
                evaluate_rows(kinds, law_parameters, flow, first, i, f_old, lam, psi, active)
                bad = react_and_land(old, first, second, i, f_old, f_new, last, fields,
                                     scalars, lam, psi, carry, active, invalid, failed, counts)
                landed = 1
            if bad:
                return i, k, landed
            for p in range(old.shape[0]):  # not old[:] = ...: see copy_states
                copy_states(old, first if landed == 0 else second, p)
        for p in range(old.shape[0]):
            copy_states(states[:, i + 1], old, p)
    return ny - 1, 0, -1
