"""Where synthetic grains live and how they move: fields on a uniform grid (velocity and its
gradient, the roots of a second-moment field) and the flow domain the grains fill (used by
:func:`orientflow.imaging.synthetic.synthesize`)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from orientflow.errors import ConfigError
from orientflow.imaging.grains import acg_roots
from orientflow.scenes.scene import Scene

VelocityFunction = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]
OrientationFunction = Callable[[np.ndarray, np.ndarray], np.ndarray]


# ---------------------------------------------------------------------------------------------
# Fields on a uniform grid


@dataclass
class _Grid:
    """Channels ``(ny, nx, k)`` on a uniform grid, interpolated bilinearly (clamped)."""

    x0: float
    y0: float
    dx: float
    dy: float
    values: np.ndarray

    @property
    def extent(self) -> tuple[float, float, float, float]:
        ny, nx = self.values.shape[:2]
        return (self.x0, self.x0 + (nx - 1) * self.dx, self.y0, self.y0 + (ny - 1) * self.dy)

    def __call__(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        ny, nx = self.values.shape[:2]
        fx = np.clip((x - self.x0) / self.dx, 0.0, nx - 1.0)
        fy = np.clip((y - self.y0) / self.dy, 0.0, ny - 1.0)
        i = np.minimum(fx.astype(np.intp), nx - 2)
        j = np.minimum(fy.astype(np.intp), ny - 2)
        wx = (fx - i)[:, None]
        wy = (fy - j)[:, None]
        v = self.values
        return ((1.0 - wy) * ((1.0 - wx) * v[j, i] + wx * v[j, i + 1])
                + wy * ((1.0 - wx) * v[j + 1, i] + wx * v[j + 1, i + 1]))


def _velocity_grid(velocity: Scene | VelocityFunction,
                   domain_mm: tuple[float, float, float, float] | None,
                   spacing_mm: float) -> tuple[_Grid, str, dict[str, Any]]:
    """u, v, L11, L12, L21, L22 (and for an axisymmetric scene the hoop rate u/r: x is then
    the radius) on a grid, a name and the field's provenance."""
    if isinstance(velocity, Scene):
        axisymmetric = velocity.geometry == "axisymmetric"
        if axisymmetric and abs(velocity.x[0]) > 1e-9 * velocity.dx:
            raise ConfigError(f"velocity: axisymmetric scene {velocity.name!r} must start on the "
                              f"axis (x[0] = 0), but starts at r = {velocity.x[0]:.4g} mm")
        if velocity.grad_exact is not None:
            L = velocity.grad_exact
        else:
            L = np.zeros((*velocity.u.shape, 3, 3))
            for a, component in enumerate((velocity.u, velocity.v)):
                L[..., a, 1], L[..., a, 0] = np.gradient(component, velocity.y, velocity.x)
            if axisymmetric:  # the hoop rate u/r, du/dr on the axis
                radius = np.where(velocity.x > 0, velocity.x, 1.0)
                L[..., 2, 2] = np.where(velocity.x > 0, velocity.u / radius, L[..., 0, 0])
        channels = [velocity.u, velocity.v, L[..., 0, 0], L[..., 0, 1], L[..., 1, 0],
                    L[..., 1, 1]] + ([L[..., 2, 2]] if axisymmetric else [])
        grid = _Grid(float(velocity.x[0]), float(velocity.y[0]), velocity.dx, velocity.dy,
                     np.stack(channels, axis=-1))
        return grid, velocity.name, dict(velocity.provenance)
    if not callable(velocity):
        raise ConfigError("velocity must be an orientflow Scene or a function (x_mm, y_mm) -> "
                          f"(u, v, L), got {type(velocity).__name__}")
    if domain_mm is None:
        raise ConfigError("domain_mm (x_min, x_max, y_min, y_max) is required when velocity "
                          "is a function")
    x_min, x_max, y_min, y_max = (float(value) for value in domain_mm)
    nx = max(3, int(math.ceil((x_max - x_min) / spacing_mm)) + 1)
    ny = max(3, int(math.ceil((y_max - y_min) / spacing_mm)) + 1)
    X, Y = np.meshgrid(np.linspace(x_min, x_max, nx), np.linspace(y_min, y_max, ny))
    u, v, L = velocity(X, Y)
    L = np.asarray(L, float)[..., :2, :2]
    values = np.concatenate([np.broadcast_to(u, X.shape)[..., None],
                             np.broadcast_to(v, X.shape)[..., None],
                             np.broadcast_to(L, (*X.shape, 2, 2)).reshape(ny, nx, 4)], axis=-1)
    if not np.all(np.isfinite(values)):
        raise ConfigError(f"velocity function {getattr(velocity, '__name__', '')!r} returned "
                          f"{np.count_nonzero(~np.isfinite(values))} non-finite values of u, v "
                          f"or L over domain_mm {tuple(domain_mm)}")
    grid = _Grid(x_min, y_min, (x_max - x_min) / (nx - 1), (y_max - y_min) / (ny - 1), values)
    return grid, getattr(velocity, "__name__", "function"), {}


