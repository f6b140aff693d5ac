"""Rendering synthetic radiographs: grains' shadows through the depth by Beer-Lambert, summed
by a compiled splat, Poisson counts; and static patches of grains with a given second moment
(what a calibration of the spectral |Q| needs)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from orientflow.errors import ConfigError
from orientflow.imaging.grains import _unit, acg_roots, grain_semi_axes, shadow_ellipses

# A free choice, not a measured property of rice: a 1.5 mm grain then absorbs about 7 % of
# the beam, a layer of ~10 mm of grains about 40 %.
DEFAULT_ATTENUATION_PER_MM = 0.05
DEFAULT_INCIDENT_COUNTS = 2000.0
DEFAULT_SUPERSAMPLE = 2
DEFAULT_CELL_PX = 32
# Each grain's step is short enough that |L| dt <= this (Frobenius norm of the gradient
# where it is) and that it moves at most one grid spacing: the midpoint rule's error per
# step is then ~(|L| dt)^3 / 6 ~ 2e-4 of the displacement.
MAX_STEP_STRAIN = 0.1
# The warm-up before the first frame only has to bring grains to a plausible state, so it
# takes longer steps.
WARMUP_STEP_STRAIN = 0.5


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0):
        raise ConfigError(f"{name} must be a positive number, got {value!r}")
    return value


def _open_beam(incident_counts: float | np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    beam = np.asarray(incident_counts, float)
    if beam.ndim == 0:
        beam = np.full(shape, _positive("incident_counts", float(beam)))
    if beam.shape != shape or not np.all(np.isfinite(beam)) or np.any(beam <= 0):
        raise ConfigError(f"incident_counts must be a positive number or a positive "
                          f"{shape} array, got shape {beam.shape}")
    return beam


class _Clock:
    """CPU seconds (``time.process_time``) per phase, added into ``totals`` if given."""

    def __init__(self, totals: dict[str, float] | None) -> None:
        self.totals = totals
        self.last = time.process_time()

    def lap(self, phase: str) -> None:
        now = time.process_time()
        if self.totals is not None:
            self.totals[phase] = self.totals.get(phase, 0.0) + now - self.last
        self.last = now


@dataclass
class _Renderer:
    """Turns grain centres (pixels) and axes into expected counts and Poisson frames."""

    shape: tuple[int, int]
    pixel_size_mm: float
    a_mm: float
    b_mm: float
    attenuation_per_mm: float
    open_beam: np.ndarray
    supersample: int

    def __post_init__(self) -> None:
        # Imported on use: importing _splat loads numba (about 0.6 s of CPU).
        from orientflow.imaging import _splat

        self._splat = _splat
        rows, cols = self.shape
        s = self.supersample
        self._fine = np.zeros((rows * s, cols * s))
        self._transmitted = np.empty(self.shape)

    def attenuation(self, col: np.ndarray, row: np.ndarray, axes: np.ndarray) -> np.ndarray:
        """The summed ``mu t`` on the fine (sub-pixel) grid, ``(rows * s, cols * s)``."""
        s = self.supersample
        fine_pixel = self.pixel_size_mm / s
        S, t_max = shadow_ellipses(axes, self.a_mm / fine_pixel, self.b_mm / fine_pixel)
        det = S[:, 0, 0] * S[:, 1, 1] - S[:, 0, 1] ** 2
        # Sub-pixel k of pixel c is centred at c - 1/2 + (k + 1/2)/s pixels.
        self._fine[:] = 0.0
        self._splat.splat_shadows(
            self._fine, (col + 0.5) * s - 0.5, (row + 0.5) * s - 0.5, S[:, 1, 1] / det,
            -S[:, 0, 1] / det, S[:, 0, 0] / det, np.sqrt(S[:, 1, 1]),
            self.attenuation_per_mm * fine_pixel * t_max)
        return self._fine

    def expected(self, col: np.ndarray, row: np.ndarray, axes: np.ndarray) -> np.ndarray:
        """Expected counts ``(rows, cols)``."""
        self._splat.transmit(self.attenuation(col, row, axes), self.supersample,
                             self._transmitted)
        return self.open_beam * self._transmitted

    def frame(self, col: np.ndarray, row: np.ndarray, axes: np.ndarray,
              rng: np.random.Generator, clock: _Clock | None = None) -> np.ndarray:
        """Poisson counts ``(rows, cols)`` float32; ``clock`` times the splat, the
        transmission and the counts."""
        clock = clock or _Clock(None)
        attenuation = self.attenuation(col, row, axes)
        clock.lap("splat")
        self._splat.transmit(attenuation, self.supersample, self._transmitted)
        expected = self.open_beam * self._transmitted
        clock.lap("transmit")
        counts = rng.poisson(expected).astype(np.float32)
        clock.lap("counts")
        return counts


def _check_shape(shape: tuple[int, int]) -> tuple[int, int]:
    if len(shape) != 2 or min(int(n) for n in shape) < 8:
        raise ConfigError(f"shape must be (rows, cols) of at least 8 pixels each, got {shape}")
    return int(shape[0]), int(shape[1])


def _check_supersample(supersample: int) -> int:
    if int(supersample) != supersample or not 1 <= supersample <= 8:
        raise ConfigError(f"supersample must be an integer from 1 to 8, got {supersample!r}")
    return int(supersample)


def render_frames(
    col: np.ndarray, row: np.ndarray, axes: np.ndarray, *, grain: str,
    shape: tuple[int, int], pixel_size_mm: float, seed: int, n_frames: int = 1,
    incident_counts: float | np.ndarray = DEFAULT_INCIDENT_COUNTS,
    attenuation_per_mm: float = DEFAULT_ATTENUATION_PER_MM,
    supersample: int = DEFAULT_SUPERSAMPLE,
) -> tuple[np.ndarray, np.ndarray]:
    """Radiographs of grains at given places: the expected counts and Poisson frames of them.

    Args:
        col, row: ``(n,)`` grain centres in pixels (pixel ``(r, c)`` is centred at ``(c, r)``).
        axes: ``(n, 3)`` unit symmetry axes (index 2 along the beam).
        grain, shape, pixel_size_mm, incident_counts, attenuation_per_mm, supersample: as
            :func:`static_patch_frames`.
        seed: seed of the counts.
        n_frames: independent Poisson frames of the same expected counts.

    Returns:
        ``(frames, expected)``: ``(n_frames, rows, cols)`` float32 counts and the
        ``(rows, cols)`` expected counts ``incident_counts * mean(exp(-sum mu t))``.
    """
    shape = _check_shape(shape)
    pixel = _positive("pixel_size_mm", pixel_size_mm)
    a, b = grain_semi_axes(grain)
    renderer = _Renderer(shape, pixel, a, b, _positive("attenuation_per_mm", attenuation_per_mm),
                         _open_beam(incident_counts, shape), _check_supersample(supersample))
    axes = _unit(np.asarray(axes, float).reshape(-1, 3))
    expected = renderer.expected(np.asarray(col, float).ravel(), np.asarray(row, float).ravel(),
                                 axes).copy()
    rng = np.random.default_rng(seed)
    frames = rng.poisson(expected, size=(int(n_frames), *shape)).astype(np.float32)
    return frames, expected


def static_patch_frames(
    A: np.ndarray, *, grain: str, n_grains: int, shape: tuple[int, int],
    pixel_size_mm: float, depth_mm: float, seed: int, n_frames: int = 1,
    incident_counts: float | np.ndarray = DEFAULT_INCIDENT_COUNTS,
    attenuation_per_mm: float = DEFAULT_ATTENUATION_PER_MM,
    supersample: int = DEFAULT_SUPERSAMPLE,
) -> tuple[np.ndarray, np.ndarray]:
    """Radiographs of grains at random positions with axes of second moment ``A``.

    For calibrating an orientation measurement against the true order: every frame is an
    independent draw of ``n_grains`` grain centres, uniform over the image and a margin of
    one grain half-length around it (so the edges are covered like the middle), with axes
    drawn from the angular central Gaussian of second moment ``A`` (:func:`acg_roots`).
    Grains may overlap.

    Args:
        A: ``(3, 3)`` second moment of the symmetry axes (index 2 along the beam).
        grain: orientflow grain name.
        n_grains: grains per frame (counted over the image and its margin).
        shape: ``(rows, cols)``.
        pixel_size_mm: mm per pixel.
        depth_mm: the cell's depth along the beam (recorded for the caller; a parallel beam
            sees only the number of grains per area).
        seed: seed of the generator (positions, axes and counts).
        n_frames: number of independent frames.
        incident_counts: expected counts without grains, a number or a ``(rows, cols)`` array.
        attenuation_per_mm: the grains' attenuation coefficient mu, 1/mm.
        supersample: sub-pixels per pixel side over which intensity is averaged.

    Returns:
        ``(frames, open_beam)``: ``(n_frames, rows, cols)`` float32 counts and the
        ``(rows, cols)`` expected counts without grains.
    """
    shape = _check_shape(shape)
    pixel = _positive("pixel_size_mm", pixel_size_mm)
    _positive("depth_mm", depth_mm)
    a, b = grain_semi_axes(grain)
    rng = np.random.default_rng(seed)
    renderer = _Renderer(shape, pixel, a, b, _positive("attenuation_per_mm", attenuation_per_mm),
                         _open_beam(incident_counts, shape), _check_supersample(supersample))
    root = acg_roots(A)
    margin = max(a, b) / pixel
    frames = np.empty((int(n_frames), *shape), np.float32)
    for k in range(int(n_frames)):
        col = rng.uniform(-0.5 - margin, shape[1] - 0.5 + margin, int(n_grains))
        row = rng.uniform(-0.5 - margin, shape[0] - 0.5 + margin, int(n_grains))
        axes = _unit(rng.standard_normal((int(n_grains), 3)) @ root)
        frames[k] = renderer.frame(col, row, axes, rng)
    return frames, renderer.open_beam
