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

from orientflow.schemes.kernels import inlined, jit
from orientflow.schemes.kernels.shared import (
    GRID,
    copy_states,
    departure_feet,
    flowing_at,
    interpolated,
    land,
)

L11, L12, L21, L22, U, V, L33 = range(7)
THRESHOLD, DX, H, BOUND = range(4)
# semi_lagrangian.exponential's constants, written here because the kernel cache is keyed on
# this file's text (tests/test_semi_lagrangian_step.py checks they agree): the norm after
# scaling, the cap on squarings, 1/k! of the Taylor polynomial.
EXPONENTIAL_NORM = 0.25
MAX_SQUARINGS = 1100
TAYLOR_3, TAYLOR_4, TAYLOR_5, TAYLOR_6, TAYLOR_7, TAYLOR_8, TAYLOR_9, TAYLOR_10, TAYLOR_11, \
    TAYLOR_12 = (1.0 / math.factorial(k) for k in range(3, 13))
# The Taylor series of the action exp(t K) s (:func:`react`) for row-sum norms up to
# ACTION_NORM, its terms up to the first whose bound norm^k / k! is below ACTION_TAIL left
# out (for norm <= 1 the tail is at most twice that, relative to the start's |s| <= 1: the
# round-off of the sum); INVERSES[k] = 1 / k, enough of them for norm 1 (19 terms).
ACTION_NORM = 1.0
ACTION_TAIL = 2.0 ** -53
INVERSES = tuple(1.0 / max(k, 1) for k in range(24))


@inlined
def row_coefficients(fields, scalars, p, i, j, f):
    """``(flowing, u/v, t, t d11, t d12, t d22, t d33, t w, |D'| t)`` of node ``j`` at
    fraction ``f`` of interval ``i`` (``t = h / (2 v)``; zeros where stagnant; ``d33`` the
    hoop rate of axisymmetric flow, see ``semi_lagrangian.planar_operator``).  On a grid row
    (``f`` 0 or 1) read from ``fields``' rows from ``GRID`` on (:func:`fill_grid_rows`): each
    grid row is a step's landing row and the next step's start row."""
    if f == 0.0 or f == 1.0:
        row = i if f == 0.0 else i + 1
        return (fields[p, GRID, row, j] > 0.0, fields[p, GRID + 1, row, j],
                fields[p, GRID + 2, row, j], fields[p, GRID + 3, row, j],
                fields[p, GRID + 4, row, j], fields[p, GRID + 5, row, j],
                fields[p, GRID + 6, row, j], fields[p, GRID + 7, row, j],
                fields[p, GRID + 8, row, j])
    return _coefficients_at(fields, scalars, p, i, j, f)


@jit
def _coefficients_at(fields, scalars, p, i, j, f):
    """:func:`row_coefficients` computed from the velocity fields."""
    return _coefficients_of(
        flowing_at(fields, V, scalars[p, THRESHOLD], p, i, j, f),
        interpolated(fields, V, p, i, j, f), interpolated(fields, U, p, i, j, f),
        interpolated(fields, L11, p, i, j, f), interpolated(fields, L12, p, i, j, f),
        interpolated(fields, L21, p, i, j, f), interpolated(fields, L22, p, i, j, f),
        interpolated(fields, L33, p, i, j, f), scalars[p, H])


@jit
def _coefficients_of(flowing, v, u, d11, l12, l21, d22, d33, h):
    """:func:`row_coefficients` of one node from its velocity ``u, v`` and gradient."""
    inv_v = 1.0 / v if flowing else 0.0
    u_v = u * inv_v
    t = (0.5 * h) * inv_v
    d12 = 0.5 * (l12 + l21)
    w = 0.5 * (l12 - l21)
    trace = d11 + d22 + d33
    squared = (d11 * d11 + d12 * d12 + d12 * d12 + d22 * d22 + d33 * d33
               - trace * trace / 3.0)
    dev_t = math.sqrt(max(squared, 0.0)) * t
    return flowing, u_v, t, d11 * t, d12 * t, d22 * t, d33 * t, w * t, dev_t


