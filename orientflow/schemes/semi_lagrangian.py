"""Semi-Lagrangian march: realisable by construction, for any velocity field and step.

The steady problem ``u dA/dx + v dA/dy = F(A, L)`` is an ODE along each characteristic
``dx/dy = u/v``: ``dA/dt = F(A, L)`` in the time ``dt = dy / v`` a grain takes to fall by
``dy``.  One step from row ``y`` to row ``y + h`` is a Strang splitting of the advection along
the characteristics and the node-local model:

1. half a *reaction step* (y-length ``h/2``, time ``t = h / (2 v)``) at every node of the
   start row, with that row's coefficients (:func:`react`);
2. *advection*: node ``x_j`` of the new row takes the value at its departure point
   ``x_j - delta_j`` on the start row
   (:func:`~orientflow.schemes.characteristics.departure_points`: ``delta`` by the midpoint
   rule from ``u/v`` of both rows), by four-point (cubic Lagrange) interpolation limited
   towards linear interpolation just enough to stay positive semi-definite; a foot beyond
   an end of the row (inflow through a side edge of the window) takes the linear
   extrapolation of the row's two end nodes, limited towards the end node in the same way
   (:func:`interpolate_limited`);
3. half a reaction step at every node of the new row, with its coefficients.

The reaction step is the exact flow, for frozen coefficients, of the whole model: with
``A = B / tr B`` eq. 2.12 is linear in the unnormalised B,
``dB/dt = M B + B M^T - c (B - tr(B) I/3)``, ``M = W + lam D``, ``c = psi |D'|`` (``D``
includes the hoop rate ``L33 = u/r`` of axisymmetric flow), so one step is
``B -> exp(t K) B`` with ``K`` the ``m x m`` matrix of that map on packed states
(:func:`planar_operator`, :func:`general_operator`) and then ``A = B / tr B``.  The
exponential (:func:`exponential`) is computed per node by scaling and squaring, each matrix
with its own number of squarings and rescaled as it goes, so it is accurate (to about
1e-14) and finite for any ``|D'| t``: a long step at a slow node lands on the local steady
state (the dominant eigenvector of K), not on ``I/3`` as a step split into relaxation and
congruence would.  For a law that does not depend on A the exponentials are computed once
per row, vectorised over all rows (:meth:`SemiLagrangian.prepare`).

**Realisable by construction.**  The exact step keeps B positive semi-definite for
``psi >= 0`` (``K`` generates a congruence plus the positive map ``c tr(B) I/3``), and the
normalisation gives trace 1; the computed step misses the cone by round-off at most (an
aligned state's zero eigenvalue), which a final clamp of B onto the cone removes
(:func:`planar_clamp`, :func:`general_clamp`).  Linear interpolation is a convex combination
of the row's tensors, and the limited cubic value is positive semi-definite by the choice of
the limiter, with trace 1 because the interpolation weights sum to 1.  No step size
restriction enters: the departure point may be anywhere on the row.  A law with ``psi < 0``
makes the model itself leave the realisable set; the scheme does not clamp there, returns
what the model gives and the driver's failure policy
(:func:`orientflow.schemes.march.solve`) flags the non-realisable nodes.

**Another closure** (``SolveOptions.closure`` other than ``"quadratic"``): the B form is
no longer linear; each half reaction step is the exact flow of the operator with the
closure's term frozen at a midpoint state (:meth:`SemiLagrangian._react_depending_on_A`),
second order, not realisable by construction, and not clamped (docs/model.md section 11).

**Accuracy.**  Second order in y (Strang splitting, midpoint departure points); the cubic
interpolation is fourth order in x wherever the limiter is inactive, which on smooth
realisable fields is everywhere away from perfectly aligned states (the one-sided stencils at
the row's ends stay cubic).  A law that depends on A has its ``(lam, psi)`` evaluated per node
at the start state for the first half step and at the interpolated (predicted) state for the
second.

State layout: inside a step the packed states are component-major, ``(m, nx)``, so that every
operation is one numpy call over a row.  Every function below is a pure function of arrays
(no state, no caches), so that a compiled kernel can replace any of them one for one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import numpy as np

from orientflow.kinematics import PlanarRates
from orientflow.schemes.base import StatelessScheme, StepResult
from orientflow.schemes.characteristics import departure_points, linear_at, midpoint_guess
from orientflow.schemes.closure_space import closed, frozen_operator, planar_strain
from orientflow.schemes.problem import RowProblem
from orientflow.schemes.spaces import (
    GeneralSpace,
    PlanarSpace,
    PreparedRow,
    RowCoefficients,
    RowData,
)
from orientflow.tensors import deviatoric_norm, sym

# Packed components whose sum is tr A: (A11, A12, A22, A33) and (A11, A22, A33, ...).
PLANAR_TRACE = (0, 2, 3)
GENERAL_TRACE = (0, 1, 2)
_GENERAL_BASIS = GeneralSpace().unpack(np.eye(6))  # (6, 3, 3): A = sum_k s_k basis_k


# -- advection ------------------------------------------------------------------------------
def cubic_stencils(xi: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Four-point Lagrange stencils at fractional indices ``xi`` ``(k,)`` on ``n >= 4`` nodes.

    Returns:
        ``(first, weights)``: each stencil's first node ``(k,)`` (the stencil is ``first ..
        first + 3``, shifted inwards at the row's ends, so the point always lies inside it)
        and the weights ``(4, k)``, which sum to 1.
    """
    first = np.minimum(np.maximum(xi.astype(np.intp) - 1, 0), n - 4)
    t = xi - first
    t1, t2, t3 = t - 1.0, t - 2.0, t - 3.0
    t_t1 = t * t1
    t2_t3 = t2 * t3
    weights = np.empty((4, xi.shape[0]))
    np.multiply(t1 * t2_t3, -1.0 / 6.0, out=weights[0])
    np.multiply(t * t2_t3, 0.5, out=weights[1])
    np.multiply(t_t1 * t3, -0.5, out=weights[2])
    np.multiply(t_t1 * t2, 1.0 / 6.0, out=weights[3])
    return first, weights


