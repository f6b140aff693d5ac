"""Semi-Lagrangian march: realisable by construction, for any velocity field and step.

The steady problem ``u dA/dx + v dA/dy = F(A, L)`` is an ODE along each characteristic
``dx/dy = u/v``: ``dA/dt = F(A, L)`` in the time ``dt = dy / v`` a grain takes to fall by
``dy``.  One step from row ``y`` to row ``y + h`` is a Strang splitting of the advection along
the characteristics and the node-local model:

1. half a *reaction step* (y-length ``h/2``, time ``t = h / (2 v)``) at every node of the
   start row, with that row's coefficients (:func:`react`);
2. *advection*: node ``x_j`` of the new row takes the value at its departure point
   ``x_j - delta_j`` on the start row (:func:`departure_points`: ``delta`` by the midpoint
   rule from ``u/v`` of both rows, clamped to the row), by four-point (cubic Lagrange)
   interpolation limited towards linear interpolation just enough to stay positive
   semi-definite (:func:`interpolate_limited`);
3. half a reaction step at every node of the new row, with its coefficients.

The reaction step is the exact flow, for frozen coefficients, of the linearised model
(``A = B / tr B``, ``dB/dt = M B + B M^T + c tr(B) I``, ``M = W + lam D``,
``c = psi |D'| / 3``), Strang-split into its two parts, each solved exactly:

- relaxation ``dB/dt = c tr(B) I``, which in A reads ``A -> I/3 + f (A - I/3)``,
  ``f = exp(-psi |D'| t/2)`` over ``t/2``;
- the congruence ``B -> E B E^T``, ``E = exp(t M)``, then ``A = B / tr B``;
- the relaxation over ``t/2`` again.

On packed states the congruence is a linear map ``C`` (``m x m`` per node), so a whole
reaction step is ``s -> f (C' s + c0) / tr(C' s + c0) + (1 - f) iso`` with ``C' = f C`` and
``c0 = (1 - f) C iso``: for a law that does not depend on A these are computed once per row,
vectorised over all rows (:meth:`SemiLagrangian.prepare`).  In the planar space ``E`` is the
exponential of the 2x2 in-plane block of ``t M`` in closed form and the scalar
``exp(t lam D33)`` of its 33 entry (``D33`` the hoop rate of axisymmetric flow, 0 in planar
flow), the two combined up to a common positive factor (:func:`planar_exponential`); the
general space uses a batched scaling-and-squaring 3x3 exponential
(:func:`general_exponential`).

**Realisable by construction.**  Each piece maps realisable tensors (symmetric, trace 1,
eigenvalues in [0, 1]) to realisable ones: the relaxation is a convex combination of A and I/3
when ``psi >= 0``; a congruence keeps B positive semi-definite and the normalisation restores
trace 1; linear interpolation is a convex combination of the row's tensors, and the limited
cubic value is positive semi-definite by the choice of the limiter, with trace 1 because the
interpolation weights sum to 1.  No step size restriction enters: the departure point may be
anywhere on the row, and every exponential is exact (and overflow-free) for any ``t``.  A law
with ``psi < 0`` makes the model itself leave the realisable set (the relaxation extrapolates
away from I/3); the scheme returns what the model gives and the driver's failure policy
(:func:`orientflow.schemes.march.solve`) flags the non-realisable nodes.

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
from typing import Any, cast

import numpy as np

from orientflow.kinematics import PlanarRates
from orientflow.schemes.base import StatelessScheme, StepResult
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
def linear_at(values: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """Linear interpolation of ``values`` ``(..., n)`` along its last axis at fractional node
    indices ``xi`` ``(k,)`` in ``[0, n - 1]``; shape ``(..., k)``."""
    left = np.minimum(xi.astype(np.intp), values.shape[-1] - 2)
    alpha = xi - left
    low = values[..., left]
    return low + alpha * (values[..., left + 1] - low)


def departure_points(u_v_old: np.ndarray, u_v_new: np.ndarray, midpoint_guess: np.ndarray,
                     courant: float) -> np.ndarray:
    """Departure points of the new row's nodes on the start row, as fractional node indices.

    The characteristic through node ``j`` of the new row has ``dx/dy = u/v``; its foot on
    the start row, ``h`` above, is ``x_j - delta_j`` with ``delta_j = h (u/v)(x_j - delta_j/2,
    y + h/2)``: the midpoint rule, with one correction of the first guess of the midpoint,
    ``x_j - (h/2) (u/v)(x_j, y + h)``.  ``u/v`` at the half row is the mean of both rows,
    linear in x.  Feet (and midpoints) outside the row are clamped to its end nodes.

    Args:
        u_v_old, u_v_new: ``u / v`` on the start and end rows ``(nx,)``, 0 at stagnant nodes.
        midpoint_guess: ``(nx,)`` fractional index of the first guess of the midpoint,
            clamped to ``[0, nx - 1]`` (:func:`midpoint_guess`).
        courant: ``h / dx``.

    Returns:
        ``(nx,)`` fractional indices in ``[0, nx - 1]``.
    """
    nx = u_v_new.shape[0]
    u_v_mid = linear_at(u_v_old + u_v_new, midpoint_guess)
    foot = np.arange(nx) - (0.5 * courant) * u_v_mid
    return np.minimum(np.maximum(foot, 0.0), nx - 1.0)


def midpoint_guess(u_v: np.ndarray, courant: float) -> np.ndarray:
    """``x_j - (h/2) (u/v)_j`` as a fractional index clamped to the row; ``u_v`` ``(..., nx)``.
    """
    nx = u_v.shape[-1]
    return np.minimum(np.maximum(np.arange(nx) - (0.5 * courant) * u_v, 0.0), nx - 1.0)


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

    Cubic Lagrange interpolation, blended per node towards linear interpolation by the least
    amount that keeps the tensor positive semi-definite: ``lin + theta (cubic - lin)`` with
    the largest such ``theta`` in [0, 1] (rows of fewer than 4 nodes: linear).  If the row's
    tensors are realisable, so is every value returned.  Shape ``(m, k)``.
    """
    n = s.shape[1]
    if n < 4:
        return linear_at(s, xi)
    first, weights = cubic_stencils(xi, n)
    cubic = (weights[0] * s[:, first] + weights[1] * s[:, first + 1]
             + weights[2] * s[:, first + 2] + weights[3] * s[:, first + 3])
    outside = planar_outside_cone(cubic) if planar else general_outside_cone(cubic)
    if not outside.any():
        return cubic
    nodes = np.flatnonzero(outside)
    linear = linear_at(s, xi[nodes])
    limited = cubic[:, nodes]
    theta = (planar_psd_fraction(linear, limited) if planar
             else general_psd_fraction(linear, limited))
    cubic[:, nodes] = linear + theta * (limited - linear)
    return cubic