@jit
def fill_grid_rows(fields, scalars):
    """Fill ``fields[:, GRID:]`` ``(P, GRID_ROWS, ny, nx)`` with :func:`row_coefficients`
    on every grid row (flowing as 1.0 or 0.0), from the velocity fields ``fields[:, :GRID]``
    and ``scalars``; before a march."""
    for p in range(fields.shape[0]):
        threshold, h = scalars[p, THRESHOLD], scalars[p, H]
        for i in range(fields.shape[2]):
            for j in range(fields.shape[3]):
                v = fields[p, V, i, j]
                flowing, u_v, t, td11, td12, td22, td33, tw, dev_t = _coefficients_of(
                    v > threshold, v, fields[p, U, i, j], fields[p, L11, i, j],
                    fields[p, L12, i, j], fields[p, L21, i, j], fields[p, L22, i, j],
                    fields[p, L33, i, j], h)
                fields[p, GRID, i, j] = 1.0 if flowing else 0.0
                fields[p, GRID + 1, i, j], fields[p, GRID + 2, i, j] = u_v, t
                fields[p, GRID + 3, i, j], fields[p, GRID + 4, i, j] = td11, td12
                fields[p, GRID + 5, i, j], fields[p, GRID + 6, i, j] = td22, td33
                fields[p, GRID + 7, i, j], fields[p, GRID + 8, i, j] = tw, dev_t


@jit
def _product(a, b, out):
    """``out = a @ b`` for 4x4 arrays."""
    for r in range(4):
        for c in range(4):
            total = 0.0
            for k in range(4):
                total += a[r, k] * b[k, c]
            out[r, c] = total


@jit
def propagator(lam, psi, td11, td12, td22, td33, tw, dev_t, work):
    """``exp(t K)`` of one node up to a positive scalar into ``work[0]`` (``work``
    ``(6, 4, 4)``): ``semi_lagrangian.planar_operator`` and ``exponential``."""
    K, Y2, Y3, Y4, low, high = work[0], work[1], work[2], work[3], work[4], work[5]
    m11, m22, m33 = lam * td11, lam * td22, lam * td33
    m12, m21 = lam * td12 + tw, lam * td12 - tw
    c = psi * dev_t
    third = c / 3.0
    for r in range(4):
        for k in range(4):
            K[r, k] = 0.0
    K[0, 0], K[0, 1], K[0, 2], K[0, 3] = 2.0 * m11 - c + third, 2.0 * m12, third, third
    K[1, 0], K[1, 1], K[1, 2] = m21, m11 + m22 - c, m12
    K[2, 0], K[2, 1], K[2, 2], K[2, 3] = third, 2.0 * m21, 2.0 * m22 - c + third, third
    K[3, 0], K[3, 2], K[3, 3] = third, third, 2.0 * m33 - c + third
    mean = (K[0, 0] + K[1, 1] + K[2, 2] + K[3, 3]) / 4.0
    for r in range(4):
        K[r, r] -= mean
    norm = 0.0
    for r in range(4):
        norm = max(norm, abs(K[r, 0]) + abs(K[r, 1]) + abs(K[r, 2]) + abs(K[r, 3]))
    squarings = 0
    if norm > EXPONENTIAL_NORM:  # False for NaN, which then propagates
        squarings = min(int(math.ceil(math.log2(norm / EXPONENTIAL_NORM))), MAX_SQUARINGS)
    scale = 2.0 ** -squarings
    for r in range(4):
        for k in range(4):
            K[r, k] *= scale
    Y = K
    _product(Y, Y, Y2)
    _product(Y2, Y, Y3)
    _product(Y2, Y2, Y4)
    for r in range(4):
        for k in range(4):
            high[r, k] = (TAYLOR_9 * Y[r, k] + TAYLOR_10 * Y2[r, k] + TAYLOR_11 * Y3[r, k]
                          + TAYLOR_12 * Y4[r, k])
        high[r, r] += TAYLOR_8
    _product(Y4, high, low)
    for r in range(4):
        for k in range(4):
            high[r, k] = (TAYLOR_5 * Y[r, k] + TAYLOR_6 * Y2[r, k] + TAYLOR_7 * Y3[r, k]
                          + low[r, k])
        high[r, r] += TAYLOR_4
    _product(Y4, high, low)
    # The polynomial into Y2's place (Y is K, work[0], which receives the result).
    for r in range(4):
        for k in range(4):
            Y2[r, k] = Y[r, k] + 0.5 * Y2[r, k] + TAYLOR_3 * Y3[r, k] + low[r, k]
        Y2[r, r] += 1.0
    for _ in range(squarings):
        _product(Y2, Y2, Y3)
        largest = 0.0
        for r in range(4):
            for k in range(4):
                largest = max(largest, abs(Y3[r, k]))
        for r in range(4):
            for k in range(4):
                Y2[r, k] = Y3[r, k] / largest
    for r in range(4):
        for k in range(4):
            K[r, k] = Y2[r, k]