def planar_outside_cone(s: np.ndarray) -> np.ndarray:
    """``(k,)``: component-major planar states ``(4, k)`` with a negative eigenvalue."""
    a, b, c, e = s
    return (0.5 * (a + c) < np.hypot(0.5 * (a - c), b)) | (e < 0.0)


def general_outside_cone(s: np.ndarray) -> np.ndarray:
    """``(k,)``: component-major general states ``(6, k)`` with a negative eigenvalue."""
    return np.linalg.eigvalsh(np.einsum("kn,kab->nab", s, _GENERAL_BASIS))[:, 0] < 0.0


def planar_psd_fraction(low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Largest ``theta`` in [0, 1] with ``low + theta (high - low)`` positive semi-definite.

    Component-major planar states ``(4, k)`` of trace 1, ``low`` positive semi-definite.  The
    positive semi-definite points of the segment form an interval containing 0 (the cone is
    convex): theta is limited by A33 staying in [0, 1] (linear in theta; A33 <= 1 keeps the
    in-plane trace >= 0) and then by the in-plane determinant, a quadratic in theta that is
    >= 0 at 0 and, if negative at that limit, has exactly one root before it.
    """
    a, b, c, e = low
    da, db, dc, de = high - low
    with np.errstate(divide="ignore", invalid="ignore"):
        limit = np.where(de < 0.0, e / -de, np.where(de > 0.0, (1.0 - e) / de, 1.0))
    theta = np.clip(np.nan_to_num(limit, nan=0.0), 0.0, 1.0)
    q0 = a * c - b * b
    q1 = a * dc + c * da - 2.0 * b * db
    q2 = da * dc - db * db
    at_limit = q0 + theta * (q1 + theta * q2)
    # The crossing from >= 0 to < 0, in the form without cancellation: for q1 > 0 the
    # determinant rises first, so q2 < 0 and the root is (q1 + sqrt(disc)) / (-2 q2); for
    # q1 <= 0 it is 2 q0 / (sqrt(disc) - q1) (0 when the start is singular, q0 = 0).
    root_of_discriminant = np.sqrt(np.maximum(q1 * q1 - 4.0 * q2 * q0, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        root = np.where(q1 > 0.0, (q1 + root_of_discriminant) / (-2.0 * q2),
                        2.0 * np.maximum(q0, 0.0) / (root_of_discriminant - q1))
    theta = np.where(at_limit >= 0.0, theta, np.clip(np.nan_to_num(root), 0.0, theta))
    # Round-off at the cone's edge: a blend still outside by more than it falls back to the
    # linear value (theta = 0), which is realisable.
    blend = low + theta * (high - low)
    ha, hb, hc, he = blend
    outside = (0.5 * (ha + hc) - np.hypot(0.5 * (ha - hc), hb) < -1e-14) | (he < -1e-14)
    return np.where(outside, 0.0, theta)


def general_psd_fraction(low: np.ndarray, high: np.ndarray, iterations: int = 40
                         ) -> np.ndarray:
    """:func:`planar_psd_fraction` for component-major general states ``(6, k)``.

    Bisection on theta: the smallest eigenvalue is concave along the segment, so the
    feasible set is an interval containing 0, and the bisection keeps a feasible lower end.
    """
    step = high - low
    lower, upper = np.zeros(low.shape[1]), np.ones(low.shape[1])
    inside = ~general_outside_cone(high)
    lower[inside] = 1.0
    for _ in range(iterations):
        middle = 0.5 * (lower + upper)
        feasible = ~general_outside_cone(low + middle * step)
        lower = np.where(feasible, middle, lower)
        upper = np.where(feasible, upper, middle)
    return lower


def interpolate_limited(s: np.ndarray, xi: np.ndarray, planar: bool) -> np.ndarray:
    """Values of a row's component-major states ``s`` ``(m, nx)`` at fractional indices ``xi``.

    Inside the row: cubic Lagrange interpolation, blended per node towards linear
    interpolation by the least amount that keeps the tensor positive semi-definite:
    ``lin + theta (cubic - lin)`` with the largest such ``theta`` in [0, 1] (rows of fewer
    than 4 nodes: linear).  Beyond an end of the row (the foot of a characteristic that
    entered through an inflow side edge): linear extrapolation from the two end nodes,
    blended towards the end node's value in the same way.  Linear extrapolation is
    consistent (the end node's value alone is not, and its error does not shrink under
    refinement); the blend keeps it realisable.  If the row's tensors are realisable, so is
    every value returned.  Shape ``(m, k)``.  States of several rows that share the
    indices, ``(m, b, nx)`` (a batch of inlets), give ``(m, b, k)``, each row as alone.
    """
    m, n = s.shape[0], s.shape[-1]
    beyond = np.flatnonzero((xi < 0.0) | (xi > n - 1.0))
    if beyond.size:
        xi_beyond = xi[beyond]
        xi = np.minimum(np.maximum(xi, 0.0), n - 1.0)
    if n < 4:
        values = linear_at(s, xi)
    else:
        first, weights = cubic_stencils(xi, n)
        values = (weights[0] * s[..., first] + weights[1] * s[..., first + 1]
                  + weights[2] * s[..., first + 2] + weights[3] * s[..., first + 3])
        flat = values.reshape(m, -1)  # a view: the limiter writes through it
        outside = planar_outside_cone(flat) if planar else general_outside_cone(flat)
        if outside.any():
            nodes = np.flatnonzero(outside)
            linear = linear_at(s, xi).reshape(m, -1)[:, nodes]
            flat[:, nodes] = _limited(linear, flat[:, nodes], planar)
    if beyond.size:
        # xi was clamped to the row: the end node of each foot beyond it is xi itself.
        ends = s[..., xi[beyond].astype(np.intp)]
        extrapolated = linear_at(s, xi_beyond)
        values[..., beyond] = _limited(ends.reshape(m, -1), extrapolated.reshape(m, -1),
                                       planar).reshape(ends.shape)
    return values


def _limited(low: np.ndarray, high: np.ndarray, planar: bool) -> np.ndarray:
    """``low + theta (high - low)`` with the largest ``theta`` in [0, 1] that is positive
    semi-definite (``low`` realisable); component-major ``(m, k)``."""
    inside = ~(planar_outside_cone(high) if planar else general_outside_cone(high))
    theta = (planar_psd_fraction(low, high) if planar else general_psd_fraction(low, high))
    theta = np.where(inside, 1.0, theta)
    return low + theta[None, :] * (high - low)


# -- reaction -------------------------------------------------------------------------------
# The reaction step is exp(t K) of the linear model on B, computed by scaling and squaring
# with a degree-12 Taylor polynomial of t K / 2^s, row-sum norm at most 1/4 (truncation
# below 1e-17 relative), evaluated by Paterson-Stockmeyer in five products.
EXPONENTIAL_NORM = 0.25
MAX_SQUARINGS = 1100  # enough for any finite norm below the largest float
_TAYLOR = [1.0 / np.prod(np.arange(1.0, k + 1.0)) for k in range(13)]


def planar_operator(gradient_t: np.ndarray, lam, relax_t) -> np.ndarray:
    """``t K`` of the linear model on planar packed ``B = (B11, B12, B22, B33)``, ``(..., 4, 4)``.

    ``dB/dt = M B + B M^T - c (B - tr(B) I / 3)`` with ``M = W + lam D``, ``c = psi |D'|``:
    its solution gives ``A = B / tr B`` of eq. 2.12 exactly for frozen ``(L, lam, psi)``.

    Args:
        gradient_t: ``(5, ...)`` rows ``t d11, t d12, t d22, t d33, t w`` (``d33`` the hoop
            rate of axisymmetric flow, 0 in planar flow; ``w = W12``).
        lam: ``(...)`` or scalar.
        relax_t: ``psi |D'| t`` ``(...)`` or scalar.
    """
    d11, d12, d22, d33, w = gradient_t
    m11, m22, m33 = lam * d11, lam * d22, lam * d33
    m12, m21 = lam * d12 + w, lam * d12 - w
    c = np.broadcast_to(relax_t, np.shape(m11))
    third = c / 3.0
    K = np.zeros((*np.shape(m11), 4, 4))
    K[..., 0, 0], K[..., 0, 1], K[..., 0, 2], K[..., 0, 3] = 2.0 * m11 - c + third, \
        2.0 * m12, third, third
    K[..., 1, 0], K[..., 1, 1], K[..., 1, 2] = m21, m11 + m22 - c, m12
    K[..., 2, 0], K[..., 2, 1], K[..., 2, 2], K[..., 2, 3] = third, 2.0 * m21, \
        2.0 * m22 - c + third, third
    K[..., 3, 0], K[..., 3, 2], K[..., 3, 3] = third, third, 2.0 * m33 - c + third
    return K


def general_operator(M_t: np.ndarray, relax_t) -> np.ndarray:
    """:func:`planar_operator` on general packed states: ``(..., 6, 6)`` from ``t M``
    ``(..., 3, 3)`` and ``psi |D'| t`` ``(...)``."""
    images = np.einsum("...ab,kbc->...kac", M_t, _GENERAL_BASIS)
    images = images + np.swapaxes(images, -1, -2)
    K = np.swapaxes(GeneralSpace().pack(images), -1, -2)
    c = np.broadcast_to(relax_t, M_t.shape[:-2])[..., None, None]
    trace = GeneralSpace.isotropic * 3.0  # tr B = trace . s, and tr(B) I = s-vector of I
    return K + c * (np.multiply.outer(trace, trace) / 3.0 - np.eye(6))


def squarings_needed(norm: np.ndarray) -> np.ndarray:
    """Squarings ``s`` that bring a row-sum norm to at most :data:`EXPONENTIAL_NORM`."""
    with np.errstate(divide="ignore", invalid="ignore"):
        needed = np.ceil(np.log2(norm / EXPONENTIAL_NORM))
    return np.clip(np.nan_to_num(needed, nan=0.0), 0, MAX_SQUARINGS).astype(np.intp)


def exponential(X: np.ndarray) -> np.ndarray:
    """``exp(X)`` of matrices ``(..., m, m)`` up to a positive scalar per matrix.

    The mean of the diagonal is taken out first (a scalar factor), then each matrix is
    scaled by its own ``2^-s`` to row-sum norm <= 1/4, its degree-12 Taylor polynomial
    evaluated, and squared ``s`` times, rescaled by its largest entry after each squaring so
    that nothing overflows or underflows for any norm.  One shared ``s`` would be wrong:
    a matrix squared more often than it needs loses its small entries to round-off.
    """
    m = X.shape[-1]
    shape = X.shape
    X = X.reshape(-1, m, m)
    identity = np.eye(m)
    X = X - (np.trace(X, axis1=-2, axis2=-1) / m)[:, None, None] * identity
    squarings = squarings_needed(np.abs(X).sum(axis=-1).max(axis=-1))
    Y = X * np.exp2(-squarings.astype(float))[:, None, None]
    Y2 = Y @ Y
    Y3 = Y2 @ Y
    Y4 = Y2 @ Y2
    c = _TAYLOR
    low = identity + Y + c[2] * Y2 + c[3] * Y3
    middle = c[4] * identity + c[5] * Y + c[6] * Y2 + c[7] * Y3
    high = c[8] * identity + c[9] * Y + c[10] * Y2 + c[11] * Y3 + c[12] * Y4
    E = low + Y4 @ (middle + Y4 @ high)
    for k in range(int(squarings.max(initial=0))):
        more = np.flatnonzero(squarings > k)
        squared = E[more] @ E[more]
        squared /= np.abs(squared).max(axis=(-1, -2), keepdims=True)
        E[more] = squared
    return E.reshape(shape)


def planar_clamp(B: np.ndarray, where: np.ndarray | bool) -> np.ndarray:
    """Component-major planar ``B`` ``(4, k)`` moved onto the positive semi-definite cone
    where ``where`` (``(k,)`` or a bool), in place.

    The exact step keeps B positive semi-definite for ``psi >= 0``; its computed value can
    leave an aligned state's zero eigenvalue at minus round-off, which this removes (the
    diagonal raised to >= 0, ``|B12|`` to at most ``sqrt(B11 B22)``).  For ``psi < 0`` the
    model itself leaves the cone and ``where`` is False there, so the driver sees it.
    """
    b11, b22, b33 = (np.maximum(B[k], 0.0) for k in (0, 2, 3))
    bound = np.sqrt(b11 * b22)
    clamped = (b11, np.clip(B[1], -bound, bound), b22, b33)
    for k in range(4):
        B[k] = np.where(where, clamped[k], B[k])
    return B


def general_clamp(B: np.ndarray, where: np.ndarray | bool) -> np.ndarray:
    """:func:`planar_clamp` for component-major general ``B`` ``(6, k)``: negative
    eigenvalues (of nodes where ``where``) raised to 0."""
    wanted = np.broadcast_to(where, B.shape[1:]) & np.isfinite(B).all(axis=0)
    nodes = np.flatnonzero(wanted)
    if nodes.size == 0:
        return B
    nodes = nodes[general_outside_cone(B[:, nodes])]
    if nodes.size:
        tensors = np.einsum("kn,kab->nab", B[:, nodes], _GENERAL_BASIS)
        values, vectors = np.linalg.eigh(tensors)
        fixed = np.einsum("nak,nk,nbk->nab", vectors, np.maximum(values, 0.0), vectors)
        B[:, nodes] = GeneralSpace().pack(fixed).T
    return B


def react(s: np.ndarray, propagator: np.ndarray, planar: bool, realisable: np.ndarray | bool
          ) -> np.ndarray:
    """One reaction step on component-major states ``s`` ``(m, nx)``: ``B = P s`` with the
    propagator ``P`` ``(m, m, nx)`` (:func:`exponential` of the operator), moved onto the
    cone where ``realisable`` (``psi >= 0``, ``(nx,)`` or a bool), then ``A = B / tr B``.
    A non-positive ``tr B`` (possible only outside the realisable set) gives NaN."""
    B = np.einsum("ijn,jn->in", propagator, s)
    if planar:
        planar_clamp(B, realisable)
    else:
        general_clamp(B, realisable)
    trace_rows = PLANAR_TRACE if planar else GENERAL_TRACE
    trace = B[trace_rows[0]] + B[trace_rows[1]] + B[trace_rows[2]]
    if not trace.min() > 0.0:
        trace = np.where(trace > 0.0, trace, np.nan)
    B /= trace
    return B


# -- per-row coefficients -------------------------------------------------------------------
@dataclass(frozen=True)
class CharacteristicRow(RowData):
    """Per-row coefficients of the semi-Lagrangian step; leading axes ``(...)`` = rows.

    Attributes:
        u_v: ``u / v`` ``(..., nx)``, 0 at stagnant nodes.
        midpoint: first guess of the departure midpoint, fractional index ``(..., nx)``.
        t: half-step time ``h / (2 v)`` ``(..., nx)``, s (0 at stagnant nodes).
        dev_t: ``|D'| t`` ``(..., nx)``.
        propagator: for a law that does not depend on A, the half step's ``exp(t K)``
            (:func:`exponential`), component-major ``(..., m, m, nx)``; else None.
        gradient_t: for a law that depends on A, what :meth:`SemiLagrangian._reaction`
            needs of ``t L``: planar ``(..., 5, nx)`` rows ``t d11, t d12, t d22, t d33,
            t w`` (:func:`planar_operator`); general ``t D`` ``(..., nx, 3, 3)`` with
            ``spin_t = t W``.
    """

    u_v: np.ndarray
    midpoint: np.ndarray
    t: np.ndarray
    dev_t: np.ndarray
    propagator: np.ndarray | None = None
    gradient_t: np.ndarray | None = None
    spin_t: np.ndarray | None = None


def _per_node(value, shape: tuple[int, ...]) -> np.ndarray:
    """A law's ``lam`` or ``psi`` (scalar or per node) as a float array of ``shape``."""
    value = np.asarray(value, float)
    return value if value.shape == shape else np.broadcast_to(value, shape)


def _nodes_last(array: np.ndarray, node_axis: int) -> np.ndarray:
    """Move the node axis (``node_axis``, counted like numpy) to the end, contiguous."""
    return np.ascontiguousarray(np.moveaxis(array, node_axis, -1))


# -- the scheme -----------------------------------------------------------------------------
class SemiLagrangian(StatelessScheme):
    """Semi-Lagrangian march with exact local B-form steps; see the module docstring.

    Realisable at every node for any velocity field and step when ``psi >= 0``; second order
    in y, limited cubic interpolation in x.  No options.
    """

    name = "semi_lagrangian"
    order = 2
    kernel = "semi_lagrangian"

    def options(self) -> dict[str, str]:
        return {"interpolation": "cubic Lagrange limited towards linear (positive "
                                 "semi-definite)", "departure": "midpoint rule"}

    def prepare(self, problem: RowProblem, row: RowCoefficients, h: float
                ) -> CharacteristicRow:
        """The per-row coefficients (:class:`CharacteristicRow`), vectorised over rows."""
        planar = isinstance(problem.space, PlanarSpace)
        L = row.L
        u_v = row.u * row.inv_v
        t = (0.5 * h) * row.inv_v
        D = sym(L)
        dev_t = deviatoric_norm(D) * t
        common = {"u_v": u_v, "midpoint": midpoint_guess(u_v, h / problem.dx), "t": t,
                  "dev_t": dev_t}
        # With another closure the reaction depends on A (section 11 of docs/model.md).
        constant = None if closed(problem.space) else problem.constant_parameters
        if planar:
            rates = PlanarRates.of(L)
            gradient_t = np.stack([rates.d11 * t, rates.d12 * t, rates.d22 * t,
                                   rates.d33 * t, rates.w * t], axis=-2)
            if constant is None:
                return CharacteristicRow(**common, gradient_t=gradient_t)
            lam, psi = constant
            K = planar_operator(np.moveaxis(gradient_t, -2, 0), lam, psi * dev_t)
        else:
            spin_t = (L - D) * t[..., None, None]
            strain_t = D * t[..., None, None]
            if constant is None:
                return CharacteristicRow(**common, gradient_t=strain_t, spin_t=spin_t)
            lam, psi = constant
            K = general_operator(spin_t + lam * strain_t, psi * dev_t)
        return CharacteristicRow(**common, propagator=_nodes_last(exponential(K), -3))

    def step(self, problem: RowProblem, s_old: np.ndarray, old: PreparedRow,
             new: PreparedRow, h: float, state: None) -> tuple[StepResult, None]:
        # The driver hands each step what prepare returned for its rows.
        old_row, new_row = cast(CharacteristicRow, old.data), cast(CharacteristicRow, new.data)
        planar = isinstance(problem.space, PlanarSpace)
        xi = departure_points(old_row.u_v, new_row.u_v, new_row.midpoint, h / problem.dx,
                              clamp=False)
        s = np.ascontiguousarray(s_old.T)
        if old_row.propagator is not None and new_row.propagator is not None:
            constant = problem.constant_parameters
            realisable = constant is not None and constant[1] >= 0.0
            s = react(s, old_row.propagator, planar, realisable)
            s = interpolate_limited(s, xi, planar)
            s = react(s, new_row.propagator, planar, realisable)
        else:
            lam, psi = (_per_node(value, xi.shape) for value in problem.parameters(s_old))
            s = self._react_depending_on_A(problem, s, old_row, planar, lam, psi)
            s = interpolate_limited(s, xi, planar)
            # Second order: the two halves' parameters must average to their value at the
            # step's midpoint state (the interpolated one), so the second half takes
            # 2 lam_mid - lam_first, lam_first being the first half's value at the departure
            # point; psi is kept >= 0 where both values are (never leaving the cone).
            lam_mid, psi_mid = (_per_node(value, xi.shape)
                                for value in problem.parameters(np.ascontiguousarray(s.T)))
            on_row = np.minimum(np.maximum(xi, 0.0), xi.shape[0] - 1.0)
            psi_first = linear_at(psi, on_row)
            psi_second = 2.0 * psi_mid - psi_first
            psi_second = np.where((psi_mid >= 0.0) & (psi_first >= 0.0),
                                  np.maximum(psi_second, 0.0), psi_second)
            s = self._react_depending_on_A(problem, s, new_row, planar,
                                           2.0 * lam_mid - linear_at(lam, on_row), psi_second)
        return StepResult(np.ascontiguousarray(s.T)), None

    @staticmethod
    def _react_depending_on_A(problem: RowProblem, s: np.ndarray, row: CharacteristicRow,
                              planar: bool, lam: np.ndarray, psi: np.ndarray) -> np.ndarray:
        """A reaction step on states ``s`` ``(m, nx)`` with per-node ``lam, psi`` ``(nx,)``.

        With a closure other than the quadratic one the step is the exact flow of the
        B-form operator plus the closure's term frozen at a state
        (:func:`~orientflow.schemes.closure_space.frozen_operator`): first at the start
        state, then, from the start again, at the mean of the start and that prediction
        (second order, as a midpoint rule).  That operator does not keep B in the cone, so
        no clamp hides a state the closure made non-realisable: the failure policy sees it.
        """
        if row.gradient_t is None:
            raise ValueError("the row was prepared for a law that does not depend on A")
        if planar:
            K = planar_operator(row.gradient_t, lam, psi * row.dev_t)
        else:
            K = general_operator(row.spin_t + lam[:, None, None] * row.gradient_t,
                                 psi * row.dev_t)
        closed_space = closed(problem.space)
        if closed_space is None:
            return react(s, _nodes_last(exponential(K), -3), planar, psi >= 0.0)
        strain_t = (planar_strain(*row.gradient_t[:4]) if planar else row.gradient_t)

        def frozen_at(at: np.ndarray) -> np.ndarray:
            closed_K = K + frozen_operator(closed_space, at.T, strain_t, lam)
            return react(s, _nodes_last(exponential(closed_K), -3), planar, False)

        return frozen_at(0.5 * (s + frozen_at(s)))
