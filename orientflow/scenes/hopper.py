"""The kinematic model of hopper flow (docs/model.md section 7) as an analytic scene."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from orientflow.errors import SceneError
from orientflow.scenes.scene import THESIS_WINDOW, Scene

RICE_R_G = (6.7 - 1.5) / (6.7 + 1.5)


def _series_terms(width: float, outlet_width: float, B: float, z_min: float) -> np.ndarray:
    """Mode numbers n >= 1 whose weight exp(-B k_n^2 z_min) still matters (> 1e-17)."""
    k1_squared = (2.0 * np.pi / width) ** 2
    n_max = int(np.ceil(np.sqrt(39.0 / (B * k1_squared * max(z_min, 1e-9)))))
    return np.arange(1, min(max(n_max, 8), 20000) + 1)


def hopper_velocity(
    X: np.ndarray, z: np.ndarray, width: float, outlet_width: float, B: float,
    mean_velocity: float, wall_layer: float | None = None, wall_slip: float = 1.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Kinematic-model velocity and its exact gradient, optionally with wall friction.

    Without friction (``wall_layer=None``) this is the kinematic model's cosine series
    ``v0``, ``u0 = B dv0/dX``: the side walls carry ``u = 0`` and are shear-free
    (``dv/dX = 0``).  With friction, a boundary layer of thickness ``wall_layer`` slows the
    flow next to the walls and the flux it removes is spread evenly over the width, keeping
    the field incompressible and ``u = 0`` on the walls:

        phi(X) = (1 - wall_slip) cosh(X / wall_layer) / cosh(W / (2 wall_layer))
        v = v0 (1 - phi) + c(z),     c(z) = (2/W) int_0^{W/2} v0 phi dX
        u = u0 - int_0^X (dv0/dz) phi dX' + c'(z) X

    so ``v`` at the wall is ``wall_slip`` times the frictionless value plus ``c(z)``, and the
    wall shear ``dv/dX = -v0 phi'`` is non-zero.  Every integral is in closed form, so u, v
    and L stay analytic.

    Args:
        X: horizontal offset from the outlet centre, mm, any shape.
        z: height above the outlet, mm (> 0), broadcasting with X.
        width: hopper width W between the side walls, mm.
        outlet_width: slot width W0, mm.
        B: kinematic constant, mm.
        mean_velocity: Q / W, the mean downward velocity, mm/s.
        wall_layer: thickness of the wall boundary layer, mm (None: shear-free walls).
        wall_slip: in (0, 1]: the share of the frictionless velocity kept at the wall.

    Returns:
        ``(u, v, L)``: u (towards the centre) and v (downward) in mm/s, and
        ``L[..., a, b] = d v_a / d x_b`` in 1/s with x to the right and y downward (z = -y).
    """
    X, z = np.broadcast_arrays(np.asarray(X, float), np.asarray(z, float))
    n = _series_terms(width, outlet_width, B, float(z.min()))
    k = 2.0 * np.pi * n / width
    weight = 2.0 * mean_velocity * np.sinc(n * outlet_width / width)
    decay = np.exp(-B * k**2 * z[..., None])
    cos, sin = np.cos(k * X[..., None]), np.sin(k * X[..., None])
    v = mean_velocity + np.sum(weight * cos * decay, axis=-1)
    v_X = np.sum(-weight * k * sin * decay, axis=-1)
    v_XX = np.sum(-weight * k**2 * cos * decay, axis=-1)
    v_XXX = np.sum(weight * k**3 * sin * decay, axis=-1)
    u = B * v_X
    L = np.zeros((*X.shape, 3, 3))
    L[..., 0, 0] = B * v_XX  # du/dx
    L[..., 0, 1] = -B**2 * v_XXX  # du/dy = -B d(v_X)/dz
    L[..., 1, 0] = v_X  # dv/dx
    L[..., 1, 1] = -B * v_XX  # dv/dy = -dv/dz = -B v_XX
    if wall_layer is None:
        return u, v, L
    if not (wall_layer > 0 and 0.0 < wall_slip <= 1.0):
        raise ValueError(f"wall_layer must be > 0 mm and wall_slip in (0, 1], got "
                         f"{wall_layer!r} and {wall_slip!r}")
    a = 1.0 / wall_layer
    half = 0.5 * width
    strength = (1.0 - wall_slip) / np.cosh(a * half)
    phi = strength * np.cosh(a * X)
    phi_X = strength * a * np.sinh(a * X)
    # d^j v0 / dz^j of the series: each z-derivative brings a factor -B k^2.
    rate = -B * k**2
    v_z = np.sum(weight * rate * cos * decay, axis=-1)
    # int_0^X cos(k X') cosh(a X') dX', per mode, and its value at the wall (k W/2 = n pi).
    modes = (a * np.sinh(a * X[..., None]) * cos + k * np.cosh(a * X[..., None]) * sin) / (
        a**2 + k**2)
    at_wall = a * np.sinh(a * half) * (-1.0) ** n / (a**2 + k**2)
    scale = 2.0 / width * strength
    c_z = scale * np.sum(weight * rate * decay * at_wall, axis=-1)
    c_zz = scale * np.sum(weight * rate**2 * decay * at_wall, axis=-1)
    c = scale * (mean_velocity * np.sinh(a * half) / a
                 + np.sum(weight * decay * at_wall, axis=-1))
    J = strength * np.sum(weight * rate * decay * modes, axis=-1)
    J_z = strength * np.sum(weight * rate**2 * decay * modes, axis=-1)
    u_wall = u - J + c_z * X
    v_wall = v * (1.0 - phi) + c
    L[..., 0, 0] = B * v_XX - v_z * phi + c_z  # du/dx
    L[..., 0, 1] = -(B**2 * v_XXX - J_z + c_zz * X)  # du/dy = -du/dz
    L[..., 1, 0] = v_X * (1.0 - phi) - v * phi_X  # dv/dx
    L[..., 1, 1] = -(v_z * (1.0 - phi) + c_z)  # dv/dy = -dv/dz
    return u_wall, v_wall, L