@inlined
def _operator(lam, psi, td11, td12, td22, td33, tw, dev_t):
    """``t K`` of one node (``semi_lagrangian.planar_operator``; ``K[1, 3] = K[3, 1] = 0``)
    with its diagonal mean taken out, as :func:`propagator`: its distinct entries ``(k00,
    k01, k10, k11, k12, k21, k22, k33, third)`` (``third``: ``K[0, 2], K[0, 3], K[2, 0],
    K[2, 3], K[3, 0], K[3, 2]``) and its row-sum norm."""
    m11, m22, m33 = lam * td11, lam * td22, lam * td33
    m12, m21 = lam * td12 + tw, lam * td12 - tw
    c = psi * dev_t
    third = c / 3.0
    k00, k11 = 2.0 * m11 - c + third, m11 + m22 - c
    k22, k33 = 2.0 * m22 - c + third, 2.0 * m33 - c + third
    mean = (k00 + k11 + k22 + k33) / 4.0
    k00, k11, k22, k33 = k00 - mean, k11 - mean, k22 - mean, k33 - mean
    k01, k12, k10, k21 = 2.0 * m12, m12, m21, 2.0 * m21
    norm = max(abs(k00) + abs(k01) + 2.0 * abs(third), abs(k10) + abs(k11) + abs(k12),
               abs(k21) + abs(k22) + 2.0 * abs(third), 2.0 * abs(third) + abs(k33))
    return k00, k01, k10, k11, k12, k21, k22, k33, third, norm


@inlined
def _degree(norm):
    """The Taylor action's degree for a ``t K`` of row-sum norm ``norm``: the first term
    left out is the first whose bound ``norm^k / k!`` is below round-off
    (``ACTION_TAIL``); 0 beyond ``ACTION_NORM`` (and for NaN), where the exponential
    (:func:`propagator`) is used instead."""
    if not norm <= ACTION_NORM:
        return 0
    degree, bound = 0, 1.0
    while bound > ACTION_TAIL:
        degree += 1
        bound *= norm * INVERSES[degree]
    return degree


@inlined
def _horner(s0, s1, s2, s3, b0, b1, b2, b3, k00, k01, k10, k11, k12, k21, k22, k33, third,
            scale):
    """One Horner step of the Taylor action: ``s + scale t K b`` (4 floats)."""
    return (s0 + (k00 * b0 + k01 * b1 + third * (b2 + b3)) * scale,
            s1 + (k10 * b0 + k11 * b1 + k12 * b2) * scale,
            s2 + (k21 * b1 + k22 * b2 + third * (b0 + b3)) * scale,
            s3 + (third * (b0 + b2) + k33 * b3) * scale)


