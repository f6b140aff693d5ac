"""Compiled step of the semi-Lagrangian scheme, planar space, in two stages.

The same arithmetic as :class:`orientflow.schemes.semi_lagrangian.SemiLagrangian` with
:class:`~orientflow.schemes.spaces.PlanarSpace` (its numpy path is the oracle), node by node:

- :func:`react_and_advect`: half a reaction step on the start row with the start row's
  coefficients, then the limited cubic interpolation at the departure points;
- :func:`react_and_land`: half a reaction step on the interpolated values with the landing
  row's coefficients; nodes that do not flow on the landing row keep the step's start value.

The driver evaluates the law before each stage at that stage's input states (the start row,
then the interpolated row), as the numpy scheme does.  The reaction maps are computed per
node from the row's velocity gradient (the numpy scheme precomputes them for a constant law;
the values are the same to round-off).
"""

from __future__ import annotations

import math

import numpy as np

from orientflow.schemes.kernels import jit
from orientflow.schemes.kernels_shared import departure_feet, flowing_at, interpolated, land

L11, L12, L21, L22, U, V = range(6)
THRESHOLD, DX, H, BOUND = range(4)
ISO = 1.0 / 3.0
LOG_2 = math.log(2.0)


@jit
def row_coefficients(fields, scalars, p, i, j, f):
    """``(flowing, u/v, t, t (d11 - d22)/2, t d12, t w, t (d11 + d22)/2, |D'| t)`` of node
    ``j`` at fraction ``f`` of interval ``i`` (``t = h / (2 v)``; zeros where stagnant)."""
    flowing = flowing_at(fields, V, scalars[p, THRESHOLD], p, i, j, f)
    inv_v = 1.0 / interpolated(fields, V, p, i, j, f) if flowing else 0.0
    u_v = interpolated(fields, U, p, i, j, f) * inv_v
    t = (0.5 * scalars[p, H]) * inv_v
    d11 = interpolated(fields, L11, p, i, j, f)
    d22 = interpolated(fields, L22, p, i, j, f)
    l12 = interpolated(fields, L12, p, i, j, f)
    l21 = interpolated(fields, L21, p, i, j, f)
    d12 = 0.5 * (l12 + l21)
    w = 0.5 * (l12 - l21)
    trace = d11 + d22
    squared = d11 * d11 + d12 * d12 + d12 * d12 + d22 * d22 - trace * trace / 3.0
    dev_t = math.sqrt(max(squared, 0.0)) * t
    return (flowing, u_v, t, 0.5 * (d11 - d22) * t, d12 * t, w * t, 0.5 * (d11 + d22) * t,
            dev_t)


@jit
def react(s0, s1, s2, s3, lam, psi, n11, g12, gw, gp, dev_t):
    """Half a reaction step of one node (see ``semi_lagrangian.react``): 4 floats."""
    a, m12, m21, pp = lam * n11, lam * g12 + gw, lam * g12 - gw, lam * gp
    q = a * a + m12 * m21
    r = math.sqrt(abs(q))
    safe_r = max(r, 1e-300)
    if q >= 0.0:
        # tanh r and log cosh r from one expm1: e^{-2r} - 1 (accurate for small r too).
        decay = math.expm1(-2.0 * safe_r)
        diagonal = 1.0
        slope = -decay / (2.0 + decay) / safe_r
        log_ratio = 2.0 * (pp + (r + math.log1p(1.0 + decay) - LOG_2))
    else:
        diagonal = math.cos(r)
        slope = math.sin(safe_r) / safe_r
        log_ratio = 2.0 * (pp + 0.0)
    # exp(min(x, 0)) is exactly 1 for x >= 0: only one of the two factors needs an exp.
    if log_ratio <= 0.0:
        in_plane, out_of_plane = math.exp(log_ratio), 1.0
    else:
        in_plane, out_of_plane = 1.0, math.exp(-log_ratio)
    e11, e12 = diagonal + slope * a, slope * m12
    e21, e22 = slope * m21, diagonal - slope * a
    c00, c01, c02 = e11 * e11 * in_plane, 2.0 * e11 * e12 * in_plane, e12 * e12 * in_plane
    c10, c11 = e11 * e21 * in_plane, (e11 * e22 + e12 * e21) * in_plane
    c12 = e12 * e22 * in_plane
    c20, c21, c22 = e21 * e21 * in_plane, 2.0 * e21 * e22 * in_plane, e22 * e22 * in_plane
    c33 = out_of_plane
    f = math.exp(-0.5 * psi * dev_t)
    g = 1.0 - f
    b0 = (c00 * f) * s0 + (c01 * f) * s1 + (c02 * f) * s2 + g * (c00 * ISO + c02 * ISO)
    b1 = (c10 * f) * s0 + (c11 * f) * s1 + (c12 * f) * s2 + g * (c10 * ISO + c12 * ISO)
    b2 = (c20 * f) * s0 + (c21 * f) * s1 + (c22 * f) * s2 + g * (c20 * ISO + c22 * ISO)
    b3 = (c33 * f) * s3 + g * (c33 * ISO)
    trace = b0 + b2 + b3
    if not trace > 0.0:
        return np.nan, np.nan, np.nan, np.nan
    scale = f / trace
    shift = g * ISO
    return b0 * scale + shift, b1 * scale, b2 * scale + shift, b3 * scale + shift


