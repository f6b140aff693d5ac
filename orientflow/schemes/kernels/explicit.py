"""Compiled step of the explicit scheme (forward Euler in y, thesis eq. 3.8), planar space.

The same update as :class:`orientflow.schemes.explicit.Explicit` with
:class:`~orientflow.schemes.spaces.PlanarSpace` (its numpy path is the oracle):
``s_new = s_old + h inv_v (F(s_old) - u ds/dx)`` with the start position's coefficients, and
nodes that do not flow at the landing position held.
"""

from __future__ import annotations

import numpy as np

from orientflow.schemes.kernels import jit
from orientflow.schemes.kernels.shared import (
    copy_states,
    flowing_at,
    interpolated,
    land,
    planar_gradient,
    planar_rate,
    x_derivative,
)

# Rows of the stacked per-problem fields (see orientflow.schemes.compiled_march.march_compiled).
L11, L12, L21, L22, U, V, L33 = range(7)
# Columns of the per-problem scalars.
THRESHOLD, DX, H, BOUND = range(4)


@jit
def explicit_step(start, old, new, i, f_old, f_new, last, fields, scalars, lam, psi, carry,
                  active, invalid, failed, counts):
    """One forward-Euler step of every active problem of a batch.

    Args:
        start: states ``(P, nx, 4)`` at the step's start (here the same as ``old``).
        old: states ``(P, nx, 4)`` at fraction ``f_old`` between grid rows ``i`` and ``i + 1``.
        new: out, states ``(P, nx, 4)`` at fraction ``f_new``.
        i: grid row the step starts from (the interval ``i .. i + 1``).
        f_old, f_new: fractions of the interval at the step's start and end.
        fields: ``(P, 16, ny, nx)``: L11, L12, L21, L22 (1/s), u, v (mm/s), L33 (1/s) of each
            problem.
        scalars: ``(P, 4)``: v threshold (mm/s), dx (mm), step h (mm), divergence bound.
        lam, psi: ``(P, nx)`` law parameters at the start states.
        active: ``(P,)`` problems still marching (the others are copied).
        last, invalid, failed, counts: for the driver's tests (:func:`kernels.land`).
        carry: ``(P, 3, nx)`` what one stage hands the next (unused: one stage).

    Returns:
        The number of active problems whose row needs the Python failure policy.
    """
    n_problems, nx = old.shape[0], old.shape[1]
    feet, u_v_sum = np.empty(nx), np.empty(nx)
    bad = 0
    for p in range(n_problems):
        if not active[p]:
            copy_states(new, old, p)
            continue
        dx, h = scalars[p, DX], scalars[p, H]
        for j in range(nx):
            threshold = scalars[p, THRESHOLD]
            if not flowing_at(fields, V, threshold, p, i, j, f_new) or not flowing_at(
                    fields, V, threshold, p, i, j, f_old):
                for c in range(4):
                    new[p, j, c] = old[p, j, c]
            else:
                d11, d12, d22, d33, w, dev_norm = planar_gradient(
                    interpolated(fields, L11, p, i, j, f_old),
                    interpolated(fields, L12, p, i, j, f_old),
                    interpolated(fields, L21, p, i, j, f_old),
                    interpolated(fields, L22, p, i, j, f_old),
                    interpolated(fields, L33, p, i, j, f_old))
                inv_v = 1.0 / interpolated(fields, V, p, i, j, f_old)
                u = interpolated(fields, U, p, i, j, f_old)
                s0, s1, s2, s3 = old[p, j, 0], old[p, j, 1], old[p, j, 2], old[p, j, 3]
                f0, f1, f2, f3 = planar_rate(s0, s1, s2, s3, d11, d12, d22, d33, w, dev_norm,
                                             lam[p, j], psi[p, j])
                new[p, j, 0] = s0 + h * (inv_v * (f0 - u * x_derivative(old[p, :, 0], j, nx,
                                                                          dx)))
                new[p, j, 1] = s1 + h * (inv_v * (f1 - u * x_derivative(old[p, :, 1], j, nx,
                                                                          dx)))
                new[p, j, 2] = s2 + h * (inv_v * (f2 - u * x_derivative(old[p, :, 2], j, nx,
                                                                          dx)))
                new[p, j, 3] = s3 + h * (inv_v * (f3 - u * x_derivative(old[p, :, 3], j, nx,
                                                                          dx)))
        if land(start, new, p, i, f_old, f_new, last, fields, scalars, invalid, failed,
                counts, feet, u_v_sum, False):
            bad += 1
    return bad


# What the driver marches with (orientflow.schemes.kernels.load): the stages, and this
# scheme's code in the whole-march loop (orientflow.schemes.kernels.march.march_rows).
STAGES = (explicit_step,)
FUSED = 0