@jit
def _exponential_action(s0, s1, s2, s3, lam, psi, td11, td12, td22, td33, tw, dev_t, work):
    """``exp(t K) s`` up to a positive scalar by the exponential (:func:`propagator`)."""
    propagator(lam, psi, td11, td12, td22, td33, tw, dev_t, work)
    P = work[0]
    return (P[0, 0] * s0 + P[0, 1] * s1 + P[0, 2] * s2 + P[0, 3] * s3,
            P[1, 0] * s0 + P[1, 1] * s1 + P[1, 2] * s2 + P[1, 3] * s3,
            P[2, 0] * s0 + P[2, 1] * s1 + P[2, 2] * s2 + P[2, 3] * s3,
            P[3, 0] * s0 + P[3, 1] * s1 + P[3, 2] * s2 + P[3, 3] * s3)


@inlined
def _normalised(b0, b1, b2, b3, psi):
    """``B / tr B`` of a reacted node ``B``, first clamped to the positive semi-definite
    cone where ``psi >= 0`` (``semi_lagrangian.planar_clamp``); NaN where the trace is not
    positive."""
    if psi >= 0.0:
        b0, b2, b3 = max(b0, 0.0), max(b2, 0.0), max(b3, 0.0)
        bound = math.sqrt(b0 * b2)
        b1 = min(max(b1, -bound), bound)
    trace = b0 + b2 + b3
    if not trace > 0.0:
        return np.nan, np.nan, np.nan, np.nan
    return b0 / trace, b1 / trace, b2 / trace, b3 / trace


@jit
def react(s0, s1, s2, s3, lam, psi, td11, td12, td22, td33, tw, dev_t, work):
    """Half a reaction step of one node (``semi_lagrangian.react``): 4 floats.

    ``exp(t K) s`` up to a positive scalar: where the row-sum norm of ``t K`` (its diagonal
    mean taken out, :func:`_operator`) is at most ``ACTION_NORM``, as the Taylor series of
    the action on ``s`` to :func:`_degree`, summed by Horner's rule: 7 matrix-vector
    products at the thesis grid's median norm (0.02) instead of the 4x4 exponential's 5
    matrix products; beyond, by the exponential (:func:`propagator`, scaling and
    squaring).  Both are exact to round-off.  :func:`_react_row` computes the same for a
    row, bit for bit."""
    k00, k01, k10, k11, k12, k21, k22, k33, third, norm = _operator(
        lam, psi, td11, td12, td22, td33, tw, dev_t)
    degree = _degree(norm)
    if degree == 0:
        b0, b1, b2, b3 = _exponential_action(s0, s1, s2, s3, lam, psi, td11, td12, td22,
                                             td33, tw, dev_t, work)
    else:
        b0, b1, b2, b3 = s0, s1, s2, s3
        for k in range(degree - 1, 0, -1):
            b0, b1, b2, b3 = _horner(s0, s1, s2, s3, b0, b1, b2, b3, k00, k01, k10, k11, k12,
                                     k21, k22, k33, third, INVERSES[k])
    return _normalised(b0, b1, b2, b3, psi)


