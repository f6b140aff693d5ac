"""Axisymmetric (swirl-free) analytic scenes: a flat-bottomed silo and a conical hopper.

Both are meridional half-planes (docs/model.md section 10): x is the radius r >= 0 with the
first column on the axis, y points down, u is the radial and v the downward velocity, and
the velocity gradient in the ordering (r, z, theta) carries the hoop rate ``L33 = u / r``.
Velocities and all their derivatives are analytic, so each scene carries its exact gradient.

- :func:`kinematic_silo`: the kinematic model (docs/model.md section 7) in cylindrical
  coordinates, ``u = B dv/dr`` and ``dv/dz = B (1/r) d/dr (r dv/dr)`` (z the height above the
  orifice), for a cylinder of radius R with a central orifice of radius R0 in its flat floor:
  the Fourier-Bessel series of :func:`silo_velocity`.
- :func:`conical_hopper`: radial flow towards the apex of a cone (:func:`cone_velocity`).
"""

from __future__ import annotations

import numpy as np

from orientflow.scenes.hopper import RICE_R_G, analytic_scene
from orientflow.scenes.scene import Scene

# Rows 5..110 as the thesis window, and the columns within 27.4 mm of the axis (16 nodes at
# 1.712 mm, the half-width of the thesis window's 31 columns about the outlet).
SILO_WINDOW = (4, 110, 0, 17)
# The default inlet's eigenvalues (r-z major, r-z minor, hoop): A_rr = A_theta_theta on the
# axis, where the major axis is horizontal (see axisymmetric_inlet).
AXISYMMETRIC_INLET = (0.45, 0.10, 0.45)


def _silo_modes(radius: float, B: float, z_min: float) -> np.ndarray:
    """Wave numbers ``k_n = j_{1,n} / R`` (1/mm) whose weight ``exp(-B k^2 z_min)`` matters."""
    # scipy.special on use (in the three functions that evaluate Bessel functions): its
    # import costs a run that never builds a silo about 0.3 s of CPU (docs/speed.md).
    from scipy import special

    k_needed = np.sqrt(39.0 / (B * max(z_min, 1e-9)))  # exp(-39) ~ 1e-17
    n_max = int(np.clip(np.ceil(k_needed * radius / np.pi) + 2, 8, 20000))
    return special.jn_zeros(1, n_max) / radius


def _j1_over_x(x: np.ndarray) -> np.ndarray:
    """``J1(x) / x``, 1/2 at x = 0."""
    from scipy import special

    small = np.abs(x) < 1e-8
    return np.where(small, 0.5 - x * x / 16.0, special.j1(x) / np.where(small, 1.0, x))