@jit
def _outside_cone(a, b, c, e):
    half = 0.5 * (a - c)
    return 0.5 * (a + c) < math.sqrt(half * half + b * b) or e < 0.0


@jit
def _psd_fraction(a, b, c, e, ha, hb, hc, he):
    """``semi_lagrangian.planar_psd_fraction`` of one node (low ``a..e``, high ``ha..he``)."""
    da, db, dc, de = ha - a, hb - b, hc - c, he - e
    if de < 0.0:
        limit = e / -de
    elif de > 0.0:
        limit = (1.0 - e) / de
    else:
        limit = 1.0
    if np.isnan(limit):
        limit = 0.0
    theta = min(max(limit, 0.0), 1.0)
    q0 = a * c - b * b
    q1 = a * dc + c * da - 2.0 * b * db
    q2 = da * dc - db * db
    at_limit = q0 + theta * (q1 + theta * q2)
    if at_limit < 0.0:
        root_of_discriminant = math.sqrt(max(q1 * q1 - 4.0 * q2 * q0, 0.0))
        if q1 > 0.0:
            root = (q1 + root_of_discriminant) / (-2.0 * q2)
        else:
            root = 2.0 * max(q0, 0.0) / (root_of_discriminant - q1)
        if np.isnan(root):
            root = 0.0
        theta = min(max(root, 0.0), theta)
    # Round-off at the cone's edge: a blend still outside falls back to linear (theta 0).
    ba, bb, bc, be = a + theta * (ha - a), b + theta * (hb - b), c + theta * (hc - c), \
        e + theta * (he - e)
    if 0.5 * (ba + bc) - math.hypot(0.5 * (ba - bc), bb) < -1e-14 or be < -1e-14:
        return 0.0
    return theta


@jit
def react_and_advect(start, old, new, i, f_old, f_new, last, fields, scalars, lam, psi, carry,
                     active, invalid, failed, counts):
    """Stage 1: react the start row ``old`` ``(P, nx, 4)`` for half a step with its own
    coefficients (``lam, psi`` ``(P, nx)`` at ``old``), then write into ``new`` the limited
    cubic values at the departure points of the landing row's nodes, and into ``carry``
    ``(P, 3, nx)`` lam and psi interpolated linearly there and the departure points.
    Returns 0."""
    n_problems, nx = old.shape[0], old.shape[1]
    reacted = np.empty((4, nx))
    u_v_sum = np.empty(nx)
    for p in range(n_problems):
        if not active[p]:
            new[p] = old[p]
            continue
        for j in range(nx):
            _, _, _, n11, g12, gw, gp, dev_t = row_coefficients(fields, scalars, p, i, j,
                                                                f_old)
            r0, r1, r2, r3 = react(old[p, j, 0], old[p, j, 1], old[p, j, 2], old[p, j, 3],
                                   lam[p, j], psi[p, j], n11, g12, gw, gp, dev_t)
            reacted[0, j], reacted[1, j], reacted[2, j], reacted[3, j] = r0, r1, r2, r3
        feet = carry[p, 2]  # kept for the landing stage's dependence test
        departure_feet(fields, scalars[p, THRESHOLD], scalars[p, H] / scalars[p, DX], p, i,
                       f_old, f_new, feet, u_v_sum)
        for j in range(nx):
            _interpolate(reacted, feet[j], nx, new, p, j)
            # The first half's (lam, psi) at the departure point, for the second half.
            left = min(int(feet[j]), nx - 2)
            alpha = feet[j] - left
            carry[p, 0, j] = lam[p, left] + alpha * (lam[p, left + 1] - lam[p, left])
            carry[p, 1, j] = psi[p, left] + alpha * (psi[p, left + 1] - psi[p, left])
    return 0