@jit
def _react_row(s, lam, psi, fields, scalars, p, i, f, work, out, flowing, operator, start,
               ints):
    """Half a reaction step (:func:`react`, bit for bit) of every node ``j`` of the row
    ``s`` ``(nx, 4)`` of problem ``p``, with ``lam, psi`` ``(nx,)`` and the coefficients at
    fraction ``f`` of interval ``i``, into ``out`` ``(4, nx)``; whether each node flows
    there into ``flowing`` ``(nx,)``.  A node that does not flow has zero coefficients
    (``t = 0``), so its step only normalises it.  ``operator`` ``(9, nx)``, ``start``
    ``(4, nx)`` and ``ints`` ``(4, max(nx, 32))`` (int64) are work space.

    Each node's Horner sum is a chain of dependent steps, so node by node the processor
    waits on each step (4-5x the march's arithmetic, measured); here the sums advance
    together, step ``k`` over the nodes whose degree exceeds ``k`` (the nodes sorted by
    degree, largest first), which are independent, in the same order of operations per
    node."""
    nx = s.shape[0]
    degrees, order, first, cursor = ints[0], ints[1], ints[2], ints[3]
    most = 0
    for j in range(nx):
        node_flows, _, _, td11, td12, td22, td33, tw, dev_t = row_coefficients(
            fields, scalars, p, i, j, f)
        flowing[j] = node_flows
        s0, s1, s2, s3 = s[j, 0], s[j, 1], s[j, 2], s[j, 3]
        start[0, j], start[1, j], start[2, j], start[3, j] = s0, s1, s2, s3
        k00, k01, k10, k11, k12, k21, k22, k33, third, norm = _operator(
            lam[j], psi[j], td11, td12, td22, td33, tw, dev_t)
        degree = _degree(norm)
        if degree == 0:
            s0, s1, s2, s3 = _exponential_action(s0, s1, s2, s3, lam[j], psi[j], td11,
                                                 td12, td22, td33, tw, dev_t, work)
        operator[0, j], operator[1, j], operator[2, j], operator[3, j] = k00, k01, k10, k11
        operator[4, j], operator[5, j], operator[6, j] = k12, k21, k22
        operator[7, j], operator[8, j] = k33, third
        out[0, j], out[1, j], out[2, j], out[3, j] = s0, s1, s2, s3
        degrees[j] = degree
        most = max(most, degree)
    # The nodes by degree, largest first, into order: a counting sort on the bucket most -
    # degree; first[b] is where bucket b starts, so the first first[most - k] nodes of
    # order are those whose degree exceeds k.
    for b in range(most + 2):
        first[b] = 0
    for j in range(nx):
        first[most - degrees[j] + 1] += 1
    for b in range(1, most + 2):
        first[b] += first[b - 1]
    for b in range(most + 1):
        cursor[b] = first[b]
    for j in range(nx):
        b = most - degrees[j]
        order[cursor[b]] = j
        cursor[b] += 1
    for k in range(most - 1, 0, -1):
        scale = INVERSES[k]
        for n in range(first[most - k]):
            j = order[n]
            out[0, j], out[1, j], out[2, j], out[3, j] = _horner(
                start[0, j], start[1, j], start[2, j], start[3, j], out[0, j], out[1, j],
                out[2, j], out[3, j], operator[0, j], operator[1, j], operator[2, j],
                operator[3, j], operator[4, j], operator[5, j], operator[6, j],
                operator[7, j], operator[8, j], scale)
    for j in range(nx):
        out[0, j], out[1, j], out[2, j], out[3, j] = _normalised(
            out[0, j], out[1, j], out[2, j], out[3, j], psi[j])