# -- reaction -------------------------------------------------------------------------------
def planar_exponential(n11, m12, m21, p
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                  np.ndarray]:
    """``exp(t M)`` of the planar ``M = W + lam D`` up to a positive scalar per node.

    Arguments are entries of ``t M``: ``n11 = t lam (d11 - d22)/2``, ``m12 = t (lam d12 + w)``,
    ``m21 = t (lam d12 - w)``, ``p = t lam ((d11 + d22)/2 - d33)`` (``t M_2 = (p + t lam d33) I
    + N``, N traceless), any shape ``(...)``.  With ``q = -det N = r^2`` (or ``-r^2``):
    ``exp(t M_2) = e^{p + t lam d33} (cosh r I + sinh(r)/r N)`` (or ``cos``, ``sin``), and
    ``exp(t M33) = e^{t lam d33}``, so up to the common factor ``e^{t lam d33}`` the 33 entry
    is 1 and the in-plane block carries ``e^p``.  The hyperbolic form is divided by
    ``cosh r`` and the remaining scalar ``e^p cosh r`` is split between the in-plane block and
    the 33 entry so that neither factor exceeds 1: nothing overflows for any t.

    Returns:
        ``(e11, e12, e21, e22, in_plane, out_of_plane)``: the in-plane matrix up to the factor
        ``sqrt(in_plane)``, and the squared factors of the in-plane block and of the 33 entry
        of ``E B E^T``.
    """
    q = n11 * n11 + m12 * m21
    r = np.sqrt(np.abs(q))
    hyperbolic = q >= 0.0
    safe_r = np.maximum(r, 1e-300)  # tanh(r)/r and sin(r)/r are exactly 1 in floating point
    diagonal = np.where(hyperbolic, 1.0, np.cos(r))
    slope = np.where(hyperbolic, np.tanh(safe_r), np.sin(safe_r)) / safe_r
    # 2 log(e^p cosh r), with log cosh r = r + log1p(e^{-2r}) - log 2 (finite for every r).
    log_ratio = 2.0 * (p + np.where(hyperbolic, r + np.log1p(np.exp(-2.0 * r)) - np.log(2.0),
                                    0.0))
    in_plane = np.exp(np.minimum(log_ratio, 0.0))
    out_of_plane = np.exp(np.minimum(-log_ratio, 0.0))
    return (diagonal + slope * n11, slope * m12, slope * m21, diagonal - slope * n11,
            in_plane, out_of_plane)