def _orientation_grid(orientation: np.ndarray | OrientationFunction, velocity_grid: _Grid,
                      spacing_mm: float) -> _Grid:
    """The ACG roots (9 channels) of a constant, gridded or functional A field."""
    x0, x1, y0, y1 = velocity_grid.extent
    if callable(orientation):
        nx = max(3, int(math.ceil((x1 - x0) / spacing_mm)) + 1)
        ny = max(3, int(math.ceil((y1 - y0) / spacing_mm)) + 1)
        X, Y = np.meshgrid(np.linspace(x0, x1, nx), np.linspace(y0, y1, ny))
        A = np.asarray(orientation(X, Y), float)
        if A.shape != (ny, nx, 3, 3):
            raise ConfigError(f"orientation(x_mm, y_mm) must return (..., 3, 3) tensors of the "
                              f"points' shape {X.shape}, got shape {A.shape}")
        return _Grid(x0, y0, (x1 - x0) / (nx - 1), (y1 - y0) / (ny - 1),
                     acg_roots(A).reshape(ny, nx, 9))
    A = np.asarray(orientation, float)
    shape = velocity_grid.values.shape[:2]
    if A.shape == (3, 3):
        A = np.broadcast_to(A, (*shape, 3, 3))
    if A.shape != (*shape, 3, 3):
        raise ConfigError(f"orientation must be 'jeffery', a (3, 3) tensor, a field of shape "
                          f"{(*shape, 3, 3)} on the velocity grid or a function, got shape "
                          f"{A.shape}")
    return _Grid(velocity_grid.x0, velocity_grid.y0, velocity_grid.dx, velocity_grid.dy,
                 acg_roots(A).reshape(*shape, 9))


