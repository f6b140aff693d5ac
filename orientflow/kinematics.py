"""Velocity gradients of a gridded velocity field, and the velocity the march uses.

Derivatives are second-order finite differences: central inside, one-sided at the first and
last node (thesis eqs. 3.10-3.12 with the erratum of science.md section 3: the forward
formula is ``(-3 f_j + 4 f_{j+1} - f_{j+2}) / (2 dx)`` and the spacing is the spacing of the
axis differentiated).  The same three stencils build the matrix the implicit schemes use, so
the field and the march differentiate alike.  A gradient estimator
(:mod:`orientflow.gradients`) may smooth ``u, v`` first; the kinematics then hold the smoothed
field too, and the march advects with and divides by that same field.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np
from scipy import sparse

from orientflow.tensors import deviatoric_norm, skew, sym

if TYPE_CHECKING:
    from orientflow.gradients import GradientEstimator

# Weights of f_{j-1}, f_j, f_{j+1} (interior), f_j, f_{j+1}, f_{j+2} (first node) and
# f_{j-2}, f_{j-1}, f_j (last node), all to be divided by the spacing.
CENTRAL = np.array([-0.5, 0.0, 0.5])
FORWARD = np.array([-1.5, 2.0, -0.5])
BACKWARD = np.array([0.5, -2.0, 1.5])


def derivative(values: np.ndarray, spacing: float, axis: int = -1) -> np.ndarray:
    """Second-order derivative of ``values`` along ``axis`` on a uniform grid.

    Args:
        values: samples, any shape, at least 3 along ``axis``.
        spacing: node spacing along ``axis`` (mm, giving 1/mm times the unit of values).
        axis: the axis differentiated.

    Returns:
        The derivative, same shape as ``values``.
    """
    f = np.moveaxis(np.asarray(values, dtype=float), axis, -1)
    if f.shape[-1] < 3:
        raise ValueError(f"a derivative needs at least 3 nodes along the axis, got {f.shape[-1]}")
    out = np.empty_like(f)
    out[..., 1:-1] = CENTRAL[0] * f[..., :-2] + CENTRAL[2] * f[..., 2:]
    out[..., 0] = FORWARD @ np.moveaxis(f[..., :3], -1, 0)
    out[..., -1] = BACKWARD @ np.moveaxis(f[..., -3:], -1, 0)
    return np.moveaxis(out / spacing, -1, axis)


def derivative_matrix(n: int, spacing: float) -> sparse.csr_matrix:
    """The ``(n, n)`` sparse matrix of :func:`derivative` along one axis of ``n`` nodes."""
    rows = [np.repeat(np.arange(1, n - 1), 2), [0, 0, 0], [n - 1, n - 1, n - 1]]
    cols = [np.column_stack([np.arange(0, n - 2), np.arange(2, n)]).ravel(), [0, 1, 2],
            [n - 3, n - 2, n - 1]]
    vals = [np.tile(CENTRAL[[0, 2]], n - 2), FORWARD, BACKWARD]
    matrix = sparse.coo_matrix(
        (np.concatenate(vals) / spacing, (np.concatenate(rows), np.concatenate(cols))),
        shape=(n, n),
    )
    return matrix.tocsr()


@dataclass(frozen=True)
class Kinematics:
    """Velocity gradient field, the velocity it belongs to, and the parts the model uses.

    Attributes:
        L: velocity gradients, shape ``(ny, nx, 3, 3)``, ``L[..., a, b] = d v_a / d x_b``, 1/s.
        u, v: the velocity the march uses (advection and ``1/v``), ``(ny, nx)``, mm/s: the
            scene's field after the gradient estimator's smoothing; None when only L is
            known (the march then uses the scene's field).
        noise_level: estimated noise of the scene's raw ``u, v`` (standard deviation per
            component, mm/s; :func:`orientflow.gradients.estimate_noise`).
        settings: what made L, e.g. ``{"method": "auto", "chosen": "gaussian",
            "sigma_nodes": 1.8}`` or ``{"method": "exact"}``.
    """

    L: np.ndarray
    u: np.ndarray | None = None
    v: np.ndarray | None = None
    noise_level: float = 0.0
    settings: dict = field(default_factory=dict)

    @classmethod
    def from_velocity(cls, u: np.ndarray, v: np.ndarray, dx: float, dy: float,
                      estimator: str | GradientEstimator | None = None,
                      noise_level: float | None = None) -> Kinematics:
        """Planar kinematics of velocities ``u, v`` (mm/s, shape ``(ny, nx)``), spacings in mm.

        Rows are y (downward), columns x; there is no z-derivative and w = 0.  ``estimator``
        (a name in :data:`orientflow.gradients.GRADIENT_ESTIMATORS` or an instance; None is
        plain finite differences) smooths ``u, v`` before they are differentiated;
        ``noise_level`` (mm/s) is estimated from ``u, v`` when None.
        """
        from orientflow.gradients import estimate_noise, make_estimator

        if noise_level is None:
            noise_level = estimate_noise(u, v)
        u, v, settings = make_estimator(estimator).smooth(u, v, dx, dy, noise_level)
        ny, nx = u.shape
        L = np.zeros((ny, nx, 3, 3))
        L[..., 0, 0] = derivative(u, dx, axis=1)
        L[..., 0, 1] = derivative(u, dy, axis=0)
        L[..., 1, 0] = derivative(v, dx, axis=1)
        L[..., 1, 1] = derivative(v, dy, axis=0)
        return cls(L, u, v, float(noise_level), settings)

    @cached_property
    def D(self) -> np.ndarray:
        """Rate of deformation ``sym(L)``, shape ``(ny, nx, 3, 3)``."""
        return sym(self.L)

    @cached_property
    def W(self) -> np.ndarray:
        """Vorticity ``skew(L)``, shape ``(ny, nx, 3, 3)``."""
        return skew(self.L)

    @cached_property
    def dev_norm(self) -> np.ndarray:
        """``|D'|``, shape ``(ny, nx)``, 1/s."""
        return deviatoric_norm(self.D)

    @cached_property
    def planar(self) -> bool:
        """True when every out-of-plane component of L is exactly zero."""
        out_of_plane = self.L[..., 2, :].any() or self.L[..., :, 2].any()
        return not bool(out_of_plane)