def planar_congruence_matrix(e11, e12, e21, e22, in_plane, out_of_plane) -> np.ndarray:
    """The linear map ``A -> E A E^T`` on planar packed states, ``(..., 4, 4)``.

    From the output of :func:`planar_exponential` (arrays of shape ``(...)``).
    """
    C = np.zeros((*np.shape(e11), 4, 4))
    C[..., 0, 0], C[..., 0, 1], C[..., 0, 2] = e11 * e11, 2.0 * e11 * e12, e12 * e12
    C[..., 1, 0], C[..., 1, 1], C[..., 1, 2] = e11 * e21, e11 * e22 + e12 * e21, e12 * e22
    C[..., 2, 0], C[..., 2, 1], C[..., 2, 2] = e21 * e21, 2.0 * e21 * e22, e22 * e22
    C[..., :3, :3] *= np.asarray(in_plane)[..., None, None]
    C[..., 3, 3] = out_of_plane
    return C


def planar_react(s: np.ndarray, e11, e12, e21, e22, in_plane, out_of_plane, factor
                 ) -> np.ndarray:
    """One reaction step on component-major planar states ``s`` ``(4, nx)``, applied directly.

    The same map as :func:`react` with the matrix of :func:`planar_congruence_matrix` and
    :func:`reaction_map`, written out per component (cheaper when the map is used once, as
    for a law that depends on A): relaxation by ``factor``, ``B = E A E^T`` from the output
    of :func:`planar_exponential`, ``A = B / tr B``, relaxation by ``factor``.
    """
    iso = PlanarSpace.isotropic[:, None]
    a, b, c, e = iso + factor * (s - iso)
    x, y = e11 * a + e12 * b, e11 * b + e12 * c  # first row of E A
    z, w = e21 * a + e22 * b, e21 * b + e22 * c  # second row of E A
    B = np.empty_like(s)
    np.multiply(x * e11 + y * e12, in_plane, out=B[0])
    np.multiply(x * e21 + y * e22, in_plane, out=B[1])
    np.multiply(z * e21 + w * e22, in_plane, out=B[2])
    np.multiply(e, out_of_plane, out=B[3])
    trace = B[0] + B[2] + B[3]
    if not trace.min() > 0.0:
        trace = np.where(trace > 0.0, trace, np.nan)
    B *= factor / trace
    B += (1.0 - factor) * iso
    return B


def general_exponential(X: np.ndarray) -> np.ndarray:
    """``exp(X)`` of matrices ``(..., 3, 3)`` up to a positive scalar per matrix.

    Scaling and squaring: a degree-12 Taylor polynomial of ``X / 2^s`` (row-sum norm <= 1/4),
    squared ``s`` times, each matrix rescaled by its largest entry after every squaring so
    that nothing overflows however large ``X`` is.  ``s`` is the largest any matrix needs.
    """
    norm = np.abs(X).sum(axis=-1).max(axis=-1)
    largest = float(norm.max(initial=0.0))
    squarings = int(np.clip(np.ceil(np.log2(largest / 0.25)), 0, 1100)) if largest > 0 else 0
    Y = X / 2.0**squarings
    E = np.broadcast_to(np.eye(3), X.shape).copy()
    term = E.copy()
    for k in range(1, 13):
        term = term @ Y / k
        E += term
    for _ in range(squarings):
        E = E @ E
        E /= np.abs(E).max(axis=(-1, -2), keepdims=True)
    return E