def silo_velocity(
    r: np.ndarray, z: np.ndarray, radius: float, orifice_radius: float, B: float,
    mean_velocity: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Kinematic-model velocity of a flat-bottomed cylindrical silo and its exact gradient.

    With ``k_n = j_{1,n} / R`` (``j_{1,n}`` the zeros of J1, so that ``dv/dr = 0`` and hence
    ``u = 0`` at the wall) and ``V`` the mean downward velocity,
    ``v = V [1 + sum_n c_n J0(k_n r) exp(-B k_n^2 z)]``,
    ``c_n = 2 J1(k_n R0) / (k_n R0 J0(j_{1,n})^2)``: the Fourier-Bessel series of a uniform
    outflow through the orifice ``r < R0`` at ``z = 0``.  ``u = B dv/dr`` (towards the axis),
    and the field is incompressible: ``du/dr + u/r + dv/dy = 0``.

    Args:
        r: distance from the axis, mm (>= 0), any shape.
        z: height above the silo floor, mm (> 0), broadcasting with r.
        radius: silo radius R, mm.
        orifice_radius: orifice radius R0, mm.
        B: kinematic constant, mm.
        mean_velocity: V, the mean downward velocity (flow rate over pi R^2), mm/s.

    Returns:
        ``(u, v, L)``: u (radial, positive outward) and v (downward) in mm/s, and
        ``L[..., a, b] = d v_a / d x_b`` (1/s) in the ordering (r, y, theta) with y downward
        (``y = -z``): ``L11 = du/dr``, ``L12 = du/dy``, ``L21 = dv/dr``, ``L22 = dv/dy``,
        ``L33 = u/r`` (its limit ``du/dr`` on the axis).
    """
    from scipy import special

    r, z = np.broadcast_arrays(np.asarray(r, float), np.asarray(z, float))
    k = _silo_modes(radius, B, float(z.min()))
    weight = (2.0 * mean_velocity * special.j1(k * orifice_radius)
              / (k * orifice_radius * special.j0(k * radius) ** 2))
    kr = k * r[..., None]
    decay = weight * np.exp(-B * k**2 * z[..., None])
    j0, j1_x = special.j0(kr), _j1_over_x(kr)
    v = mean_velocity + np.sum(decay * j0, axis=-1)
    v_r = -np.sum(decay * k * special.j1(kr), axis=-1)
    v_z = -B * np.sum(decay * k**2 * j0, axis=-1)
    hoop = -B * np.sum(decay * k**2 * j1_x, axis=-1)  # u / r = B v_r / r
    u = B * v_r
    L = np.zeros((*r.shape, 3, 3))
    L[..., 0, 0] = v_z - hoop  # du/dr = B d2v/dr2, and B (v_rr + v_r / r) = v_z
    L[..., 0, 1] = -B * B * np.sum(decay * k**3 * special.j1(kr), axis=-1)  # -B d(v_r)/dz
    L[..., 1, 0] = v_r
    L[..., 1, 1] = -v_z
    L[..., 2, 2] = hoop
    return u, v, L


def cone_velocity(
    r: np.ndarray, z: np.ndarray, half_angle: float, profile_width: float,
    flux: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Radial flow into the apex of a cone and its exact gradient.

    The velocity points at the apex (``r = z = 0``) with magnitude ``q(phi) / rho^2``, rho the
    distance from the apex and phi the angle from the axis; ``q = flux exp(-(phi /
    (profile_width half_angle))^2)`` is faster on the axis than at the wall (a rough, slipping
    wall; any ``q(phi)`` is incompressible).  Nodes beyond the wall ``phi > half_angle`` carry
    the same formula's continuation.

    Args:
        r: distance from the axis, mm (>= 0); z: height above the apex, mm (> 0).
        half_angle: the cone's half angle, radians.
        profile_width: width of q in units of the half angle.
        flux: q on the axis, mm^3/s per steradian.

    Returns:
        ``(u, v, L)`` as :func:`silo_velocity`.
    """
    r, z = np.broadcast_arrays(np.asarray(r, float), np.asarray(z, float))
    rho2 = r * r + z * z
    rho = np.sqrt(rho2)
    phi = np.arctan2(r, z)
    width = profile_width * half_angle
    q = flux * np.exp(-((phi / width) ** 2))
    q_phi = -2.0 * phi / width**2 * q
    # u = -f r, v = f z with f = q / rho^3; phi_r = z / rho^2, phi_z = -r / rho^2.
    f = q / (rho2 * rho)
    f_r = (q_phi * z - 3.0 * q * r) / (rho2 * rho2 * rho)
    f_z = (-q_phi * r - 3.0 * q * z) / (rho2 * rho2 * rho)
    u, v = -f * r, f * z
    L = np.zeros((*r.shape, 3, 3))
    L[..., 0, 0] = -f - r * f_r
    L[..., 0, 1] = r * f_z  # d/dy = -d/dz
    L[..., 1, 0] = z * f_r
    L[..., 1, 1] = -(f + z * f_z)
    L[..., 2, 2] = -f  # u / r, regular on the axis
    return u, v, L


def axisymmetric_inlet(r: np.ndarray, radius: float, eigenvalues: tuple[float, float, float],
                       tilt: float) -> np.ndarray:
    """Smooth, realisable inlet tensors ``(nx, 3, 3)`` in (r, z, theta), regular on the axis.

    ``eigenvalues`` are (in the r-z plane, major; in the r-z plane, minor; hoop) and sum to 1;
    the r-z major axis is tilted by ``tilt sin(pi r / R)`` radians from the horizontal (odd in
    r, so ``A_rz = 0`` on the axis).  Regularity on the axis needs ``A_rr = A_theta_theta``
    there: when the major axis is horizontal that is ``eigenvalues[0] == eigenvalues[2]``,
    when vertical ``eigenvalues[1] == eigenvalues[2]``; the caller chooses.
    """
    if not np.isclose(sum(eigenvalues), 1.0) or min(eigenvalues) < 0:
        raise ValueError(f"inlet eigenvalues must be non-negative and sum to 1, got {eigenvalues}")
    angle = tilt * np.sin(np.pi * np.asarray(r, float) / radius)
    c, s = np.cos(angle), np.sin(angle)
    major, minor, hoop = eigenvalues
    A = np.zeros((np.size(r), 3, 3))
    A[:, 0, 0] = major * c * c + minor * s * s
    A[:, 1, 1] = major * s * s + minor * c * c
    A[:, 0, 1] = A[:, 1, 0] = (major - minor) * c * s
    A[:, 2, 2] = hoop
    return A


def kinematic_silo(
    *,
    radius: float | None = None, orifice_radius: float = 5.0, B: float = 2.0,
    height_above_orifice: float = 1.712,
    nx: int = 39, ny: int = 119, spacing: float = 1.712,
    r_g: float = RICE_R_G, mean_velocity: float = 10.0,
    inlet_eigenvalues: tuple[float, float, float] = AXISYMMETRIC_INLET, inlet_tilt: float = 0.15,
    window: tuple[int, int, int, int] | None = SILO_WINDOW, name: str | None = None,
) -> Scene:
    """A flat-bottomed cylindrical silo with a central orifice, axisymmetric.

    The grid is the r-z half-plane: ``nx`` columns from the axis (r = 0) outward at
    ``spacing`` mm, ``ny`` rows whose last lies ``height_above_orifice`` mm above the floor;
    row 0 is the inlet.  The velocity is :func:`silo_velocity`; the scene carries its exact
    gradient.  The default grid is the thesis grid's rows and half its columns: a silo of
    130 mm diameter (R = 38 x 1.712 mm = 65.06 mm).

    Args:
        radius: silo radius R, mm; default the last column's r, ``(nx - 1) spacing``.
        orifice_radius, B, height_above_orifice, spacing: mm.
        nx, ny: node counts in r and y.
        r_g: grain shape ratio (default jasmine rice).
        mean_velocity: mean downward velocity far above the orifice, mm/s.
        inlet_eigenvalues, inlet_tilt: see :func:`axisymmetric_inlet`.
        window: analysis window; the default :data:`SILO_WINDOW` is kept only on a grid
            that contains it.
    """
    r = np.arange(nx) * spacing
    R = float(r[-1]) if radius is None else float(radius)
    if window is not None and (window[1] > ny or window[3] > nx):
        window = None

    def velocity(y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        z = height_above_orifice + (y[-1] - y)
        return silo_velocity(r[None, :], z[:, None], R, orifice_radius, B, mean_velocity)

    return analytic_scene(
        "kinematic_silo", nx, ny, spacing, velocity,
        axisymmetric_inlet(r, R, inlet_eigenvalues, inlet_tilt), r_g=r_g,
        name=name or f"kinematic_silo_R0-{orifice_radius:g}mm_B-{B:g}mm", window=window,
        geometry="axisymmetric", radius_mm=R, orifice_radius_mm=orifice_radius, B_mm=B,
        height_above_orifice_mm=height_above_orifice, spacing_mm=spacing,
        mean_velocity_mm_s=mean_velocity, inlet_eigenvalues=list(inlet_eigenvalues),
        inlet_tilt_rad=inlet_tilt)


def conical_hopper(
    *,
    half_angle_deg: float = 30.0, outlet_radius: float = 5.0, profile_width: float = 1.0,
    nx: int = 39, ny: int = 119, spacing: float = 1.712,
    r_g: float = RICE_R_G, outlet_velocity: float = 100.0,
    inlet_eigenvalues: tuple[float, float, float] = AXISYMMETRIC_INLET, inlet_tilt: float = 0.15,
    window: tuple[int, int, int, int] | None = None, name: str | None = None,
) -> Scene:
    """A conical hopper with radial flow into its apex, axisymmetric.

    The last row is the outlet plane, at the height above the apex where the cone's radius is
    ``outlet_radius``; the velocity there on the axis is ``outlet_velocity``.  Columns beyond
    the wall radius of their row lie outside the hopper and carry the continuation of
    :func:`cone_velocity`.  The scene carries its exact gradient.

    Args:
        half_angle_deg: the cone's half angle, degrees.
        outlet_radius, spacing: mm.
        profile_width: see :func:`cone_velocity`.
        outlet_velocity: downward velocity on the axis at the outlet, mm/s.
        Others as :func:`kinematic_silo` (the inlet's R is the wall radius of the top row).
    """
    half_angle = np.radians(half_angle_deg)
    r = np.arange(nx) * spacing
    z_outlet = outlet_radius / np.tan(half_angle)
    flux = outlet_velocity * z_outlet**2
    top_radius = float((z_outlet + (ny - 1) * spacing) * np.tan(half_angle))

    def velocity(y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        z = z_outlet + (y[-1] - y)
        return cone_velocity(r[None, :], z[:, None], half_angle, profile_width, flux)

    return analytic_scene(
        "conical_hopper", nx, ny, spacing, velocity,
        axisymmetric_inlet(r, top_radius, inlet_eigenvalues, inlet_tilt), r_g=r_g,
        name=name or f"conical_hopper_{half_angle_deg:g}deg_R0-{outlet_radius:g}mm",
        window=window, geometry="axisymmetric", half_angle_deg=half_angle_deg,
        outlet_radius_mm=outlet_radius, profile_width=profile_width, spacing_mm=spacing,
        z_of_last_row_mm=float(z_outlet), outlet_velocity_mm_s=outlet_velocity,
        top_radius_mm=top_radius, inlet_eigenvalues=list(inlet_eigenvalues),
        inlet_tilt_rad=inlet_tilt)


__all__ = ["SILO_WINDOW", "axisymmetric_inlet", "cone_velocity", "conical_hopper",
           "kinematic_silo", "silo_velocity"]