class _Flow:
    """Where the grains live and how they move: a planar domain ``x_range x [y_enter,
    y_exit]``, or (``axisymmetric``) a cylinder of radius ``x_range[1]`` about the vertical
    axis ``x = z = 0`` with the beam along z.  Positions are ``(x, y, z)`` in mm (z is
    unused in planar flow); the grid's x is then the radius ``sqrt(x^2 + z^2)``.
    """

    def __init__(self, grid: _Grid, y_enter: float, axisymmetric: bool) -> None:
        # Imported on use: importing _splat loads numba (about 0.6 s of CPU).
        from orientflow.imaging import _splat

        self._splat = _splat
        self.grid, self.y_enter, self.axisymmetric = grid, y_enter, axisymmetric
        x0, x1, _, self.y_exit = grid.extent
        self.x_range = (-x1, x1) if axisymmetric else (x0, x1)
        self.values = np.ascontiguousarray(grid.values)
        self.geometry = np.array([grid.x0, grid.y0, grid.dx, grid.dy])
        # The inflow through the entry row per unit of x (planar) or of r (times r: a ring).
        self.entry_x = np.linspace(x0, x1, 4 * grid.values.shape[1] + 1)
        inflow = np.clip(grid(self.entry_x, np.full_like(self.entry_x, y_enter))[:, 1], 0.0,
                         None) * (self.entry_x if axisymmetric else 1.0)
        if not np.any(inflow > 0):
            raise ConfigError(f"the velocity field has no downward flow at the entry row y = "
                              f"{y_enter:.4g} mm, so no grain can enter")
        cdf = np.concatenate([[0.0], np.cumsum(0.5 * (inflow[1:] + inflow[:-1]))])
        self.entry_cdf = cdf / cdf[-1]
        weight = self.entry_x if axisymmetric else np.ones_like(self.entry_x)
        self.inflow_speed = float(np.sum(inflow) / np.sum(weight))

    @property
    def area_mm2(self) -> float:
        """The domain's horizontal cross-section (mm^2, axisymmetric) or width (mm)."""
        half = self.x_range[1]
        return float(np.pi * half**2) if self.axisymmetric else self.x_range[1] - self.x_range[0]

    def radial(self, x: np.ndarray, z: np.ndarray) -> np.ndarray:
        """The grid's x of positions: x, or the radius in a cylinder."""
        return np.hypot(x, z) if self.axisymmetric else x

    def local_frames(self, x: np.ndarray, z: np.ndarray) -> np.ndarray | None:
        """``(n, 3, 3)`` columns ``e_r, e_y, e_theta`` in (x, y, z) in a cylinder, else None:
        tensors on the grid are in the (r, y, theta) frame there."""
        if not self.axisymmetric:
            return None
        r = np.hypot(x, z)
        c = np.where(r > 0, x / np.where(r > 0, r, 1.0), 1.0)
        s = np.where(r > 0, z / np.where(r > 0, r, 1.0), 0.0)
        frames = np.zeros((x.size, 3, 3))
        frames[:, 0, 0], frames[:, 2, 0] = c, s
        frames[:, 1, 1] = 1.0
        frames[:, 0, 2], frames[:, 2, 2] = -s, c
        return frames

    def place(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
        """Uniform positions in the domain (the steady density of an incompressible flow)."""
        y = rng.uniform(self.y_enter, self.y_exit, n)
        if not self.axisymmetric:
            return rng.uniform(*self.x_range, n), y, np.zeros(n)
        r = self.x_range[1] * np.sqrt(rng.uniform(0.0, 1.0, n))
        angle = rng.uniform(0.0, 2.0 * np.pi, n)
        return r * np.cos(angle), y, r * np.sin(angle)

    def enter(self, out: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray,
              rng: np.random.Generator) -> None:
        """Put grains ``out`` back on the entry row, drawn in proportion to the inflow."""
        r = np.interp(rng.uniform(0.0, 1.0, out.size), self.entry_cdf, self.entry_x)
        if self.axisymmetric:
            angle = rng.uniform(0.0, 2.0 * np.pi, out.size)
            x[out], z[out] = r * np.cos(angle), r * np.sin(angle)
        else:
            x[out] = r
        y[out] = self.y_enter

    def step(self, x: np.ndarray, y: np.ndarray, z: np.ndarray, axes: np.ndarray,
             durations: np.ndarray, max_strain: float, turn: bool, lam: float, psi: float,
             seed: int, exited: np.ndarray, tally: np.ndarray) -> int:
        """Move every grain for its duration (compiled, :func:`~orientflow.imaging._splat.
        advance_grains`); returns how many left the bottom."""
        bounds = np.array([*self.x_range, self.y_enter, self.y_exit])
        return self._splat.advance_grains(x, y, z, axes, self.values, self.geometry, bounds,
                                          self.axisymmetric, durations, max_strain,
                                          min(self.grid.dx, self.grid.dy), turn, lam, psi,
                                          seed, exited, tally)

    def mid_plane_velocity(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """u, v in the plane z = 0 (in a cylinder: the meridional plane, u = u_r sign(x))."""
        values = self.grid(np.abs(x) if self.axisymmetric else x, y)
        u = values[:, 0] * (np.sign(x) if self.axisymmetric else 1.0)
        return u, values[:, 1]
