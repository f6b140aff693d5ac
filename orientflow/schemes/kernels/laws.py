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

from orientflow.schemes.kernels import jit

CONSTANT, LINEAR_ZETA, FLOW_TYPE, PIECEWISE_CUBIC = range(4)
# Law.compiled_form's kind names -> the codes the kernels branch on.
KINDS = {"linear_zeta": LINEAR_ZETA, "flow_type": FLOW_TYPE,
         "piecewise_cubic": PIECEWISE_CUBIC}
READS_FLOW = frozenset({FLOW_TYPE})
R_G = 0  # the column of a problem's parameters that holds its scene's r_g
STRAIN, SPIN, XI = range(3)  # rows of the flow inputs: |D'|, |W| (1/s), the flow type
ISO = 1.0 / 3.0


@jit
def planar_zeta(s0, s1, s2, s3):
    """``zeta = sqrt(3/2) |A - I/3|_F`` of a planar state (:func:`orientflow.tensors.zeta`,
    its terms in the same order)."""
    d0, d2, d3 = s0 - ISO, s2 - ISO, s3 - ISO
    return math.sqrt(1.5 * (d0 * d0 + s1 * s1 + s1 * s1 + d2 * d2 + d3 * d3))


@jit
def _piecewise_cubic(form, first, n_knots, offset, x):
    """A piecewise cubic at ``x`` (clamped to its knots): knots ``form[first:first +
    n_knots]``, coefficients ``(4, n_knots - 1)`` row-major from ``form[offset]``, highest
    power first, in the local variable ``x - knot`` (scipy's ``PPoly``, summed as it does:
    lowest power first)."""
    if x != x:  # NaN in, NaN out (as np.clip and PPoly)
        return x
    x = min(max(x, form[first]), form[first + n_knots - 1])
    intervals = n_knots - 1
    k = 0
    while k < intervals - 1 and x >= form[first + k + 1]:
        k += 1
    s = x - form[first + k]
    value, power = 0.0, 1.0
    for order in range(4):
        value = value + form[offset + (3 - order) * intervals + k] * power
        power *= s
    return value


@jit
def law_at(kind, form, s0, s1, s2, s3, strain, spin, xi):
    """``(lam, psi)`` of the law of code ``kind`` with parameters ``form`` (``r_g`` first)
    at one node's planar state and kinematic inputs (``|D'|``, ``|W|`` in 1/s, the flow type
    ``xi``)."""
    r_g = form[R_G]
    zeta = planar_zeta(s0, s1, s2, s3)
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
        n_knots = int(form[1])
        size = 4 * (n_knots - 1)
        f = _piecewise_cubic(form, 2, n_knots, 2 + n_knots, zeta)
        g = _piecewise_cubic(form, 2, n_knots, 2 + n_knots + size, zeta)
        return r_g * f, g
    return math.nan, math.nan  # an unknown code: the march's tests then stop the problem


@jit
def _flow_at(flow, c, p, i, j, f):
    """Input ``c`` of ``flow[p]`` at node ``j``, fraction ``f`` of interval ``i``, linear in
    y as :func:`orientflow.schemes.problem.flow_row`."""
    if f == 0.0 or i + 1 >= flow.shape[2]:
        return flow[p, c, i, j]
    if f == 1.0:
        return flow[p, c, i + 1, j]
    return (1.0 - f) * flow[p, c, i, j] + f * flow[p, c, i + 1, j]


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
        for j in range(states.shape[1]):
            strain, spin, xi = 0.0, 0.0, 0.0
            if reads_flow:
                strain = _flow_at(flow, STRAIN, p, i, j, f)
                spin = _flow_at(flow, SPIN, p, i, j, f)
                xi = _flow_at(flow, XI, p, i, j, f)
            lam[p, j], psi[p, j] = law_at(kind, form, states[p, j, 0], states[p, j, 1],
                                          states[p, j, 2], states[p, j, 3], strain, spin, xi)
