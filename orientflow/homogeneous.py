"""Homogeneous flows: the model in time for a constant velocity gradient.

:func:`homogeneous` integrates eq. 2.12 for any law.  For a law whose lam and psi do not
depend on A, the substitution ``A = B / tr(B)`` makes the model linear (docs/model.md section 6),

    dB/dt = M B + B M^T + c tr(B) I,    M = W + lam D,    c = psi |D'| / 3,

so :func:`homogeneous_linearised` gives the exact solution as a matrix exponential and
:func:`homogeneous_steady_state` the steady state as the operator's dominant eigenvector.
:func:`homogeneous` takes any closure of ``A4 : D`` (:mod:`orientflow.closures`), and
:func:`odf_solution` solves the orientation distribution's equation itself, the
closure-free reference (:mod:`orientflow.odf`; docs/model.md section 11).
Times are in s and velocity gradients in 1/s (``L[a, b] = d v_a / d x_b``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from orientflow.closures import Closure, closure_named, closure_rate
from orientflow.laws.base import Law
from orientflow.tensors import deviatoric_norm, skew, sym

if TYPE_CHECKING:
    from orientflow.odf import SphericalHarmonics

# Symmetric basis (A11, A22, A33, A12, A13, A23) of the steady-state operator.
_SYMMETRIC_INDEX = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))


def _velocity_gradient(L: np.ndarray) -> np.ndarray:
    L = np.asarray(L, dtype=float)
    if L.shape != (3, 3) or not np.all(np.isfinite(L)):
        raise ValueError(f"L must be a finite 3x3 velocity gradient, got shape {L.shape}")
    return L


def _times(t: np.ndarray) -> np.ndarray:
    t = np.atleast_1d(np.asarray(t, dtype=float))
    if t.ndim != 1 or t.size == 0 or np.any(t < 0) or np.any(np.diff(t) < 0):
        raise ValueError("t must be a non-empty 1-D array of non-decreasing times >= 0 (s)")
    return t


def _orientation(A0: np.ndarray) -> np.ndarray:
    A0 = np.asarray(A0, dtype=float)
    if A0.shape[-2:] != (3, 3):
        raise ValueError(f"A0 must have shape (..., 3, 3), got {A0.shape}")
    return A0


def homogeneous(A0: np.ndarray, L: np.ndarray, law: Law, r_g: float, t: np.ndarray, *,
                rtol: float = 1e-12, atol: float = 1e-14,
                closure: str | Closure = "quadratic") -> np.ndarray:
    """Integrate ``dA/dt`` (eq. 2.12) for a constant velocity gradient.

    Args:
        A0: orientation tensors at time 0, shape ``(..., 3, 3)`` (a batch is integrated
            together, each with the same L).
        L: constant velocity gradient, shape ``(3, 3)``, 1/s; need not be traceless.
        law: parameter law giving ``(lam, psi)``; A-dependent laws are evaluated as A evolves.
        r_g: grain shape ratio.
        t: output times, s, non-decreasing and >= 0.
        rtol, atol: tolerances of the adaptive 8th-order Runge-Kutta integrator (DOP853).
        closure: the closure of ``A4 : D``, a name in :data:`orientflow.closures.CLOSURES`
            or a function ``(A, D) -> A4:D``; the thesis's quadratic closure by default.

    Returns:
        A at the times t, shape ``(len(t), ..., 3, 3)``.
    """
    A0, L, t = _orientation(A0), _velocity_gradient(L), _times(t)
    closure_function = closure_named(closure) if isinstance(closure, str) else closure
    batch = A0.shape[:-2]

    def rhs(_time: float, flat: np.ndarray) -> np.ndarray:
        A = flat.reshape(*batch, 3, 3)
        lam, psi = law(r_g, A)
        return closure_rate(A, L, lam, psi, closure_function).ravel()

    from scipy.integrate import solve_ivp  # lazily: it costs 0.35 s of import time

    result = solve_ivp(rhs, (0.0, float(t[-1])), A0.ravel(), method="DOP853", t_eval=t,
                       rtol=rtol, atol=atol)
    if not result.success:
        raise RuntimeError(f"homogeneous: the time integration failed: {result.message}")
    return np.moveaxis(result.y, -1, 0).reshape(t.size, *batch, 3, 3)


def _linear_parts(L: np.ndarray, lam: float, psi: float) -> tuple[np.ndarray, float]:
    D = sym(L)
    return skew(L) + lam * D, float(psi * deviatoric_norm(D) / 3.0)


def linearised_operator(L: np.ndarray, lam: float, psi: float) -> np.ndarray:
    """The 9x9 matrix of ``B -> M B + B M^T + c tr(B) I`` on row-major ``vec(B)``, 1/s."""
    M, c = _linear_parts(_velocity_gradient(L), float(lam), float(psi))
    identity = np.eye(3)
    return np.kron(M, identity) + np.kron(identity, M) + c * np.outer(identity.ravel(),
                                                                      identity.ravel())


def homogeneous_linearised(A0: np.ndarray, L: np.ndarray, lam: float, psi: float,
                           t: np.ndarray) -> np.ndarray:
    """Exact solution for constant ``(lam, psi)``: ``B(t) = exp(K t) B0``, ``A = B / tr B``.

    Args:
        A0: orientation tensors at time 0, shape ``(..., 3, 3)``.
        L: constant velocity gradient ``(3, 3)``, 1/s.
        lam, psi: the model's parameters (constants).
        t: output times, s, non-decreasing and >= 0.

    Returns:
        A at the times t, shape ``(len(t), ..., 3, 3)``.
    """
    from scipy.linalg import expm

    A0, t = _orientation(A0), _times(t)
    K = linearised_operator(L, lam, psi)
    B0 = A0.reshape(-1, 9).T
    out = np.empty((t.size, *A0.shape))
    for k, time in enumerate(t):
        B = (expm(K * time) @ B0).T.reshape(A0.shape)
        out[k] = B / np.trace(B, axis1=-2, axis2=-1)[..., None, None]
    return out


def homogeneous_steady_state(L: np.ndarray, lam: float, psi: float) -> np.ndarray:
    """The steady orientation of a homogeneous flow with constant ``(lam, psi)``, ``(3, 3)``.

    It is the dominant eigenvector of the linearised operator restricted to symmetric B,
    normalised to unit trace; every realisable A0 tends to it when that eigenvalue is real
    and simple.

    Raises:
        ValueError: if the dominant eigenvalue is complex (for example Jeffery orbits,
            psi = 0 in shear), where A oscillates and there is no steady state.
    """
    M, c = _linear_parts(_velocity_gradient(L), float(lam), float(psi))
    operator = np.empty((6, 6))
    for k, (i, j) in enumerate(_SYMMETRIC_INDEX):
        E = np.zeros((3, 3))
        E[i, j] = E[j, i] = 1.0
        image = M @ E + E @ M.T + c * np.trace(E) * np.eye(3)
        operator[:, k] = [image[a, b] for a, b in _SYMMETRIC_INDEX]
    eigenvalues, eigenvectors = np.linalg.eig(operator)
    dominant = int(np.argmax(eigenvalues.real))
    scale = max(1.0, float(np.abs(eigenvalues).max()))
    if abs(eigenvalues[dominant].imag) > 1e-10 * scale:
        raise ValueError(
            f"this flow has no steady orientation for lam={lam:g}, psi={psi:g}: the dominant "
            f"mode of the linearised operator oscillates (eigenvalue {eigenvalues[dominant]:.4g})")
    vector = eigenvectors[:, dominant].real
    B = np.zeros((3, 3))
    for k, (i, j) in enumerate(_SYMMETRIC_INDEX):
        B[i, j] = B[j, i] = vector[k]
    return B / np.trace(B)


def initial_distribution(basis: SphericalHarmonics, A0: np.ndarray | None,
                         initial: str = "bingham") -> np.ndarray:
    """Coefficients ``(n,)`` of a distribution with second moment ``A0`` ``(3, 3)``.

    ``A0 = None`` is the isotropic distribution. ``initial='bingham'``: the Bingham
    (maximum-entropy) distribution with that second moment; ``'quadratic'``: the distribution
    quadratic in p, ``[1 + 15/2 (A0 - I/3) : p p] / (4 pi)``, which has exactly that second
    moment but is negative somewhere when A0's smallest eigenvalue is below 0.2.
    """
    if A0 is None:
        return basis.isotropic()
    A0 = _orientation(A0)
    if A0.shape != (3, 3):
        raise ValueError(f"A0 must be one 3x3 orientation tensor, got shape {A0.shape}")
    # The closure-free moments are loaded on use: importing orientflow.odf (its dataclasses)
    # with the package costs 3 ms of CPU that no solve needs.
    from orientflow.odf import start_distribution

    return start_distribution(basis, A0, initial)


def odf_solution(L: np.ndarray, lam: float, psi: float, times: np.ndarray, *,
                 A0: np.ndarray | None = None, degree: int = 32, initial: str = "bingham",
                 return_distribution: bool = False
                 ) -> np.ndarray | tuple[np.ndarray, np.ndarray, SphericalHarmonics]:
    """The closure-free solution: the orientation distribution's equation in a homogeneous flow.

    Solves Jeffery's drift with ``lam`` and isotropic rotary diffusion of strength
    ``psi |D'| / 6`` (so that the second moment's diffusion term is eq. 2.12's
    ``-psi |D'| (A - I/3)``) by a Galerkin method in the real spherical harmonics of even
    degree up to ``degree``, exactly in time (``orientflow.odf``; docs/model.md, section on
    closures, tabulates its convergence in the degree).

    Args:
        L: constant velocity gradient ``(3, 3)``, 1/s.
        lam, psi: the model's parameters (constants).
        times: output times, s, non-decreasing and >= 0.
        A0: the initial second moment ``(3, 3)``; None (the default) is isotropy.
        degree: the largest spherical-harmonic degree (even).
        initial: how the initial distribution is chosen from A0 (:func:`initial_distribution`).
        return_distribution: also return the coefficients and the basis.

    Returns:
        A at the times, ``(len(times), 3, 3)``; with ``return_distribution`` also the
        coefficients ``(len(times), n)`` and the :class:`~orientflow.odf.SphericalHarmonics`
        (``basis.evaluate(coefficients, p)`` gives the distribution at unit vectors p).
    """
    from scipy.sparse.linalg import expm_multiply

    # Loaded on use, as in initial_distribution.
    from orientflow.odf import SphericalHarmonics

    L, times = _velocity_gradient(L), _times(times)
    basis = SphericalHarmonics(degree)
    K = basis.operator(L, float(lam), float(psi))
    coefficients = np.empty((times.size, basis.size))
    current, now = initial_distribution(basis, A0, initial), 0.0
    for k, time in enumerate(times):
        if time > now:
            current = expm_multiply(K * (time - now), current)
            now = float(time)
        coefficients[k] = current
    A = basis.second_moment(coefficients)
    return (A, coefficients, basis) if return_distribution else A


__all__ = ["homogeneous", "homogeneous_linearised", "homogeneous_steady_state",
           "initial_distribution", "linearised_operator", "odf_solution"]