@jit
def _interpolate(s, xi, nx, out, p, j):
    """Limited cubic value of the component-major row ``s`` ``(4, nx)`` at ``xi`` into
    ``out[p, j]`` (``semi_lagrangian.interpolate_limited``, planar)."""
    if nx < 4:
        left = min(int(xi), nx - 2)
        alpha = xi - left
        for c in range(4):
            out[p, j, c] = s[c, left] + alpha * (s[c, left + 1] - s[c, left])
        return
    first = min(max(int(xi) - 1, 0), nx - 4)
    t = xi - first
    t1, t2, t3 = t - 1.0, t - 2.0, t - 3.0
    t_t1 = t * t1
    t2_t3 = t2 * t3
    w0 = t1 * t2_t3 * (-1.0 / 6.0)
    w1 = t * t2_t3 * 0.5
    w2 = t_t1 * t3 * -0.5
    w3 = t_t1 * t2 * (1.0 / 6.0)
    c0 = w0 * s[0, first] + w1 * s[0, first + 1] + w2 * s[0, first + 2] + w3 * s[0, first + 3]
    c1 = w0 * s[1, first] + w1 * s[1, first + 1] + w2 * s[1, first + 2] + w3 * s[1, first + 3]
    c2 = w0 * s[2, first] + w1 * s[2, first + 1] + w2 * s[2, first + 2] + w3 * s[2, first + 3]
    c3 = w0 * s[3, first] + w1 * s[3, first + 1] + w2 * s[3, first + 2] + w3 * s[3, first + 3]
    if not _outside_cone(c0, c1, c2, c3):
        out[p, j, 0], out[p, j, 1], out[p, j, 2], out[p, j, 3] = c0, c1, c2, c3
        return
    left = min(int(xi), nx - 2)
    alpha = xi - left
    l0 = s[0, left] + alpha * (s[0, left + 1] - s[0, left])
    l1 = s[1, left] + alpha * (s[1, left + 1] - s[1, left])
    l2 = s[2, left] + alpha * (s[2, left + 1] - s[2, left])
    l3 = s[3, left] + alpha * (s[3, left + 1] - s[3, left])
    theta = _psd_fraction(l0, l1, l2, l3, c0, c1, c2, c3)
    out[p, j, 0] = l0 + theta * (c0 - l0)
    out[p, j, 1] = l1 + theta * (c1 - l1)
    out[p, j, 2] = l2 + theta * (c2 - l2)
    out[p, j, 3] = l3 + theta * (c3 - l3)


@jit
def react_and_land(start, old, new, i, f_old, f_new, last, fields, scalars, lam, psi, carry,
                   active, invalid, failed, counts):
    """Stage 2: react the interpolated row ``old`` for half a step with the landing row's
    coefficients into ``new``; nodes that do not flow on the landing row keep ``start``;
    then the driver's tests (:func:`kernels.land`).  Returns the number of active problems
    whose row needs the Python failure policy.

    Second order for a law that depends on A: with ``lam, psi`` the law at ``old`` (the
    step's midpoint state) and ``carry`` the first half's values at the departure point,
    this half takes ``2 lam - carry``, and ``2 psi - carry`` kept >= 0 where both are (as
    ``SemiLagrangian.step``; for a constant law these are the constants exactly)."""
    n_problems, nx = old.shape[0], old.shape[1]
    u_v_sum = np.empty(nx)
    bad = 0
    for p in range(n_problems):
        if not active[p]:
            new[p] = start[p]
            continue
        for j in range(nx):
            flowing, _, _, n11, g12, gw, gp, dev_t = row_coefficients(fields, scalars, p, i,
                                                                       j, f_new)
            if flowing:
                psi_first = carry[p, 1, j]
                psi_second = 2.0 * psi[p, j] - psi_first
                if psi[p, j] >= 0.0 and psi_first >= 0.0:
                    psi_second = max(psi_second, 0.0)
                r0, r1, r2, r3 = react(old[p, j, 0], old[p, j, 1], old[p, j, 2],
                                       old[p, j, 3], 2.0 * lam[p, j] - carry[p, 0, j],
                                       psi_second, n11, g12, gw, gp, dev_t)
                new[p, j, 0], new[p, j, 1], new[p, j, 2], new[p, j, 3] = r0, r1, r2, r3
            else:
                for c in range(4):
                    new[p, j, c] = start[p, j, c]
        if land(start, new, p, i, f_old, f_new, last, fields, scalars, invalid, failed,
                counts, carry[p, 2], u_v_sum, True):
            bad += 1
    return bad