def general_congruence_matrix(E: np.ndarray) -> np.ndarray:
    """The linear map ``A -> E A E^T`` on general packed states, ``(..., 6, 6)``."""
    images = np.einsum("...ab,kbc,...dc->...kad", E, _GENERAL_BASIS, E)
    return np.swapaxes(GeneralSpace().pack(images), -1, -2)


def reaction_map(C: np.ndarray, factor: np.ndarray, isotropic: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fold the two relaxations into the congruence ``C`` ``(..., m, m)``.

    ``factor`` f ``(...)`` is the relaxation factor of half the reaction time.

    Returns:
        ``(C', c0, shift)``: ``C' = f C`` ``(..., m, m)``, ``c0 = (1 - f) C iso`` and
        ``shift = (1 - f) iso`` ``(..., m)``, with the nodes among the leading axes
        (:func:`react` wants them last).
    """
    f = np.asarray(factor)
    scaled = C * f[..., None, None]
    offset = (1.0 - f)[..., None] * (C @ isotropic)
    shift = (1.0 - f)[..., None] * isotropic
    return scaled, offset, shift


def react(s: np.ndarray, scaled: np.ndarray, offset: np.ndarray, factor: np.ndarray,
          shift: np.ndarray, trace_rows: tuple[int, int, int]) -> np.ndarray:
    """One reaction step on component-major states ``s`` ``(m, nx)``.

    ``s -> f B / tr B + shift`` with ``B = scaled s + offset``; ``scaled`` ``(m, m, nx)``,
    ``offset`` and ``shift`` ``(m, nx)``, ``factor`` f ``(nx,)`` (see :func:`reaction_map`).
    A non-positive ``tr B`` (possible only outside the realisable set) gives NaN.
    """
    B = np.einsum("ijn,jn->in", scaled, s)
    B += offset
    trace = B[trace_rows[0]] + B[trace_rows[1]] + B[trace_rows[2]]
    if not trace.min() > 0.0:
        trace = np.where(trace > 0.0, trace, np.nan)
    B *= factor / trace
    B += shift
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
        scaled, offset, factor, shift: the whole half-step reaction of an A-independent law
            (:func:`reaction_map`), component-major: ``(..., m, m, nx)``, ``(..., m, nx)``,
            ``(..., nx)``, ``(..., m, nx)``; None for a law that depends on A.
        gradient_t: for a law that depends on A, what :meth:`SemiLagrangian._reaction`
            needs of ``t L``: planar ``(..., 4, nx)`` rows ``t (d11 - d22)/2``, ``t d12``,
            ``t w``, ``t ((d11 + d22)/2 - d33)``; general ``t W`` and ``t D``
            ``(..., nx, 3, 3)`` each.
    """

    u_v: np.ndarray
    midpoint: np.ndarray
    t: np.ndarray
    dev_t: np.ndarray
    scaled: np.ndarray | None = None
    offset: np.ndarray | None = None
    factor: np.ndarray | None = None
    shift: np.ndarray | None = None
    gradient_t: np.ndarray | None = None
    spin_t: np.ndarray | None = None

    def reaction(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
        """``(scaled, offset, factor, shift)`` of an A-independent law's half-step reaction
        (the arguments of :func:`react`), or None for a law that depends on A."""
        if self.scaled is None or self.offset is None or self.factor is None:
            return None
        if self.shift is None:
            return None
        return self.scaled, self.offset, self.factor, self.shift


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
        constant = problem.constant_parameters
        if planar:
            rates = PlanarRates.of(L)
            d11, d12, d22, d33, w = rates.d11, rates.d12, rates.d22, rates.d33, rates.w
            # The in-plane scale relative to the 33 entry: exp(t lam D33) on A33 (docstring
            # of planar_exponential).
            gradient_t = np.stack([0.5 * (d11 - d22) * t, d12 * t, w * t,
                                   (0.5 * (d11 + d22) - d33) * t], axis=-2)
            if constant is None:
                return CharacteristicRow(**common, gradient_t=gradient_t)
            lam, psi = constant
            n11, g12, gw, p = (gradient_t[..., k, :] for k in range(4))
            C = planar_congruence_matrix(*planar_exponential(lam * n11, lam * g12 + gw,
                                                             lam * g12 - gw, lam * p))
        else:
            spin_t = (L - D) * t[..., None, None]
            strain_t = D * t[..., None, None]
            if constant is None:
                return CharacteristicRow(**common, gradient_t=strain_t, spin_t=spin_t)
            lam, psi = constant
            C = general_congruence_matrix(general_exponential(spin_t + lam * strain_t))
        factor = np.exp(-0.5 * psi * dev_t)
        scaled, offset, shift = reaction_map(C, factor, problem.space.isotropic)
        return CharacteristicRow(**common, scaled=_nodes_last(scaled, -3),
                                 offset=_nodes_last(offset, -2), factor=factor,
                                 shift=_nodes_last(shift, -2))

    def compiled_step(self) -> tuple[Any, ...] | None:
        from orientflow.schemes import kernels

        if not kernels.enabled():
            return None
        from orientflow.schemes.kernels_semi_lagrangian import react_and_advect, react_and_land

        return (react_and_advect, react_and_land)

    def step(self, problem: RowProblem, s_old: np.ndarray, old: PreparedRow,
             new: PreparedRow, h: float, state: None) -> tuple[StepResult, None]:
        # The driver hands each step what prepare returned for its rows.
        old_row, new_row = cast(CharacteristicRow, old.data), cast(CharacteristicRow, new.data)
        planar = isinstance(problem.space, PlanarSpace)
        xi = departure_points(old_row.u_v, new_row.u_v, new_row.midpoint, h / problem.dx)
        s = np.ascontiguousarray(s_old.T)
        old_reaction, new_reaction = old_row.reaction(), new_row.reaction()
        if old_reaction is not None and new_reaction is not None:
            trace_rows = PLANAR_TRACE if planar else GENERAL_TRACE
            s = react(s, *old_reaction, trace_rows)
            s = interpolate_limited(s, xi, planar)
            s = react(s, *new_reaction, trace_rows)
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
            psi_first = linear_at(psi, xi)
            psi_second = 2.0 * psi_mid - psi_first
            psi_second = np.where((psi_mid >= 0.0) & (psi_first >= 0.0),
                                  np.maximum(psi_second, 0.0), psi_second)
            s = self._react_depending_on_A(problem, s, new_row, planar,
                                           2.0 * lam_mid - linear_at(lam, xi), psi_second)
        return StepResult(np.ascontiguousarray(s.T)), None

    @staticmethod
    def _react_depending_on_A(problem: RowProblem, s: np.ndarray, row: CharacteristicRow,
                              planar: bool, lam: np.ndarray, psi: np.ndarray) -> np.ndarray:
        """A reaction step on states ``s`` ``(m, nx)`` with per-node ``lam, psi`` ``(nx,)``."""
        factor = np.exp(-0.5 * psi * row.dev_t)
        if row.gradient_t is None:
            raise ValueError("the row was prepared for a law that does not depend on A")
        if planar:
            n11, g12, gw, p = row.gradient_t
            lam_g12 = lam * g12
            return planar_react(s, *planar_exponential(lam * n11, lam_g12 + gw, lam_g12 - gw,
                                                       lam * p), factor)
        C = general_congruence_matrix(general_exponential(row.spin_t
                                                          + lam[:, None, None] * row.gradient_t))
        scaled, offset, shift = reaction_map(C, factor, problem.space.isotropic)
        return react(s, _nodes_last(scaled, -3), offset.T, factor, shift.T, GENERAL_TRACE)