@inlined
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
    cubic values at the departure points of the landing row's nodes (limited linear
    extrapolation beyond the row's ends), and into ``carry`` ``(P, 3, nx)`` lam and psi
    interpolated linearly there (clamped to the row) and the departure points.
    Returns 0."""
    n_problems, nx = old.shape[0], old.shape[1]
    reacted = np.empty((4, nx))
    flowing = np.empty(nx, dtype=np.bool_)
    u_v_sum = np.empty(nx)
    work = np.empty((6, 4, 4))
    operator, start_row = np.empty((9, nx)), np.empty((4, nx))
    ints = np.empty((4, max(nx, 32)), np.int64)
    for p in range(n_problems):
        if not active[p]:
            copy_states(new, old, p)
            continue
        _react_row(old[p], lam[p], psi[p], fields, scalars, p, i, f_old, work, reacted,
                   flowing, operator, start_row, ints)
        feet = carry[p, 2]  # for the landing stage's dependence test
        departure_feet(fields, scalars[p, THRESHOLD], scalars[p, H] / scalars[p, DX], p, i,
                       f_old, f_new, feet, u_v_sum, False)
        for j in range(nx):
            _interpolate(reacted, feet[j], nx, new, p, j)
            on_row = min(max(feet[j], 0.0), nx - 1.0)
            # The first half's (lam, psi) at the departure point, for the second half.
            left = min(int(on_row), nx - 2)
            alpha = on_row - left
            carry[p, 0, j] = lam[p, left] + alpha * (lam[p, left + 1] - lam[p, left])
            carry[p, 1, j] = psi[p, left] + alpha * (psi[p, left + 1] - psi[p, left])
    return 0


@inlined
def _interpolate(s, xi, nx, out, p, j):
    """Limited cubic value of the component-major row ``s`` ``(4, nx)`` at ``xi`` into
    ``out[p, j]``; beyond the row's ends the limited linear extrapolation
    (``semi_lagrangian.interpolate_limited``, planar)."""
    if xi < 0.0 or xi > nx - 1.0:
        end = 0 if xi < 0.0 else nx - 1
        left = 0 if xi < 0.0 else nx - 2
        alpha = xi - left
        l0 = s[0, left] + alpha * (s[0, left + 1] - s[0, left])
        l1 = s[1, left] + alpha * (s[1, left + 1] - s[1, left])
        l2 = s[2, left] + alpha * (s[2, left + 1] - s[2, left])
        l3 = s[3, left] + alpha * (s[3, left + 1] - s[3, left])
        _blend(s[0, end], s[1, end], s[2, end], s[3, end], l0, l1, l2, l3, out, p, j)
        return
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
    left = min(int(xi), nx - 2)
    alpha = xi - left
    l0 = s[0, left] + alpha * (s[0, left + 1] - s[0, left])
    l1 = s[1, left] + alpha * (s[1, left + 1] - s[1, left])
    l2 = s[2, left] + alpha * (s[2, left + 1] - s[2, left])
    l3 = s[3, left] + alpha * (s[3, left + 1] - s[3, left])
    _blend(l0, l1, l2, l3, c0, c1, c2, c3, out, p, j)


@inlined
def _blend(l0, l1, l2, l3, h0, h1, h2, h3, out, p, j):
    """``low + theta (high - low)`` into ``out[p, j]`` with the largest positive
    semi-definite ``theta`` in [0, 1] (``semi_lagrangian._limited``; ``low`` realisable)."""
    if not _outside_cone(h0, h1, h2, h3):
        out[p, j, 0], out[p, j, 1], out[p, j, 2], out[p, j, 3] = h0, h1, h2, h3
        return
    theta = _psd_fraction(l0, l1, l2, l3, h0, h1, h2, h3)
    out[p, j, 0] = l0 + theta * (h0 - l0)
    out[p, j, 1] = l1 + theta * (h1 - l1)
    out[p, j, 2] = l2 + theta * (h2 - l2)
    out[p, j, 3] = l3 + theta * (h3 - l3)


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
    reacted = np.empty((4, nx))
    flowing = np.empty(nx, dtype=np.bool_)
    lam_second, psi_second = np.empty(nx), np.empty(nx)
    u_v_sum = np.empty(nx)
    work = np.empty((6, 4, 4))
    operator, start_row = np.empty((9, nx)), np.empty((4, nx))
    ints = np.empty((4, max(nx, 32)), np.int64)
    bad = 0
    for p in range(n_problems):
        if not active[p]:
            copy_states(new, start, p)
            continue
        for j in range(nx):
            psi_first = carry[p, 1, j]
            lam_second[j] = 2.0 * lam[p, j] - carry[p, 0, j]
            psi_second[j] = 2.0 * psi[p, j] - psi_first
            if psi[p, j] >= 0.0 and psi_first >= 0.0:
                psi_second[j] = max(psi_second[j], 0.0)
        # (A node not flowing on the landing row is reacted too, and keeps start below.)
        _react_row(old[p], lam_second, psi_second, fields, scalars, p, i, f_new, work,
                   reacted, flowing, operator, start_row, ints)
        for j in range(nx):
            for c in range(4):
                new[p, j, c] = reacted[c, j] if flowing[j] else start[p, j, c]
        if land(start, new, p, i, f_old, f_new, last, fields, scalars, invalid, failed,
                counts, carry[p, 2], u_v_sum, True):
            bad += 1
    return bad


# What the driver marches with (orientflow.schemes.kernels.load): the stages, and this
# scheme's code in the whole-march loop (orientflow.schemes.kernels.march.march_rows).
STAGES = (react_and_advect, react_and_land)
FUSED = 1
