"""Velocity gradients of a gridded velocity field, and the velocity the march uses.

Derivatives are the second-order finite differences of :mod:`orientflow.derivatives`.  A
gradient estimator
(:mod:`orientflow.gradients`) may smooth ``u, v`` first; the kinematics then hold the smoothed
field too, and the march advects with and divides by that same field.

Axisymmetric (swirl-free) flow (docs/model.md section 10): x is the radius r >= 0, y
is still downward, and the velocity gradient in the ordering (r, z, theta) gains the hoop
strain rate ``L33 = u_r / r``, whose limit on the axis is ``du_r/dr``.  When the first column
lies on the axis the field is mirrored across it before anything is smoothed or
differentiated (``u_r`` odd, ``v`` even about ``r = 0``), so the axis column gets central
differences with the symmetry condition (``du_r/dr = u_1 / dx``, ``dv/dr = 0``) instead of a
one-sided stencil.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Protocol

import numpy as np

from orientflow.derivatives import derivative
from orientflow.errors import SceneError
from orientflow.gradients import (
    DEFAULT_GRADIENT,
    GradientEstimator,
    estimate_noise,
    make_estimator,
)
from orientflow.tensors import deviatoric_norm, skew, sym


def hoop_rate(u: np.ndarray, du_dr: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """The hoop strain rate ``u_r / r`` (1/s) of axisymmetric flow, ``du_r/dr`` where r = 0.

    Args:
        u: radial velocity ``(..., nx)``, mm/s.
        du_dr: its radial derivative, same shape, 1/s (the limit on the axis).
        radius: signed distance from the axis ``(nx,)``, mm.
    """
    radius = np.asarray(radius, dtype=float)
    axis = radius == 0.0
    return np.where(axis, du_dr, u / np.where(axis, 1.0, radius))


def velocity_gradient(u: np.ndarray, v: np.ndarray, dx: float, dy: float,
                      radius: np.ndarray | None = None) -> np.ndarray:
    """``L`` ``(ny, nx, 3, 3)`` (1/s) of the gridded ``u, v`` (mm/s) by finite differences.

    ``radius`` None: planar (``L33 = 0``); else axisymmetric with the columns at signed
    distances ``radius`` (mm) from the axis and ``L33 = u / r`` (:func:`hoop_rate`).
    """
    ny, nx = u.shape
    L = np.zeros((ny, nx, 3, 3))
    L[..., 0, 0] = derivative(u, dx, axis=1)
    L[..., 0, 1] = derivative(u, dy, axis=0)
    L[..., 1, 0] = derivative(v, dx, axis=1)
    L[..., 1, 1] = derivative(v, dy, axis=0)
    if radius is not None:
        L[..., 2, 2] = hoop_rate(u, L[..., 0, 0], radius)
    return L


@dataclass(frozen=True)
class PlanarRates:
    """The parts of velocity gradients without out-of-plane shear that the planar model uses.

    For ``L`` ``(..., 3, 3)`` with ``L13 = L23 = L31 = L32 = 0`` (planar flow, or the
    meridional plane of axisymmetric flow with the hoop rate in ``L33``), ``D = sym(L)`` has
    the entries ``d11, d12, d22, d33`` and ``W = skew(L)`` the one entry ``w = W12``; each
    is an array of shape ``(...)`` in 1/s.  The one place the planar schemes take them from.
    """

    d11: np.ndarray
    d12: np.ndarray
    d22: np.ndarray
    d33: np.ndarray
    w: np.ndarray

    @classmethod
    def of(cls, L: np.ndarray) -> PlanarRates:
        """The planar parts of ``L`` ``(..., 3, 3)`` (its out-of-plane shear is ignored)."""
        return cls(d11=L[..., 0, 0], d12=0.5 * (L[..., 0, 1] + L[..., 1, 0]),
                   d22=L[..., 1, 1], d33=L[..., 2, 2], w=0.5 * (L[..., 0, 1] - L[..., 1, 0]))

    @property
    def dev_norm(self) -> np.ndarray:
        """``|D'|`` ``(...)``, 1/s: ``D:D - tr(D)^2 / 3`` in closed form (``D33`` is zero in
        planar flow), as :func:`orientflow.tensors.deviatoric_norm` to round-off."""
        d11, d12, d22, d33 = self.d11, self.d12, self.d22, self.d33
        return np.sqrt(np.maximum(
            d11**2 + d22**2 + d33**2 + 2.0 * d12**2 - (d11 + d22 + d33) ** 2 / 3.0, 0.0))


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
                      noise_level: float | None = None,
                      radius: np.ndarray | None = None) -> Kinematics:
        """Kinematics of velocities ``u, v`` (mm/s, shape ``(ny, nx)``), spacings in mm.

        Rows are y (downward), columns x; there is no derivative along the third direction
        and no velocity along it.  ``estimator`` (a name in
        :data:`orientflow.gradients.GRADIENT_ESTIMATORS` or an instance; None is plain
        finite differences) smooths ``u, v`` before they are differentiated;
        ``noise_level`` (mm/s) is estimated from ``u, v`` when None.

        ``radius`` None is planar flow.  Otherwise the flow is axisymmetric: ``radius``
        ``(nx,)`` (mm, >= 0) is the column's distance from the axis, ``u`` the radial
        velocity, and ``L[..., 2, 2] = u / r`` (``du/dr`` on the axis).  A first column at
        ``radius == 0`` is the axis: the field is mirrored across it (``u`` odd, ``v``
        even), smoothed and differentiated on the mirrored grid, and cut back.
        """
        if noise_level is None:
            noise_level = estimate_noise(u, v)
        u, v = np.asarray(u, dtype=float), np.asarray(v, dtype=float)
        nx = u.shape[1]
        on_axis = radius is not None and bool(np.asarray(radius)[0] == 0.0)
        signed_radius: np.ndarray | None
        if on_axis:
            # The full diameter: columns -r_{nx-1} .. r_{nx-1}, the axis in the middle.
            u = np.concatenate([-u[:, :0:-1], u], axis=1)
            v = np.concatenate([v[:, :0:-1], v], axis=1)
            signed_radius = np.concatenate([-np.asarray(radius)[:0:-1], radius])
        else:
            signed_radius = radius
        u, v, settings = make_estimator(estimator).smooth(
            u, v, dx, dy, noise_level, radius=signed_radius)
        L = velocity_gradient(u, v, dx, dy, signed_radius)
        if on_axis:
            u, v, L = u[:, nx - 1:], v[:, nx - 1:], L[:, nx - 1:]
            u[:, 0] = 0.0  # exactly odd: the smoothed mirror pair cancels to round-off
        return cls(L, u, v, float(noise_level), settings)

    def top_rows(self, rows: int) -> Kinematics:
        """The rows ``0 .. rows - 1`` of these kinematics (views), noise level and
        settings kept: what a scene cut to its top rows marches with, so that its rows solve
        exactly as in the whole scene."""
        return Kinematics(self.L[:rows], None if self.u is None else self.u[:rows],
                          None if self.v is None else self.v[:rows], self.noise_level,
                          dict(self.settings))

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
        """True when L has no out-of-plane shear (``L13 = L23 = L31 = L32 = 0``).

        Then ``A13 = A23 = 0`` on the inlet stay 0 and the planar state space holds; the
        out-of-plane stretching ``L33`` (the hoop rate of axisymmetric flow) may be nonzero.
        """
        shear = (self.L[..., 2, :2].any() or self.L[..., :2, 2].any())
        return not bool(shear)


class GriddedFlow(Protocol):
    """What :func:`kinematics_of` reads of a scene (:class:`orientflow.scenes.scene.Scene`
    has it): the gridded velocity, its spacings and noise level, the exact gradient if
    known, and the radius of axisymmetric geometry."""

    name: str
    u: np.ndarray
    v: np.ndarray
    dx: float
    dy: float
    velocity_noise: float
    grad_exact: np.ndarray | None

    @property
    def radius(self) -> np.ndarray | None: ...


def kinematics_of(scene: GriddedFlow, exact: bool = False,
                  gradient: Any = DEFAULT_GRADIENT) -> Kinematics:
    """The kinematics a solve of ``scene`` marches with, computed (never cached: the caller
    that solves a scene many times, a fit, computes them once and hands them to every solve
    as :attr:`orientflow.schemes.options.SolveOptions.kinematics`).

    Args:
        scene: the gridded flow (a :class:`~orientflow.scenes.scene.Scene`).
        exact: use ``scene.grad_exact`` and the raw ``u, v`` instead of estimating.
        gradient: the gradient estimator, a name in
            :data:`orientflow.gradients.GRADIENT_ESTIMATORS` or an instance (None: plain
            finite differences); ignored with ``exact``.  The default is
            :func:`orientflow.solve`'s.

    Raises:
        SceneError: ``exact`` and the scene has no exact gradient.
    """
    if exact:
        if scene.grad_exact is None:
            raise SceneError(f"scene {scene.name!r} has no exact velocity gradient")
        return Kinematics(scene.grad_exact, scene.u, scene.v, scene.velocity_noise,
                          {"method": "exact"})
    return Kinematics.from_velocity(scene.u, scene.v, scene.dx, scene.dy, gradient,
                                    scene.velocity_noise, radius=scene.radius)
