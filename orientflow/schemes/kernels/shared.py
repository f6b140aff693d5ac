"""Jitted pieces shared by the compiled kernels: the planar model, interpolation in y, the
departure points, the driver's per-step tests, unpacking and the realisability check.

Importing this module imports numba (see :mod:`orientflow.schemes.kernels`, which does not).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from orientflow.schemes.kernels import DEPENDENCE_SHARE, inlined, jit

# -- planar model pieces shared by the kernels (inlined by numba) ---------------------------
ISO = 1.0 / 3.0
# The stacked per-problem fields (orientflow.schemes.compiled_march.march_compiled): rows
# L11, L12, L21, L22 (1/s), u, v (mm/s), L33 (1/s), then from GRID on the semi-Lagrangian
# coefficients on every grid row (kernels.semi_lagrangian.fill_grid_rows), GRID_ROWS of them:
# flowing (1.0 or 0.0), u/v, t = h / (2 v), t d11, t d12, t d22, t d33, t w, |D'| t.
GRID, GRID_ROWS = 7, 9
U_V = GRID + 1


@jit
def planar_rate(s0, s1, s2, s3, d11, d12, d22, d33, w, dev_norm, lam, psi):
    """The rate ``F`` (eq. 2.12, planar space) of one node's state, 1/s: returns 4 floats.

    ``d33`` is the hoop rate of axisymmetric flow (0 in planar flow)."""
    a_dot_d = d11 * s0 + 2.0 * d12 * s1 + d22 * s2 + d33 * s3
    st0 = 2.0 * d11 * s0 + 2.0 * d12 * s1 - 2.0 * a_dot_d * s0
    st1 = d12 * s0 + (d11 + d22) * s1 + d12 * s2 - 2.0 * a_dot_d * s1
    st2 = 2.0 * d12 * s1 + 2.0 * d22 * s2 - 2.0 * a_dot_d * s2
    st3 = 2.0 * d33 * s3 - 2.0 * a_dot_d * s3
    relax = psi * dev_norm
    f0 = 2.0 * w * s1 + lam * st0 - relax * (s0 - ISO)
    f1 = -w * s0 + w * s2 + lam * st1 - relax * s1
    f2 = -2.0 * w * s1 + lam * st2 - relax * (s2 - ISO)
    f3 = lam * st3 - relax * (s3 - ISO)
    return f0, f1, f2, f3


@jit
def planar_gradient(L11, L12, L21, L22, L33):
    """``(d11, d12, d22, d33, w, |D'|)`` of a velocity gradient without out-of-plane shear
    (``L33`` the hoop rate of axisymmetric flow, 0 in planar flow)."""
    d12 = 0.5 * (L12 + L21)
    w = 0.5 * (L12 - L21)
    trace = L11 + L22 + L33
    dev2 = L11 * L11 + L22 * L22 + L33 * L33 + 2.0 * d12 * d12 - trace * trace / 3.0
    return L11, d12, L22, L33, w, math.sqrt(max(dev2, 0.0))


@jit
def x_derivative(f, j, nx, dx):
    """Second-order ``df/dx`` at column ``j`` of a row ``f`` (nx,): central inside, the
    one-sided stencils of :func:`orientflow.derivatives.derivative` at the edges."""
    if j == 0:
        return (-1.5 * f[0] + 2.0 * f[1] - 0.5 * f[2]) / dx
    if j == nx - 1:
        return (0.5 * f[nx - 3] - 2.0 * f[nx - 2] + 1.5 * f[nx - 1]) / dx
    return (-0.5 * f[j - 1] + 0.5 * f[j + 1]) / dx


def _compiled_once(signature: str) -> Callable[[Callable], Callable]:
    """:func:`jit` with one signature, compiled (or loaded from the cache) when defined: the
    kernels pass a field index that is a module constant, which numba types as a literal and
    would compile a helper for once per index: seven times in every process that compiles
    the kernels, about 3 s of CPU more than one compile (docs/testing.md).  A literal index
    converts to the signature's int64; the arithmetic is the same (A bit-identical)."""

    def compiled(function: Callable) -> Callable:
        kernel = jit(function)
        if hasattr(kernel, "disable_compile"):  # numba's dispatcher (not a plain function)
            kernel.compile(signature)  # type: ignore[attr-defined]
            kernel.disable_compile()
        return kernel

    return compiled


@_compiled_once("float64(float64[:, :, :, ::1], int64, int64, int64, int64, float64)")
def interpolated(fields, c, p, i, j, f):
    """``fields[p, c, i, j]`` interpolated linearly toward row ``i + 1`` by the fraction ``f``;
    exact at ``f = 0`` and ``f = 1`` (so a grid row does not depend on the substep count)."""
    if f == 0.0:
        return fields[p, c, i, j]
    if f == 1.0:
        return fields[p, c, i + 1, j]
    return (1.0 - f) * fields[p, c, i, j] + f * fields[p, c, i + 1, j]


@inlined
def flowing_at(fields, v, threshold, p, i, j, f):
    """Whether node ``j`` flows at fraction ``f`` between rows ``i`` and ``i + 1``: its
    interpolated v (``fields[p, v]``) exceeds ``threshold``, and inside an interval both end
    rows flow."""
    if f == 0.0:
        return fields[p, v, i, j] > threshold
    if f == 1.0:
        return fields[p, v, i + 1, j] > threshold
    return (fields[p, v, i, j] > threshold and fields[p, v, i + 1, j] > threshold
            and (1.0 - f) * fields[p, v, i, j] + f * fields[p, v, i + 1, j] > threshold)


@inlined
def u_over_v(fields, threshold, p, i, j, f):
    """``u / v`` (fields rows 4 and 5) of node ``j`` at fraction ``f`` of interval ``i``; 0
    where stagnant.  On a grid row (``f`` 0 or 1) read from row ``U_V`` of ``fields``, the
    same value computed once (:func:`orientflow.schemes.kernels.semi_lagrangian.fill_grid_rows`)."""
    if f == 0.0:
        return fields[p, U_V, i, j]
    if f == 1.0:
        return fields[p, U_V, i + 1, j]
    if not flowing_at(fields, 5, threshold, p, i, j, f):
        return 0.0
    return interpolated(fields, 4, p, i, j, f) * (1.0 / interpolated(fields, 5, p, i, j, f))


@jit
def departure_feet(fields, threshold, courant, p, i, f_old, f_new, feet, u_v_sum, clamp):
    """Fill ``feet`` ``(nx,)`` with the departure points (fractional node indices) of the
    landing row's nodes on the start row: ``semi_lagrangian.departure_points`` (midpoint
    rule, one correction; the feet clamped to the row if ``clamp``).  ``u_v_sum`` ``(nx,)``
    is work space."""
    nx = feet.shape[0]
    for j in range(nx):
        u_v_sum[j] = u_over_v(fields, threshold, p, i, j, f_old)
    for j in range(nx):
        u_v_new = u_over_v(fields, threshold, p, i, j, f_new)
        u_v_sum[j] += u_v_new
        feet[j] = min(max(j - (0.5 * courant) * u_v_new, 0.0), nx - 1.0)  # the guess
    for j in range(nx):
        guess = feet[j]
        left = min(int(guess), nx - 2)
        low = u_v_sum[left]
        u_v_mid = low + (guess - left) * (u_v_sum[left + 1] - low)
        feet[j] = j - (0.5 * courant) * u_v_mid
        if clamp:
            feet[j] = min(max(feet[j], 0.0), nx - 1.0)


@jit
def land(start, new, p, i, f_old, f_new, last, fields, scalars, invalid, failed, counts,
         feet, u_v_sum, have_feet):
    """The driver's per-step tests for problem ``p`` after its new row ``new[p]`` was
    computed (nodes not flowing at ``f_new`` already hold ``start``).

    Returns True when the row needs the Python failure policy (a value non-finite or beyond
    the divergence bound, or a flowing node not realisable to 1e-8): then nothing is marked
    and ``counts[p, 1]`` is set to 1 (the driver resets it).  Otherwise ``invalid[p]``
    ``(nx,)``, the untrusted shares of the start state, becomes the new state's: each
    flowing node takes the share at its departure point (``characteristics.carried_share``)
    and is dependent, counted in ``counts[p, 0]``, when that exceeds ``DEPENDENCE_SHARE``;
    a node not flowing has share 1.  On the last substep (``last``) the dependent flowing
    nodes are marked in ``failed[p, i + 1]`` and the nodes marked there before get share 1
    (:meth:`orientflow.schemes.policy.FailurePolicy.step` and ``FailurePolicy.row``).
    ``feet`` ``(nx,)``: the departure points, not clamped, if ``have_feet`` (a
    semi-Lagrangian step has them), else work space for them, as ``u_v_sum``.
    """
    nx = new.shape[1]
    threshold, bound = scalars[p, 0], scalars[p, 3]
    tol = 1e-8
    flowing = np.empty(nx, dtype=np.bool_)
    for j in range(nx):
        flowing[j] = flowing_at(fields, 5, threshold, p, i, j, f_new)
        a, b, c_, e = new[p, j, 0], new[p, j, 1], new[p, j, 2], new[p, j, 3]
        if not (abs(a) <= bound and abs(b) <= bound and abs(c_) <= bound
                and abs(e) <= bound):  # NaN fails too
            counts[p, 1] = 1
            return True
        if flowing[j]:
            mean = 0.5 * (a + c_)
            half = 0.5 * (a - c_)
            radius = math.sqrt(half * half + b * b)
            if (min(mean - radius, e) < -tol or max(mean + radius, e) > 1.0 + tol
                    or abs(a + c_ + e - 1.0) > tol):
                counts[p, 1] = 1
                return True
    any_untrusted = False
    for j in range(nx):
        if invalid[p, j] > 0.0:
            any_untrusted = True
            break
    if any_untrusted and not have_feet:
        departure_feet(fields, threshold, scalars[p, 2] / scalars[p, 1], p, i, f_old, f_new,
                       feet, u_v_sum, False)
    carried = u_v_sum  # the feet are computed: its space holds the new shares
    for j in range(nx):
        share = 1.0
        if flowing[j]:
            share = 0.0
            if any_untrusted:
                share = carried_share(invalid[p], feet[j], nx)
                if share > DEPENDENCE_SHARE:
                    counts[p, 0] += 1
        carried[j] = share
    # On the last substep f_new is 1: the landing row's flowing nodes are the grid row's.
    for j in range(nx):
        share = carried[j]
        if last:
            if failed[p, i + 1, j]:
                share = 1.0
            elif flowing[j] and share > DEPENDENCE_SHARE:
                failed[p, i + 1, j] = True
        invalid[p, j] = share
    return False


@inlined
def carried_share(share, foot, nx):
    """``characteristics.carried_share`` of one foot (fractional index, not clamped) on a
    row of shares ``share`` ``(nx,)``."""
    if foot < 0.0:
        return max(share[0], share[1])
    if foot > nx - 1.0:
        return max(share[nx - 2], share[nx - 1])
    left = min(int(foot), nx - 2)
    return share[left] + (foot - left) * (share[left + 1] - share[left])


@jit
def planar_unpack(states, out):
    """Write the ``(..., 3, 3)`` tensors of planar states ``(..., 4)`` into ``out``, flattened
    to ``(n, 4)`` and ``(n, 3, 3)``."""
    for n in range(states.shape[0]):
        s0, s1, s2, s3 = states[n, 0], states[n, 1], states[n, 2], states[n, 3]
        out[n, 0, 0], out[n, 0, 1], out[n, 0, 2] = s0, s1, 0.0
        out[n, 1, 0], out[n, 1, 1], out[n, 1, 2] = s1, s2, 0.0
        out[n, 2, 0], out[n, 2, 1], out[n, 2, 2] = 0.0, 0.0, s3


@jit
def planar_realisability(states, valid, tol):
    """The checks of :func:`orientflow.tensors.check_realisable` on the planar states
    ``(n, 4)`` (symmetric by construction) where ``valid`` ``(n,)``, in order:
    ``(failing (count of valid,), max |tr - 1|, min and max eigenvalue)``.  Non-finite
    states fail and count as isotropic in the extremes, as there.  (The mask is read here:
    ``states[valid]`` in numpy cost more than the checks, 0.23 against 0.18 ms on the
    thesis grid.)"""
    failing = np.zeros(np.count_nonzero(valid), dtype=np.bool_)
    max_trace_error, smallest, largest = 0.0, np.inf, -np.inf
    k = -1
    for n in range(states.shape[0]):
        if not valid[n]:
            continue
        k += 1
        s0, s1, s2, s3 = states[n, 0], states[n, 1], states[n, 2], states[n, 3]
        if not (np.isfinite(s0) and np.isfinite(s1) and np.isfinite(s2) and np.isfinite(s3)):
            failing[k] = True
            s0, s1, s2, s3 = ISO, 0.0, ISO, ISO
        trace_error = abs(s0 + s2 + s3 - 1.0)
        mean = 0.5 * (s0 + s2)
        radius = math.hypot(0.5 * (s0 - s2), s1)
        low, high = min(mean - radius, s3), max(mean + radius, s3)
        if trace_error > tol or low < -tol or high > 1.0 + tol:
            failing[k] = True
        max_trace_error = max(max_trace_error, trace_error)
        smallest, largest = min(smallest, low), max(largest, high)
    return failing, max_trace_error, smallest, largest


@jit
def copy_states(new, old, p):
    """``new[p] = old[p]`` for states ``(P, nx, 4)``, element by element: numba compiles a
    slice assignment with its shape-mismatch message, whose string formatting cost about 5 s
    of compile time in each process that compiled the march kernels first (the tests'
    cold-cache warm-up, a user's first compiled run); the shapes here always agree."""
    for j in range(old.shape[1]):
        for c in range(old.shape[2]):
            new[p, j, c] = old[p, j, c]
