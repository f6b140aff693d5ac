"""Compiled forms of the shipped laws: ``(lam, psi)`` per node inside the march kernels.

A law that depends on A is otherwise evaluated in numpy between the kernels' stages, one
Python call per stage and row (:mod:`orientflow.schemes.compiled_march`).  A shipped law
offers a compiled form instead (:meth:`orientflow.laws.base.Law.compiled_form`): the name
of a kind listed in :data:`KINDS` and a flat array of floats.  The kernels take a batch's
forms as data -- one kind code per problem and one row of parameters -- and
:func:`law_at` branches on the code, so numba compiles one kernel for every law and its
on-disk cache keeps working (a law passed as a jitted function would compile one
specialisation per function, and numba cannot cache first-class function values).  A law
without a compiled form (a plugin) stays on the numpy path.

The arithmetic follows each law's ``compute`` operation by operation, so the values agree
with the numpy law to round-off (``tests/test_compiled_laws.py``).

Per problem ``p``: ``kinds[p]`` a code (:data:`CONSTANT` for a law whose ``(lam, psi)``
the driver filled in once), ``parameters[p]`` ``(K,)`` with the scene's ``r_g`` in column
:data:`R_G` and the law's form after it, ``flow[p]`` ``(3, ny, nx)`` the law's kinematic
inputs on the grid rows (:data:`STRAIN`, :data:`SPIN`, :data:`XI`; only for a kind in
:data:`READS_FLOW`).
"""

from __future__ import annotations

import math

from orientflow.schemes.kernels import inlined, jit

CONSTANT, LINEAR_ZETA, FLOW_TYPE, PIECEWISE_CUBIC = range(4)
# Law.compiled_form's kind names -> the codes the kernels branch on.
KINDS = {"linear_zeta": LINEAR_ZETA, "flow_type": FLOW_TYPE,
         "piecewise_cubic": PIECEWISE_CUBIC}
READS_FLOW = frozenset({FLOW_TYPE})
R_G = 0  # the column of a problem's parameters that holds its scene's r_g
STRAIN, SPIN, XI = range(3)  # rows of the flow inputs: |D'|, |W| (1/s), the flow type
ISO = 1.0 / 3.0


@inlined
def law_at(kind, form, s0, s1, s2, s3, strain, spin, xi):
    """``(lam, psi)`` of the law of code ``kind`` with parameters ``form`` (``r_g`` first)
    at one node's planar state and kinematic inputs (``|D'|``, ``|W|`` in 1/s, the flow type
    ``xi``).  (One function, its helpers written out: each jitted function adds about 0.4 s
    to a cold cache's compile.  Inlined: called per node with ``form``, an array, it paid a
    call and reference counting per node.)"""
    r_g = form[R_G]
    # zeta = sqrt(3/2) |A - I/3|_F, the terms in tensors.zeta's order.
    d0, d2, d3 = s0 - ISO, s2 - ISO, s3 - ISO
    zeta = math.sqrt(1.5 * (d0 * d0 + s1 * s1 + s1 * s1 + d2 * d2 + d3 * d3))
    if kind == LINEAR_ZETA:  # laws.linear_zeta.LinearZeta.compute
        lam_a, lam_b, psi_a, psi_b, psi_c = form[1], form[2], form[3], form[4], form[5]
        lam = (lam_a - lam_b) * r_g * zeta + lam_b * r_g
        psi = (psi_a - psi_b) * abs(r_g) * zeta + (psi_b * abs(r_g) + psi_c)
        return lam, psi
    if kind == FLOW_TYPE:  # laws.flow_type.FlowType.compute
        lam_a, lam_b, lam_f = form[1], form[2], form[3]
        psi_a, psi_r, psi_f = form[4], form[5], form[6]
        lam = math.tanh(r_g * (lam_a + lam_b * (1.0 - zeta) + lam_f * xi))
        psi = psi_a * math.exp(-psi_r * r_g**2) * (1.0 + psi_f * xi)
        return lam, psi
    if kind == PIECEWISE_CUBIC:  # laws.spline.Spline.compute: lam = r_g f(zeta), psi = g(zeta)
        # form[1] knots from form[2], then f's and g's coefficients, each (4, knots - 1)
        # row-major, highest power first, in the local variable zeta - knot (scipy's PPoly,
        # summed as it does: lowest power first); zeta clamped to the knots; NaN stays NaN.
        if zeta != zeta:
            return zeta, zeta
        n_knots = int(form[1])
        intervals = n_knots - 1
        x = min(max(zeta, form[2]), form[1 + n_knots])
        k = 0
        while k < intervals - 1 and x >= form[3 + k]:
            k += 1
        local = x - form[2 + k]
        f, g = 0.0, 0.0
        for curve in range(2):
            offset = 2 + n_knots + curve * 4 * intervals
            value, power = 0.0, 1.0
            for order in range(4):
                value = value + form[offset + (3 - order) * intervals + k] * power
                power *= local
            if curve == 0:
                f = value
            else:
                g = value
        return r_g * f, g
    return math.nan, math.nan  # an unknown code: the march's tests then stop the problem


@jit
def evaluate_rows(kinds, parameters, flow, states, i, f, lam, psi, active):
    """Fill ``lam, psi`` ``(P, nx)`` of every active problem whose kind is not
    :data:`CONSTANT` from its states ``(P, nx, 4)``, with the kinematic inputs at fraction
    ``f`` of interval ``i``."""
    for p in range(states.shape[0]):
        kind = kinds[p]
        if kind == CONSTANT or not active[p]:
            continue
        reads_flow = kind == FLOW_TYPE
        form = parameters[p]
        # Linear in y as orientflow.schemes.problem.flow_row: exact on the grid rows.
        at_row = f == 0.0 or i + 1 >= flow.shape[2]
        for j in range(states.shape[1]):
            strain, spin, xi = 0.0, 0.0, 0.0
            if reads_flow and at_row:
                strain, spin, xi = flow[p, STRAIN, i, j], flow[p, SPIN, i, j], flow[p, XI, i, j]
            elif reads_flow and f == 1.0:
                strain, spin = flow[p, STRAIN, i + 1, j], flow[p, SPIN, i + 1, j]
                xi = flow[p, XI, i + 1, j]
            elif reads_flow:
                strain = (1.0 - f) * flow[p, STRAIN, i, j] + f * flow[p, STRAIN, i + 1, j]
                spin = (1.0 - f) * flow[p, SPIN, i, j] + f * flow[p, SPIN, i + 1, j]
                xi = (1.0 - f) * flow[p, XI, i, j] + f * flow[p, XI, i + 1, j]
            lam[p, j], psi[p, j] = law_at(kind, form, states[p, j, 0], states[p, j, 1],
                                          states[p, j, 2], states[p, j, 3], strain, spin, xi)
