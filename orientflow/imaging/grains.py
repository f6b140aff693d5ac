"""Grains for synthetic radiographs: shapes, shadows, axes with a given second moment, and
Jeffery's equation (the parts of :mod:`orientflow.imaging.synthetic` about one grain)."""

from __future__ import annotations

import numpy as np
from scipy import special

from orientflow.errors import ConfigError
from orientflow.synthetic.generate import GRAINS

# ---------------------------------------------------------------------------------------------
# Grains, shadows and the projected thickness


def grain_semi_axes(grain: str) -> tuple[float, float]:
    """``(a, b)``: the semi-axis along the symmetry axis and the other one, mm."""
    if grain not in GRAINS:
        raise ConfigError(f"grain must be one of {sorted(GRAINS)}, got {grain!r}")
    return 0.5 * GRAINS[grain].axis_mm, 0.5 * GRAINS[grain].diameter_mm


def jeffery_lambda(r_g: float) -> float:
    """Jeffery's ``lam = (r_e^2 - 1)/(r_e^2 + 1)`` of an ellipsoid of aspect ratio ``r_e``,
    written with the shape ratio ``r_g = (r_e - 1)/(r_e + 1)``: ``2 r_g / (1 + r_g^2)``."""
    return 2.0 * r_g / (1.0 + r_g * r_g)


def shadow_ellipses(axes: np.ndarray, a: float, b: float) -> tuple[np.ndarray, np.ndarray]:
    """Shadow ellipses and central thicknesses of ellipsoids with unit symmetry axes ``axes``.

    Args:
        axes: ``(n, 3)`` unit symmetry axes (index 2 along the beam).
        a, b: semi-axis along the symmetry axis and the other one (any length unit).

    Returns:
        ``(S, t_max)``: ``S`` ``(n, 2, 2)``, the top-left block of ``Sigma = b^2 I + (a^2 -
        b^2) p p^T`` (the shadow is ``d^T S^-1 d <= 1``), and ``t_max`` ``(n,)``, the
        thickness through the centre, ``2 a b^2 / sqrt(det S)``.
    """
    in_plane = axes[:, :2]
    S = (a * a - b * b) * in_plane[:, :, None] * in_plane[:, None, :]
    S[:, 0, 0] += b * b
    S[:, 1, 1] += b * b
    det = S[:, 0, 0] * S[:, 1, 1] - S[:, 0, 1] ** 2
    return S, 2.0 * a * b * b / np.sqrt(det)


def projected_thickness(axis: np.ndarray, a: float, b: float,
                        offsets: np.ndarray) -> np.ndarray:
    """Chord length along the beam (z) through an ellipsoid at in-plane ``offsets``.

    Args:
        axis: ``(3,)`` unit symmetry axis.
        a, b: semi-axes (along the symmetry axis, across), same unit as ``offsets``.
        offsets: ``(..., 2)`` in-plane offsets ``d`` from the centre.

    Returns:
        ``(...)`` thickness ``t_max sqrt(1 - d^T S^-1 d)``, 0 outside the shadow.
    """
    S, t_max = shadow_ellipses(np.asarray(axis, float).reshape(1, 3), a, b)
    q = np.einsum("...i,ij,...j->...", offsets, np.linalg.inv(S[0]), offsets)
    return t_max[0] * np.sqrt(np.clip(1.0 - q, 0.0, None))


# ---------------------------------------------------------------------------------------------
# Axes with a given second moment: the angular central Gaussian


def acg_second_moment(scales: np.ndarray) -> np.ndarray:
    """Diagonal second moment ``<p_i^2>`` of ``p = x / |x|``, ``x ~ N(0, diag(scales))``.

    ``<p_i^2> = int_0^inf s_i (1 + 2u s_i)^-3/2 prod_(j != i) (1 + 2u s_j)^-1/2 du`` (from
    ``1/|x|^2 = int_0^inf exp(-u |x|^2) du``) ``= R_D(1/s_j, 1/s_k, 1/s_i) / (3 sqrt(s_i s_j
    s_k))`` with Carlson's symmetric integral ``R_D``.

    Args:
        scales: ``(..., 3)`` positive variances.

    Returns:
        ``(..., 3)``, summing to 1.
    """
    inverse = 1.0 / scales
    root = np.sqrt(np.prod(scales, axis=-1))
    moments = [special.elliprd(inverse[..., (i + 1) % 3], inverse[..., (i + 2) % 3],
                               inverse[..., i]) for i in range(3)]
    return np.stack(moments, axis=-1) / (3.0 * root[..., None])


