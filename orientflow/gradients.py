"""Velocity fields from noisy data: noise model, noise level, and gradient estimators.

Measured velocities (grain image velocimetry) carry roughly absolute noise, a fraction of a
pixel per frame, so the relative noise is large where grains are slow.  The march divides by
v and differentiates u and v, and both amplify that noise (docs/model.md).  This module

- adds documented PIV-like noise to a clean field (:func:`piv_noise`,
  :func:`add_velocity_noise`), for synthetic scenes and benchmarks;
- estimates the noise level of a gridded field from its high-frequency residual
  (:func:`estimate_noise`);
- offers gradient estimators (:data:`GRADIENT_ESTIMATORS`): each one smooths ``u`` and ``v``
  (or leaves them as they are) and differentiates the result with the finite differences of
  :mod:`orientflow.kinematics`.  The *same* smoothed ``u, v`` are the ones the march uses for
  its advection term and its ``1/v``, so the gradient and the transport describe one velocity
  field.  ``auto`` chooses its smoothing from the estimated noise level.

Units: lengths mm, velocities mm/s, noise levels mm/s (or as a fraction of ``max |v|``,
the largest speed ``sqrt(u^2 + v^2)`` of the field).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np
from scipy import ndimage

if TYPE_CHECKING:  # the scene layer imports this module; only type hints go the other way
    from orientflow.scenes.scene import Scene

# Immerkaer's mask, the tensor product of two second differences: it annihilates every field
# that is linear in x or in y (and x*y), so on a smooth field it leaves only h^4 f_xxyy and
# the noise; the sum of its squared weights is 36.
_NOISE_MASK = np.outer([1.0, -2.0, 1.0], [1.0, -2.0, 1.0])
_MASK_NORM = 6.0
# Median of |N(0, 1)|: converts a median absolute value into a standard deviation.
_MAD_TO_SIGMA = 1.0 / 0.6744897501960817


def max_speed(u: np.ndarray, v: np.ndarray) -> float:
    """Largest speed ``max sqrt(u^2 + v^2)`` of a field, mm/s (the scale of noise levels)."""
    return float(np.sqrt(np.max(np.asarray(u, float) ** 2 + np.asarray(v, float) ** 2)))


def piv_noise(
    u: np.ndarray,
    v: np.ndarray,
    *,
    absolute: float = 0.005,
    multiplicative: float = 0.0,
    seed: int | np.random.Generator = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """PIV-like noisy copies of a velocity field.

    The noise model: independent Gaussian noise on every node and component,
    ``u' = u (1 + m e1) + a s n1`` and ``v' = v (1 + m e2) + a s n2`` with ``e, n ~ N(0, 1)``,
    ``a = absolute``, ``m = multiplicative`` and ``s = max sqrt(u^2 + v^2)`` of the clean
    field.  The absolute part is what image velocimetry produces (a fraction of a pixel per
    frame, the same everywhere, so it dominates in slow regions, where ``v'`` may become
    slightly negative); the multiplicative part models errors that scale with the
    displacement.  Nothing is clipped.

    Args:
        u, v: clean velocity components, shape ``(ny, nx)``, mm/s.
        absolute: standard deviation of the additive noise as a fraction of ``max |v|``.
        multiplicative: standard deviation of the relative noise (0.05 = 5 %).
        seed: seed of ``numpy.random.default_rng``, or a generator.

    Returns:
        ``(u_noisy, v_noisy)``, same shape, mm/s.
    """
    if absolute < 0 or multiplicative < 0:
        raise ValueError(f"noise levels must be non-negative, got absolute={absolute!r}, "
                         f"multiplicative={multiplicative!r}")
    u, v = np.asarray(u, dtype=float), np.asarray(v, dtype=float)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    scale = absolute * max_speed(u, v)
    # Four independent draws in a fixed order, so a seed gives the same field for any levels.
    e_u, e_v, n_u, n_v = rng.standard_normal((4, *u.shape))
    return (u * (1.0 + multiplicative * e_u) + scale * n_u,
            v * (1.0 + multiplicative * e_v) + scale * n_v)


def add_velocity_noise(scene: Scene, *, absolute: float = 0.005, multiplicative: float = 0.0,
                       seed: int = 0, name: str | None = None) -> Scene:
    """A copy of ``scene`` whose ``u, v`` carry the noise of :func:`piv_noise`.

    The copy has no exact gradient (it would no longer be exact) and records the noise in
    ``provenance["velocity_noise"]`` (model, levels, seed); the clean scene stays the
    validation reference.  Everything else is kept.

    Args:
        scene: the clean scene.
        absolute, multiplicative, seed: see :func:`piv_noise`.
        name: the copy's name (default: the scene's name with the levels appended).
    """
    u, v = piv_noise(scene.u, scene.v, absolute=absolute, multiplicative=multiplicative,
                     seed=seed)
    record = {"model": "orientflow.gradients.piv_noise", "absolute_fraction": float(absolute),
              "multiplicative_fraction": float(multiplicative), "seed": int(seed),
              "max_speed_mm_s": max_speed(scene.u, scene.v)}
    tag = f"{scene.name}_vnoise-a{absolute:g}" + (f"-m{multiplicative:g}" if multiplicative
                                                   else "")
    return dataclasses.replace(scene, u=u, v=v, grad_exact=None, name=name or tag,
                               provenance={**scene.provenance, "velocity_noise": record})


def estimate_noise(u: np.ndarray, v: np.ndarray) -> float:
    """Standard deviation of white noise in ``u`` and ``v`` (mm/s), from the residual.

    The field is convolved with Immerkaer's 3x3 mask ``[1,-2,1] x [1,-2,1]`` (which removes
    everything linear in x or y, so only fourth derivatives of the clean field remain) and
    the median absolute response of both components, scaled to a Gaussian's standard
    deviation, is the estimate.  The median ignores the few nodes where the clean field
    itself curves sharply (the outlet).  For noise that varies over the field (e.g.
    multiplicative) it is a typical value.

    Args:
        u, v: velocity components, shape ``(ny, nx)`` with at least 3 nodes each way, mm/s.

    Returns:
        The estimated noise standard deviation per component, mm/s (0 for a clean field up
        to its smoothness).
    """
    residuals = [ndimage.correlate(np.asarray(f, dtype=float), _NOISE_MASK,
                                   mode="nearest")[1:-1, 1:-1] for f in (u, v)]
    return float(np.median(np.abs(np.concatenate([r.ravel() for r in residuals])))
                 * _MAD_TO_SIGMA / _MASK_NORM)