def inlet_orientation(X: np.ndarray, width: float, eigenvalues: tuple[float, float, float],
                      tilt: float) -> np.ndarray:
    """Smooth, realisable inlet tensors ``(nx, 3, 3)``: grains lying mostly horizontally.

    The in-plane principal axis is tilted by ``tilt * sin(2 pi X / W)`` radians from the
    horizontal; ``eigenvalues`` (in-plane major, in-plane minor, out-of-plane) sum to 1.
    """
    if not np.isclose(sum(eigenvalues), 1.0) or min(eigenvalues) < 0:
        raise SceneError(f"inlet eigenvalues must be non-negative and sum to 1, got {eigenvalues}")
    angle = tilt * np.sin(2.0 * np.pi * X / width)
    major = np.stack([np.cos(angle), np.sin(angle), np.zeros_like(angle)], axis=-1)
    minor = np.stack([-np.sin(angle), np.cos(angle), np.zeros_like(angle)], axis=-1)
    A = (eigenvalues[0] * major[:, :, None] * major[:, None, :]
         + eigenvalues[1] * minor[:, :, None] * minor[:, None, :])
    A[:, 2, 2] = eigenvalues[2]
    return A


def analytic_scene(generator: str, nx: int, ny: int, spacing: float,
                   velocity: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]],
                   inlet: np.ndarray, *, r_g: float, name: str,
                   window: tuple[int, int, int, int] | None, geometry: str = "planar",
                   **parameters: object) -> Scene:
    """A scene of one of the analytic generators, with the provenance a reference reads.

    Args:
        generator: ``kinematic_hopper``, ``kinematic_silo`` or ``conical_hopper``.
        nx, ny, spacing: the grid, ``nx`` by ``ny`` nodes ``spacing`` mm apart from (0, 0).
        velocity: ``(u, v, L)`` of the generator at the heights ``z`` ``(ny, 1)`` (mm) of the
            rows above the outlet: ``z = velocity_height + (y_last - y)``; see ``parameters``.
        inlet: the inlet tensors ``(nx, 3, 3)``.
        r_g, name, window, geometry: as :class:`~orientflow.scenes.scene.Scene`.
        **parameters: the generator's parameters as recorded in the provenance (mm, mm/s,
            degrees, radians as their names say), in the order given: ``spacing_mm``,
            ``inlet_eigenvalues`` and ``inlet_tilt_rad`` among them; None is not recorded.
    """
    x, y = np.arange(nx) * spacing, np.arange(ny) * spacing
    u, v, L = velocity(y)
    provenance: dict[str, object] = {"generator": f"orientflow.{generator}", "synthetic": True}
    if geometry != "planar":
        provenance["geometry"] = geometry
    provenance.update((key, value) for key, value in parameters.items() if value is not None)
    return Scene(x=x, y=y, u=u, v=v, r_g=r_g, geometry=geometry, A_inlet=inlet, name=name,
                 grad_exact=L, window=window, provenance=provenance)


