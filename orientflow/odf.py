"""The orientation distribution itself: a closure-free reference for eq. 2.12.

Grains of orientation p (a unit vector, p and -p the same grain) drift by Jeffery's equation
``dp/dt = W p + lam [D p - (p.D p) p]`` and diffuse on the sphere with the rotary
diffusivity ``D_r = psi |D'| / 6``; their distribution psi(p, t) obeys

    d psi / dt = -div_s(psi dp/dt) + D_r lap_s psi.

Its second moment ``A = <p p>`` obeys eq. 2.12 with the exact fourth moment in place of a
closure (the diffusion term gives ``-6 D_r (A - I/3) = -psi |D'| (A - I/3)``).

:class:`SphericalHarmonics` solves it by a Galerkin method in the real spherical harmonics
of even degree up to ``degree`` (``(degree + 1)(degree + 2) / 2`` functions, orthonormal on
the sphere): with ``psi = sum_n c_n Y_n``,

    dc_m/dt = sum_n [ int Y_n (M p).grad_s Y_m dp ] c_n - D_r l_m (l_m + 1) c_m,
    M = W + lam D,

(the term ``-lam (p.D p) p`` is radial and drops out of the surface gradient). The integrals
are computed by a product Gauss quadrature exact for the integrands' degree, so the
truncation to ``degree`` is the method's only approximation: it is the spherical-harmonic
truncation of the moment hierarchy (the moments of order ``> degree`` are those of the
truncated distribution). The constant mode does not move, so ``tr A = 1`` exactly. For a
constant velocity gradient ``c(t) = expm(K t) c0`` exactly.

:func:`jeffery_ensemble` is the exact psi = 0 result for a constant velocity gradient and an
isotropic start, ``A = <q q>`` with ``q = B p0 / |B p0|``, ``B = expm((W + lam D) t)``.
Times are in s, velocity gradients in 1/s (``L[a, b] = d v_a / d x_b``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property, partial
from typing import TYPE_CHECKING

import numpy as np

from orientflow.closures import Closure, closure_rate
from orientflow.laws.inputs import FlowRow
from orientflow.tensors import ISOTROPIC, deviatoric_norm, skew, sym

if TYPE_CHECKING:
    from orientflow.laws.base import Law


def sphere_quadrature(n_polar: int, n_azimuth: int) -> tuple[np.ndarray, np.ndarray,
                                                               np.ndarray, np.ndarray]:
    """A product rule on the unit sphere: Gauss-Legendre in ``cos(theta)``, uniform in phi.

    Exact for polynomials in p of degree ``< min(2 n_polar, n_azimuth)``.

    Returns:
        ``(p, weights, theta, phi)``: nodes ``(q, 3)``, weights ``(q,)`` summing to 4 pi,
        and the nodes' polar and azimuthal angles ``(q,)``, radians.
    """
    x, w = np.polynomial.legendre.leggauss(n_polar)
    theta_1d = np.arccos(x)
    phi_1d = 2.0 * np.pi * np.arange(n_azimuth) / n_azimuth
    theta, phi = (a.ravel() for a in np.meshgrid(theta_1d, phi_1d, indexing="ij"))
    weights = np.repeat(w, n_azimuth) * (2.0 * np.pi / n_azimuth)
    p = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)],
                 axis=-1)
    return p, weights, theta, phi


def _check_gradient(L: np.ndarray) -> np.ndarray:
    L = np.asarray(L, dtype=float)
    if L.shape[-2:] != (3, 3) or not np.all(np.isfinite(L)):
        raise ValueError(f"L must be finite 3x3 velocity gradients, got shape {L.shape}")
    return L


@dataclass(frozen=True)
class SphericalHarmonics:
    """Real spherical harmonics of even degree ``<= degree`` and the Galerkin operators.

    Attributes:
        degree: the largest degree (even, >= 2).
        ell: each basis function's degree, ``(n,)``.
        p, weights: the quadrature's nodes ``(q, 3)`` and weights ``(q,)``.
        values: the basis at the nodes, ``(q, n)``.
        gradients: the basis' surface gradients at the nodes, ``(q, n, 3)``.
    """

    degree: int
    ell: np.ndarray = field(init=False, repr=False)
    p: np.ndarray = field(init=False, repr=False)
    weights: np.ndarray = field(init=False, repr=False)
    values: np.ndarray = field(init=False, repr=False)
    gradients: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.degree < 2 or self.degree % 2:
            raise ValueError(f"degree must be an even integer >= 2, got {self.degree}")
        from scipy.special import sph_legendre_p

        # Integrands are of degree <= 2 degree + 2 in p.
        n_polar, n_azimuth = self.degree + 2, 2 * self.degree + 4
        p, weights, theta, phi = sphere_quadrature(n_polar, n_azimuth)
        theta_1d, phi_1d = theta[::n_azimuth], phi[:n_azimuth]
        e_theta = np.stack([np.cos(theta) * np.cos(phi), np.cos(theta) * np.sin(phi),
                            -np.sin(theta)], axis=-1)
        e_phi = np.stack([-np.sin(phi), np.cos(phi), np.zeros_like(phi)], axis=-1)
        # Real orthonormal harmonics P_lm(theta) g(m phi), g = 1 for m = 0 and sqrt(2) cos,
        # sqrt(2) sin for m > 0; P_lm normalised so that P_lm e^{i m phi} is orthonormal.
        # Gauss-Legendre nodes avoid the poles, so 1/sin(theta) is finite.
        values, gradients, degrees = [], [], []
        for ell in range(0, self.degree + 1, 2):
            for m in range(0, ell + 1):
                legendre, d_legendre = sph_legendre_p(ell, m, theta_1d, diff_n=1)
                P = np.repeat(legendre, n_azimuth)
                dP = np.repeat(d_legendre, n_azimuth)
                trig = ([(np.ones(n_azimuth), np.zeros(n_azimuth))] if m == 0 else
                        [(np.sqrt(2) * np.cos(m * phi_1d), -np.sqrt(2) * m * np.sin(m * phi_1d)),
                         (np.sqrt(2) * np.sin(m * phi_1d), np.sqrt(2) * m * np.cos(m * phi_1d))])
                for g, dg in trig:
                    g_q, dg_q = np.tile(g, n_polar), np.tile(dg, n_polar)
                    values.append(P * g_q)
                    gradients.append((dP * g_q)[:, None] * e_theta
                                     + (P * dg_q / np.sin(theta))[:, None] * e_phi)
                    degrees.append(ell)
        for name, value in (("ell", np.array(degrees)), ("p", p), ("weights", weights),
                            ("values", np.stack(values, axis=-1)),
                            ("gradients", np.stack(gradients, axis=1))):
            object.__setattr__(self, name, value)

    @property
    def size(self) -> int:
        """The number of basis functions, ``(degree + 1)(degree + 2) / 2``."""
        return int(self.ell.size)

    def project(self, density: np.ndarray) -> np.ndarray:
        """Coefficients ``(..., n)`` of a distribution given by its values ``(..., q)`` at
        the nodes :attr:`p` (exact for distributions of degree <= :attr:`degree`)."""
        return np.asarray(density) @ (self.weights[:, None] * self.values)

    def isotropic(self) -> np.ndarray:
        """Coefficients of the uniform distribution ``1 / (4 pi)``, ``(n,)``."""
        return self.project(np.full(self.weights.shape, 1.0 / (4.0 * np.pi)))

    def evaluate(self, coefficients: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The distribution at unit vectors ``p`` ``(m, 3)``: shape ``(..., m)``."""
        from scipy.special import sph_legendre_p

        p = np.asarray(p, dtype=float)
        theta = np.arccos(np.clip(p[:, 2], -1.0, 1.0))
        phi = np.arctan2(p[:, 1], p[:, 0])
        columns = []
        for ell in range(0, self.degree + 1, 2):
            for m in range(0, ell + 1):
                P = sph_legendre_p(ell, m, theta)
                columns += ([P] if m == 0 else
                            [np.sqrt(2) * P * np.cos(m * phi), np.sqrt(2) * P * np.sin(m * phi)])
        return np.asarray(coefficients) @ np.stack(columns)

    @cached_property
    def _moment_map(self) -> np.ndarray:
        # (n, 3, 3): A = coefficients @ map; only degrees 0 and 2 contribute.
        outer = self.p[:, :, None] * self.p[:, None, :]
        return np.einsum("q,qn,qij->nij", self.weights, self.values, outer)

    def second_moment(self, coefficients: np.ndarray) -> np.ndarray:
        """``A = <p p>`` of the distributions, ``(..., 3, 3)``."""
        return np.tensordot(coefficients, self._moment_map, axes=1)

    @cached_property
    def _drift_parts(self) -> np.ndarray:
        # (3, 3, n, n): parts[a, b, m, n] = int Y_n p_b d_a Y_m, so that the drift matrix of
        # M is sum_ab M_ab parts[a, b].
        weighted = self.weights[:, None] * self.values
        return np.einsum("qma,qb,qn->abmn", self.gradients, self.p, weighted, optimize=True)

    @cached_property
    def _drift_parts_by_column(self) -> np.ndarray:
        # (n, 9 n): [n_in, (ab, m)] so that a batch of coefficients multiplies it on the left.
        return np.ascontiguousarray(
            self._drift_parts.reshape(9, self.size, self.size).transpose(2, 0, 1)
            .reshape(self.size, 9 * self.size))

    def drift(self, M: np.ndarray) -> np.ndarray:
        """The drift's Galerkin matrix for ``dp/dt = M p - (...) p``, ``(n, n)``, 1/s."""
        weighted = self.weights[:, None] * self.values
        transport = np.einsum("qma,ab,qb->qm", self.gradients, np.asarray(M, float), self.p)
        return transport.T @ weighted

    def operator(self, L: np.ndarray, lam: float, psi: float) -> np.ndarray:
        """The Galerkin matrix K of ``dc/dt = K c`` for a velocity gradient ``(3, 3)``, 1/s."""
        L = _check_gradient(L)
        D = sym(L)
        rotary_diffusivity = psi * float(deviatoric_norm(D)) / 6.0
        K = self.drift(skew(L) + lam * D)
        K[np.diag_indices_from(K)] -= rotary_diffusivity * self.ell * (self.ell + 1)
        return K

    def rate(self, coefficients: np.ndarray, L: np.ndarray, lam: np.ndarray,
             psi: np.ndarray) -> np.ndarray:
        """``dc/dt`` ``(..., n)`` for coefficients ``(..., n)``, velocity gradients
        ``(..., 3, 3)`` and parameters ``(...)`` (a batch of distributions in its own flow)."""
        L = _check_gradient(L)
        D = sym(L)
        M = skew(L) + np.asarray(lam, dtype=float)[..., None, None] * D
        rotary_diffusivity = np.asarray(psi, dtype=float) * deviatoric_norm(D) / 6.0
        n = self.size
        # (..., n) @ (n, 9 n) -> (..., 9, n), then contract with M over the 9 pairs (a, b).
        transported = (coefficients @ self._drift_parts_by_column).reshape(
            *np.shape(coefficients)[:-1], 9, n)
        drift = np.einsum("...k,...km->...m", M.reshape(*M.shape[:-2], 9), transported)
        return drift - (rotary_diffusivity[..., None] * self.ell * (self.ell + 1)
                        * coefficients)

    def bingham(self, A0: np.ndarray) -> np.ndarray:
        """Coefficients of the Bingham distribution ``exp(p.B p) / Z`` whose second moment
        is ``A0`` ``(3, 3)`` (the maximum-entropy distribution with that second moment),
        projected onto the basis and normalised: its second moment is A0 to the projection's
        accuracy (the basis' quadrature does not integrate a sharp Bingham exactly)."""
        coefficients = self.project(bingham_density(A0, self.p))
        return coefficients / (coefficients[0] * np.sqrt(4.0 * np.pi))

    def quadratic(self, A0: np.ndarray) -> np.ndarray:
        """Coefficients of the distribution quadratic in p with second moment ``A0``,
        ``[1 + 15/2 (A0 - I/3) : p p] / (4 pi)`` (exact; negative somewhere when A0's
        smallest eigenvalue is below 0.2)."""
        deviator = np.asarray(A0, dtype=float) - ISOTROPIC
        density = (1.0 + 7.5 * np.einsum("ij,qi,qj->q", deviator, self.p, self.p))
        return self.project(density / (4.0 * np.pi))