def acg_roots(A: np.ndarray, tolerance: float = 1e-10, max_iterations: int = 500) -> np.ndarray:
    """Roots ``C`` (symmetric) such that ``C z / |C z|``, ``z ~ N(0, I)``, has second moment A.

    The eigenvalues ``s`` of ``Sigma = C^2`` solve ``acg_second_moment(s) = eig(A)`` (same
    eigenvectors); the fixed point ``s <- s eig(A) / acg_second_moment(s)`` finds them
    (eigenvalues of A are floored at 1e-9 so perfect alignment stays finite).

    Args:
        A: ``(..., 3, 3)`` symmetric, trace 1, positive semi-definite.

    Returns:
        ``(..., 3, 3)``.
    """
    A = np.asarray(A, float)
    if not np.all(np.isfinite(A)):
        raise ConfigError(f"orientation tensors A must be finite, got "
                          f"{np.count_nonzero(~np.isfinite(A))} non-finite entries")
    eigenvalues, vectors = np.linalg.eigh(A)
    if np.any(eigenvalues < -1e-6) or np.any(np.abs(eigenvalues.sum(-1) - 1.0) > 1e-6):
        raise ConfigError("orientation tensors A must be positive semi-definite with trace 1 "
                          f"(eigenvalues found from {eigenvalues.min():.3g} to "
                          f"{eigenvalues.max():.3g})")
    target = np.clip(eigenvalues, 1e-9, None)
    target /= target.sum(-1, keepdims=True)
    scales = target.copy()
    for _ in range(max_iterations):
        moments = acg_second_moment(scales)
        if np.max(np.abs(moments - target) / target) < tolerance:
            break
        scales = scales * target / moments
        scales /= scales.max(-1, keepdims=True)
    return np.einsum("...ij,...j,...kj->...ik", vectors, np.sqrt(scales), vectors)


def _unit(vectors: np.ndarray) -> np.ndarray:
    return vectors / np.linalg.norm(vectors, axis=-1, keepdims=True)


def sample_axes(A: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``(n, 3)`` unit axes drawn independently with second moment ``A`` ``(3, 3)``."""
    root = acg_roots(A)
    return _unit(rng.standard_normal((n, 3)) @ root)


# ---------------------------------------------------------------------------------------------
# Jeffery's equation


def jeffery_step(axes: np.ndarray, gradient: np.ndarray, lam: float, dt: float,
                 rotary_diffusion_psi: float = 0.0,
                 rng: np.random.Generator | None = None) -> np.ndarray:
    """Turn unit axes by Jeffery's equation over ``dt`` with a frozen in-plane gradient.

    ``dp/dt = M p - (p.M p) p``, ``M = W + lam D``, has the exact solution
    ``exp(M t) p0 / |exp(M t) p0|`` (:func:`orientflow.imaging._splat.turn_axis`, the
    kernel the sequences use: the exponential's action by its Taylor series, to round-off).

    Args:
        axes: ``(n, 3)`` unit axes.
        gradient: ``(n, 3, 3)`` ``L[a, b] = d v_a / d x_b`` (1/s), or its in-plane block
            ``(n, 2, 2)`` in planar flow.
        lam: the tumbling parameter (Jeffery's for an ellipsoid: :func:`jeffery_lambda`).
        dt: time step, s.
        rotary_diffusion_psi: psi of an isotropic rotary diffusion ``D_r = psi |D'| / 6``:
            after the deterministic turn, ``p <- (p + sqrt(2 D_r dt) (I - p p^T) xi) / |...|``
            (``xi`` standard normal), so ``<p p^T>`` relaxes to ``I/3`` at rate
            ``psi |D'|``, the psi term of the continuum model.
        rng: the generator for ``xi`` (required when ``rotary_diffusion_psi > 0``).

    Returns:
        ``(n, 3)`` the new unit axes.
    """
    # Imported on use: importing _splat loads numba (about 0.6 s of CPU).
    from orientflow.imaging import _splat

    turned = np.array(axes, dtype=float, order="C")
    gradient = np.asarray(gradient, float)
    full = np.zeros((turned.shape[0], 3, 3))
    full[:, :gradient.shape[1], :gradient.shape[2]] = gradient
    kicks = _kicks(turned.shape[0], rotary_diffusion_psi, rng)
    _splat.turn_axes(turned, full, float(lam), float(dt), float(rotary_diffusion_psi), kicks)
    return turned


def _kicks(n: int, psi: float, rng: np.random.Generator | None) -> np.ndarray:
    """Standard normals ``(n, 3)`` for the rotary diffusion, or an empty array without it."""
    if psi < 0:
        raise ConfigError(f"rotary_diffusion_psi must be >= 0, got {psi!r}")
    if psi == 0:
        return np.empty((0, 3))
    if rng is None:
        raise ValueError("jeffery_step: rotary diffusion needs an rng")
    return rng.standard_normal((n, 3))