def kinematic_hopper(
    *,
    width: float = 130.0, outlet_width: float = 10.0, B: float = 2.0,
    height_above_outlet: float = 1.712,
    nx: int = 78, ny: int = 119, spacing: float = 1.712,
    r_g: float = RICE_R_G, mean_velocity: float = 10.0,
    inlet_eigenvalues: tuple[float, float, float] = (0.6, 0.25, 0.15), inlet_tilt: float = 0.15,
    window: tuple[int, int, int, int] | None = THESIS_WINDOW, name: str | None = None,
    wall_layer: float | None = None, wall_slip: float = 1.0,
) -> Scene:
    """A flat-bottom hopper scene with the analytic kinematic-model velocity field.

    The grid is ``nx`` by ``ny`` nodes at ``spacing`` mm, centred on the slot outlet; its last
    row lies ``height_above_outlet`` mm above the outlet and row 0 is the inlet.  Nodes beyond
    the side walls (the thesis grid spans 131.8 mm of the 130 mm hopper) see the series'
    mirror image, which is smooth.  The scene carries its exact velocity gradient.

    Args:
        width, outlet_width, B, height_above_outlet, spacing: mm.
        nx, ny: node counts in x and y.
        r_g: grain shape ratio (default jasmine rice, +0.634).
        mean_velocity: mean downward velocity far above the outlet, mm/s.
        inlet_eigenvalues, inlet_tilt: see :func:`inlet_orientation`.
        window: analysis window; defaults to the thesis window when the grid is the
            thesis grid, else None.
        wall_layer, wall_slip: wall friction (see :func:`hopper_velocity`); None: shear-free
            walls.
    """
    X = np.arange(nx) * spacing
    X = X - X.mean()
    if window == THESIS_WINDOW and (nx, ny) != (78, 119):
        window = None

    def velocity(y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        z = height_above_outlet + (y[-1] - y)
        return hopper_velocity(X[None, :], z[:, None], width, outlet_width, B, mean_velocity,
                               wall_layer, wall_slip)

    return analytic_scene(
        "kinematic_hopper", nx, ny, spacing, velocity,
        inlet_orientation(X, width, inlet_eigenvalues, inlet_tilt), r_g=r_g,
        name=name or f"kinematic_hopper_W0-{outlet_width:g}mm_B-{B:g}mm", window=window,
        width_mm=width, outlet_width_mm=outlet_width, B_mm=B,
        height_above_outlet_mm=height_above_outlet, spacing_mm=spacing,
        mean_velocity_mm_s=mean_velocity, inlet_eigenvalues=list(inlet_eigenvalues),
        inlet_tilt_rad=inlet_tilt, wall_layer_mm=wall_layer,
        wall_slip=None if wall_layer is None else wall_slip)
