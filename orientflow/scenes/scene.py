"""The input of a solve: grid, velocity, grain, inlet orientation, and optional extras."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from orientflow.kinematics import Kinematics

# The thesis's analysis window: rows 5..110 and columns 25..55, 1-based inclusive (MATLAB),
# stored 0-based half-open as (row_start, row_stop, col_start, col_stop).
THESIS_WINDOW = (4, 110, 24, 55)


class SceneError(ValueError):
    """A scene's data is malformed; the message names the input and what is wrong."""


def _uniform_spacing(coords: np.ndarray, name: str, where: str) -> float:
    if coords.ndim != 1 or coords.size < 3:
        raise SceneError(f"{where}{name} must be a 1-D array of at least 3 node coordinates, "
                         f"got shape {coords.shape}")
    steps = np.diff(coords)
    if not np.all(np.isfinite(coords)) or np.any(steps <= 0):
        raise SceneError(f"{where}{name} must be finite and strictly increasing")
    spacing = float(steps.mean())
    if np.abs(steps - spacing).max() > 1e-6 * spacing:
        raise SceneError(f"{where}{name} must be uniformly spaced (steps range "
                         f"{steps.min():.6g} to {steps.max():.6g} mm)")
    return spacing


@dataclass(eq=False)
class Scene:
    """Everything one solve needs, and what one score compares against.

    Required (keyword construction):
        x: node x coordinates, shape ``(nx,)``, mm, uniformly spaced, increasing to the right.
        y: node y coordinates, shape ``(ny,)``, mm, uniformly spaced, increasing downward;
            row 0 is the inlet row.
        u, v: velocity components, shape ``(ny, nx)``, mm/s; v > 0 is downward flow.
        r_g: grain shape ratio ``(l - d)/(l + d)`` in (-1, 1); prolate > 0, oblate < 0.
        A_inlet: orientation tensors of the inlet row, shape ``(nx, 3, 3)``.
        name: identifier used in run directories and tables.

    Optional:
        grad_exact: exact velocity gradient ``(ny, nx, 3, 3)`` in 1/s, for testing.
        measurement: measured 2D traceless tensors Q ``(ny, nx, 2, 2)`` in the experiment's
            convention (science.md section 4); without it a run solves and does not score.
        window: analysis window ``(row_start, row_stop, col_start, col_stop)``, 0-based,
            half-open; None means the whole grid.
        grain: metadata, e.g. ``{"material": "jasmine rice", "minor_mm": 1.5, ...}``.
        provenance: where the scene came from (generator, truth law, noise, seed, ...).
    """

    x: np.ndarray
    y: np.ndarray
    u: np.ndarray
    v: np.ndarray
    r_g: float
    A_inlet: np.ndarray
    name: str = "scene"
    grad_exact: np.ndarray | None = None
    measurement: np.ndarray | None = None
    window: tuple[int, int, int, int] | None = None
    grain: dict[str, Any] = field(default_factory=dict)
    provenance: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        where = f"scene {self.name!r}: "
        self.x = np.asarray(self.x, dtype=float)
        self.y = np.asarray(self.y, dtype=float)
        self.dx = _uniform_spacing(self.x, "x", where)
        self.dy = _uniform_spacing(self.y, "y", where)
        shape = (self.y.size, self.x.size)
        self.u = self._array("u", self.u, shape)
        self.v = self._array("v", self.v, shape)
        self.A_inlet = self._array("A_inlet", self.A_inlet, (self.x.size, 3, 3))
        if self.grad_exact is not None:
            self.grad_exact = self._array("grad_exact", self.grad_exact, (*shape, 3, 3))
        if self.measurement is not None:
            self.measurement = self._array("measurement", self.measurement, (*shape, 2, 2))
        if not (isinstance(self.r_g, (int, float, np.floating)) and -1.0 < float(self.r_g) < 1.0):
            raise SceneError(f"{where}r_g must be a number in (-1, 1), got {self.r_g!r}")
        self.r_g = float(self.r_g)
        if self.window is not None:
            r0, r1, c0, c1 = (int(k) for k in self.window)
            if not (0 <= r0 < r1 <= shape[0] and 0 <= c0 < c1 <= shape[1]):
                raise SceneError(f"{where}window {self.window} (rows r0:r1, columns c0:c1, "
                                 f"0-based half-open) lies outside the "
                                 f"{shape[0]} x {shape[1]} grid")
            self.window = (r0, r1, c0, c1)
        self._kinematics: dict[bool, Kinematics] = {}

    def _array(self, name: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
        array = np.asarray(value, dtype=float)
        if array.shape != shape:
            raise SceneError(f"scene {self.name!r}: {name} must have shape {shape}, "
                             f"got {array.shape}")
        if not np.all(np.isfinite(array)):
            count = np.count_nonzero(~np.isfinite(array))
            raise SceneError(f"scene {self.name!r}: {name} has {count} non-finite values")
        return array

    @property
    def shape(self) -> tuple[int, int]:
        """``(ny, nx)``."""
        return self.v.shape

    def kinematics(self, exact: bool = False) -> Kinematics:
        """Velocity gradients, computed once per scene and cached.

        ``exact=True`` uses ``grad_exact`` instead of finite differences of ``(u, v)``.
        """
        if exact not in self._kinematics:
            if exact:
                if self.grad_exact is None:
                    raise SceneError(f"scene {self.name!r} has no exact velocity gradient")
                self._kinematics[exact] = Kinematics(self.grad_exact)
            else:
                self._kinematics[exact] = Kinematics.from_velocity(self.u, self.v, self.dx, self.dy)
        return self._kinematics[exact]

    def window_mask(self) -> np.ndarray:
        """Boolean ``(ny, nx)`` mask of the analysis window (all True without a window)."""
        mask = np.zeros(self.shape, dtype=bool)
        r0, r1, c0, c1 = self.window or (0, self.shape[0], 0, self.shape[1])
        mask[r0:r1, c0:c1] = True
        return mask