def bingham_density(A0: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The Bingham distribution with second moment ``A0`` ``(3, 3)``, at unit vectors
    ``p`` ``(q, 3)``; normalised on the sphere. ``A0`` must be positive definite."""
    from scipy.optimize import least_squares

    A0 = np.asarray(A0, dtype=float)
    eigenvalues, R = np.linalg.eigh(A0)
    if eigenvalues[0] <= 1e-6 or abs(eigenvalues.sum() - 1.0) > 1e-6:
        raise ValueError(f"A0 must be symmetric positive definite with trace 1, got "
                         f"eigenvalues {eigenvalues}")
    fine, fine_weights, _, _ = sphere_quadrature(160, 320)

    def moments(kappa: np.ndarray) -> np.ndarray:
        exponent = fine[:, :2] ** 2 @ kappa
        density = fine_weights * np.exp(exponent - exponent.max())
        return (density @ fine[:, :2] ** 2) / density.sum()

    # kappa_3 = 0 (B is defined up to a multiple of I); start from the small-anisotropy limit.
    start = 7.5 * (eigenvalues[:2] - eigenvalues[2])
    solution = least_squares(lambda k: moments(k) - eigenvalues[:2], start, xtol=1e-14,
                             ftol=1e-14, gtol=1e-14)
    if np.abs(solution.fun).max() > 1e-9:
        raise ValueError(f"no Bingham distribution found for eigenvalues {eigenvalues}")
    local = np.asarray(p, dtype=float) @ R
    exponent = local[:, :2] ** 2 @ solution.x
    normalisation = fine_weights @ np.exp(fine[:, :2] ** 2 @ solution.x - exponent.max())
    return np.exp(exponent - exponent.max()) / normalisation


def jeffery_ensemble(L: np.ndarray, lam: float, times: np.ndarray, *,
                     n_polar: int = 200) -> np.ndarray:
    """The exact second moment of Jeffery grains (psi = 0) from isotropy, ``(len(t), 3, 3)``.

    ``A(t) = <q q>`` over isotropic p0, ``q = B p0 / |B p0|``, ``B = expm((W + lam D) t)``,
    by the product Gauss rule with ``n_polar`` polar and ``2 n_polar`` azimuthal nodes, its
    pole on the most compressed direction of B (where the integrand varies fastest; this
    gains a factor 10 in accuracy). ``tests/test_odf.py`` checks the rule's convergence.
    """
    from scipy.linalg import expm

    L = _check_gradient(L)
    M = skew(L) + lam * sym(L)
    p0, weights, _, _ = sphere_quadrature(n_polar, 2 * n_polar)
    out = []
    for time in np.atleast_1d(np.asarray(times, dtype=float)):
        B = expm(M * time)
        directions = np.linalg.eigh(B.T @ B)[1]  # ascending stretch
        q = p0 @ directions[:, [1, 2, 0]].T @ B.T
        q /= np.linalg.norm(q, axis=1)[:, None]
        out.append(np.einsum("q,qi,qj->ij", weights, q, q) / (4.0 * np.pi))
    return np.array(out)


# A steady planar or axisymmetric flow: (x, y) (mm, any broadcasting shapes; y downward)
# -> (u, v, L): velocities in mm/s and velocity gradients (..., 3, 3) in 1/s.
VelocityField = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]


@dataclass
class StreamlineMarch:
    """Each closure's moment equation and the distribution along the same streamlines.

    Attributes:
        y: the stations, mm, ``(m,)``; x: the streamlines' x there, ``(m, S)``.
        A: closure name (and ``"odf"``) -> A at the stations ``(m, S, 3, 3)``.
        stopped: ``(m, S)``, True from the first station where the streamline's speed
            ``v`` was below ``v_min`` on (there it was held: its values are not the flow's).
        slow: ``(S,)``, the streamlines that stopped somewhere.
    """

    y: np.ndarray
    x: np.ndarray
    A: dict[str, np.ndarray]
    stopped: np.ndarray

    @property
    def slow(self) -> np.ndarray:
        return np.asarray(self.stopped.any(axis=0))


# Closures whose rate is not smooth in A: ORF's A4 is a fit in A's sorted eigenvalues and
# jumps where two of them cross (docs/model.md section 11), which a silo's axisymmetric
# outlet flow keeps doing; an adaptive step collapses there (chatters across the jump), so
# these are marched by fixed steps instead.
NOT_SMOOTH = frozenset({"orf"})


def streamline_march(field: VelocityField, x0: np.ndarray, y: np.ndarray, A0: np.ndarray,
                     law: Law, r_g: float, closures: dict[str, Closure], *,
                     basis: SphericalHarmonics | None = None, initial: str = "bingham",
                     v_min: float = 1e-3, rtol: float = 1e-7,
                     fixed_step: float = 0.1) -> StreamlineMarch:
    """March eq. 2.12 with each closure, and the distribution, down streamlines of a flow.

    The smooth closures and the distribution share one adaptive integration (DOP853, in y)
    of ``dx/dy = u / v``, ``dA/dy = rate(A) / v`` and ``dc/dy = (dc/dt) / v``, so each sees
    the same streamline. A closure in :data:`NOT_SMOOTH` (ORF) is marched with its own
    streamline by the classical fourth-order Runge-Kutta method in fixed steps of at most
    ``fixed_step`` mm (its rate jumps where two eigenvalues of A cross, and an adaptive step
    collapses there); that streamline is the shared one to the Runge-Kutta error. The law
    is evaluated with each state's own A.  A streamline is held where its speed ``v`` is
    below ``v_min`` (mm/s; pass the march's stagnation threshold): in y the equations'
    stiffness grows like ``1/v``, and the slow flow above a silo's flat bottom otherwise
    stalls the integration (``StreamlineMarch.stopped`` marks those stations).

    Args:
        field: the velocity field (:data:`VelocityField`).
        x0: the streamlines' x at ``y[0]``, ``(S,)``, mm.
        y: stations, increasing, mm; ``y[0]`` is the start.
        A0: the start tensors ``(S, 3, 3)`` (positive definite, trace 1).
        law, r_g: the parameter law and the shape ratio.
        closures: name -> closure (:mod:`orientflow.closures`).
        basis: the distribution's basis (None: no distribution is marched).
        initial: the start distribution from A0 ('bingham' or 'quadratic';
            :func:`orientflow.homogeneous.initial_distribution`).
        fixed_step: the largest fixed step in y (mm) of the :data:`NOT_SMOOTH` closures.
    """
    from scipy.integrate import solve_ivp

    x0, y = np.asarray(x0, dtype=float), np.asarray(y, dtype=float)
    S = x0.size
    names = [name for name in closures if name not in NOT_SMOOTH]
    n_c = 0 if basis is None else basis.size
    A0_rows = np.asarray(A0, float).reshape(S, 9)
    starts = [x0[:, None]] + [A0_rows] * len(names)
    if basis is not None:
        starts.append(np.stack([start_distribution(basis, A, initial) for A in A0]))
    widths = [1] + [9] * len(names) + ([n_c] if basis is not None else [])
    offsets = np.cumsum([0] + widths)

    def closure_rates(y_now: float, state: np.ndarray, marched: list[str],
                      distribution: bool) -> list[np.ndarray]:
        """``[dx/dy (S, 1), dA/dy (S, 9) per closure marched, (dc/dy (S, n_c))]`` at the
        states ``(S, 1 + 9 len(marched) (+ n_c))``."""
        x = state[:, 0]
        u, v, L = field(x, np.full(S, y_now))
        moving = v >= v_min
        per_y = np.where(moving, 1.0 / np.where(moving, v, 1.0), 0.0)
        flow = FlowRow.from_gradient(L)
        out = [(u * per_y)[:, None]]
        for k, name in enumerate(marched):
            A = state[:, 1 + 9 * k:10 + 9 * k].reshape(S, 3, 3)
            lam, psi = law(r_g, A, flow)
            out.append((closure_rate(A, L, lam, psi, closures[name])
                        * per_y[:, None, None]).reshape(S, 9))
        if distribution and basis is not None:
            c = state[:, offsets[-2]:]
            lam, psi = law(r_g, basis.second_moment(c), flow)
            out.append(basis.rate(c, L, np.broadcast_to(lam, (S,)),
                                  np.broadcast_to(psi, (S,))) * per_y[:, None])
        return out

    def rhs(y_now: float, flat: np.ndarray) -> np.ndarray:
        return np.concatenate(closure_rates(y_now, flat.reshape(S, -1), names,
                                             basis is not None), axis=1).ravel()

    solution = solve_ivp(rhs, (float(y[0]), float(y[-1])), np.concatenate(starts, 1).ravel(),
                         method="DOP853", t_eval=y, rtol=rtol, atol=rtol * 1e-2)
    if not solution.success:
        raise RuntimeError(f"streamline_march: the integration failed: {solution.message}")
    states = solution.y.T.reshape(y.size, S, -1)
    shared = {name: states[:, :, offsets[k + 1]:offsets[k + 2]].reshape(y.size, S, 3, 3)
              for k, name in enumerate(names)}
    A = {}
    for name in closures:
        if name in shared:
            A[name] = shared[name]
            continue
        stepped = _runge_kutta_stations(partial(_joined, closure_rates, [name]),
                                        np.concatenate([x0[:, None], A0_rows], axis=1), y,
                                        fixed_step)
        A[name] = stepped[:, :, 1:].reshape(y.size, S, 3, 3)
    speeds = np.stack([field(states[k, :, 0], np.full(S, y_k))[1]
                       for k, y_k in enumerate(y)])
    stopped = np.logical_or.accumulate(speeds < v_min, axis=0)
    if basis is not None:
        A["odf"] = basis.second_moment(states[:, :, offsets[-2]:])
    return StreamlineMarch(y, states[:, :, 0], A, stopped)


def _joined(rates: Callable[..., list[np.ndarray]], marched: list[str], y_now: float,
            state: np.ndarray) -> np.ndarray:
    """The closure rates of ``marched`` (no distribution) as one ``(S, 1 + 9 k)`` array."""
    return np.concatenate(rates(y_now, state, marched, False), axis=1)


def _runge_kutta_stations(rate: Callable[[float, np.ndarray], np.ndarray], start: np.ndarray,
                          y: np.ndarray, largest_step: float) -> np.ndarray:
    """The classical fourth-order Runge-Kutta march of ``ds/dy = rate(y, s)`` from ``start``
    at ``y[0]``, each interval between stations cut into equal steps of at most
    ``largest_step``; the states at the stations ``(len(y), *start.shape)``."""
    states = [start]
    s = start
    for y_from, y_to in zip(y[:-1], y[1:], strict=True):
        n = max(1, int(np.ceil((y_to - y_from) / largest_step)))
        h = (y_to - y_from) / n
        for k in range(n):
            y_now = y_from + k * h
            k1 = rate(y_now, s)
            k2 = rate(y_now + 0.5 * h, s + 0.5 * h * k1)
            k3 = rate(y_now + 0.5 * h, s + 0.5 * h * k2)
            k4 = rate(y_now + h, s + h * k3)
            s = s + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        states.append(s)
    return np.stack(states)


def start_distribution(basis: SphericalHarmonics, A0: np.ndarray, initial: str) -> np.ndarray:
    """Coefficients ``(n,)`` of the start distribution with second moment ``A0`` ``(3, 3)``:
    ``'bingham'`` (:meth:`SphericalHarmonics.bingham`) or ``'quadratic'``
    (:meth:`SphericalHarmonics.quadratic`)."""
    if initial == "bingham":
        return basis.bingham(A0)
    if initial == "quadratic":
        return basis.quadratic(A0)
    raise ValueError(f"initial must be 'bingham' or 'quadratic', got {initial!r}")


__all__ = ["SphericalHarmonics", "StreamlineMarch", "VelocityField", "bingham_density",
           "NOT_SMOOTH", "jeffery_ensemble", "sphere_quadrature", "start_distribution",
           "streamline_march"]
