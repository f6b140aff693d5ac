"""Synthetic radiograph sequences with known truth.

A sequence is what a dynamic X-ray radiography of a flowing hopper would record, made from
grains whose positions and axes are known exactly:

* **Grains** are ellipsoids of one of orientflow's grain types (``"rice"``: jasmine rice,
  prolate, 6.7 mm along its symmetry axis and 1.5 mm across; ``"lentil"``: red lentils,
  oblate, 1.6 mm along the symmetry axis (the thickness) and 4.5 mm across; ``"beads_3mm"``).
  They are placed uniformly (in area) and independently, so **grains may overlap**: a
  radiograph integrates through the depth, and overlaps only add attenuation.  There is no
  contact mechanics; what matters for the images is the number of grains per area and their
  axes.
* **Motion**: grains are advected through a known steady velocity field (an analytic hopper
  scene, interpolated bilinearly from its grid, or any ``(u, v, L)`` function of position) by
  the midpoint rule, with substeps short enough that the velocity changes by less than
  ``MAX_STEP_STRAIN`` per substep.  Grains leaving through the bottom re-enter at the top, at
  a position drawn in proportion to the inflow there, so the count is constant and the
  number density stays uniform (the fields are incompressible).
* **Axes** either turn by Jeffery's equation for the grain's shape,
  ``dp/dt = W p + lam (D p - (p.D p) p)`` (solved exactly for the velocity gradient frozen
  at the substep's midpoint: ``p <- exp((W + lam D) dt) p / |...|``), optionally with
  isotropic rotary diffusion ``D_r = psi |D'| / 6``, or are drawn from a given second moment
  ``A`` (constant or a field): each grain keeps one standard normal vector ``z`` for its life
  and its axis is ``C z / |C z|`` with ``C`` the root of the angular central Gaussian whose
  second moment is ``A`` at the grain's position (:func:`acg_roots`), so the pattern moves
  with the grains between frames (image velocimetry sees it) while its statistics follow A.
* **Projection**: a parallel beam along z (the hopper's depth).  An ellipsoid with axes
  ``R diag(a, b, b)`` (``a`` the semi-axis along the symmetry axis p) is
  ``{r : r^T Sigma^-1 r <= 1}``, ``Sigma = R diag(a^2, b^2, b^2) R^T = b^2 I + (a^2 - b^2) p p^T``.
  Along the ray through the in-plane offset d from its centre, the chord is the interval of
  z where ``(d, z)^T M (d, z) <= 1`` (``M = Sigma^-1``), a quadratic in z; its length is
  ``t(d) = (2 / sqrt(M33)) sqrt(1 - d^T S^-1 d)``, where the Schur complement of ``M33`` in
  M is the inverse of ``S``, the top-left 2x2 block of Sigma.  So the shadow is the ellipse
  ``d^T S^-1 d <= 1`` and ``2 / sqrt(M33) = 2 a b^2 / sqrt(det S)`` (``1/M33 = det Sigma /
  det S``) is the thickness at its centre (:func:`projected_thickness`; the tests check it
  against a ray march).  The attenuation ``mu t`` of all grains is summed per (sub)pixel by a
  compiled splat (:mod:`orientflow.imaging._splat`), the detector pixel averages the
  transmitted intensity ``exp(-sum)`` over ``supersample x supersample`` sub-pixels, and the
  counts are Poisson with mean ``incident_counts`` times that (seeded).
* **Truth**, on cells of ``cell_px x cell_px`` pixels: the velocity at the cell centres, the
  second moment ``A = <p p^T>`` of the axes of the grains whose centres lie in the cell, over
  all frames, and how many grain-frames it averages.

Conventions (those of :mod:`orientflow.imaging`): rows point down (gravity, +y), column 0
is the left edge; pixel ``(r, c)`` is centred at ``x = c * pixel_size_mm``,
``y = r * pixel_size_mm`` in image coordinates; frames are float32 photon counts
``(frames, rows, cols)``.  Not modelled: beam divergence and blur, detector noise other than
photon counting, motion blur within an exposure, the hopper's walls (the open beam is flat).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy import special

from orientflow.errors import ConfigError
from orientflow.scenes.generate import GRAINS
from orientflow.scenes.scene import Scene
from orientflow.version import __version__

GENERATOR_VERSION = 1
# A free choice, not a measured property of rice: a 1.5 mm grain then absorbs about 7 % of
# the beam, a layer of ~10 mm of grains about 40 %.
DEFAULT_ATTENUATION_PER_MM = 0.05
DEFAULT_INCIDENT_COUNTS = 2000.0
DEFAULT_SUPERSAMPLE = 2
DEFAULT_CELL_PX = 32
# A substep is short enough that |L| dt <= this (Frobenius norm of the in-plane gradient):
# the midpoint rule's error per substep is then ~(|L| dt)^3 / 6 ~ 2e-5 of the displacement.
MAX_STEP_STRAIN = 0.1
# The warm-up before the first frame only has to bring grains to a plausible state, so it
# takes longer steps.
WARMUP_STEP_STRAIN = 0.5

VelocityFunction = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]
OrientationFunction = Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class RadiographTruth:
    """What a sequence was made from, on cells of ``cell_px x cell_px`` pixels.

    Attributes:
        x_mm: ``(nx,)`` cell centres, mm from the image's column 0.
        y_mm: ``(ny,)`` cell centres, mm from the image's row 0, downward.
        u_mm_s, v_mm_s: ``(ny, nx)`` the velocity field at the cell centres, mm/s (v > 0
            downward).
        A: ``(ny, nx, 3, 3)`` second moment ``<p p^T>`` of the unit symmetry axes of the grains
            whose centres lie in the cell, over all frames (index 2 is the beam direction);
            NaN where no grain was there.  Its 2D form is ``A[:2, :2] + A[2, 2] / 2 I``
            (:func:`orientflow.projections.project_2d`).
        grains_per_cell: ``(ny, nx)`` how many grain-frames each A averages.
        cell_px: cell size, pixels.
    """

    x_mm: np.ndarray
    y_mm: np.ndarray
    u_mm_s: np.ndarray
    v_mm_s: np.ndarray
    A: np.ndarray
    grains_per_cell: np.ndarray
    cell_px: int


@dataclass(frozen=True)
class RadiographSequence:
    """A synthetic radiograph stack and its truth.

    Attributes:
        frames: ``(frames, rows, cols)`` float32 photon counts.
        open_beam: ``(rows, cols)`` expected counts without grains (the flat field).
        pixel_size_mm, fps_hz, depth_mm: pixel size (mm), frame rate (1/s), the hopper's
            depth along the beam (mm).
        grain: orientflow's grain name (``"rice"``, ``"lentil"``, ``"beads_3mm"``).
        truth: :class:`RadiographTruth`.
        provenance: how it was made (generator version, seed, velocity field, options).
    """

    frames: np.ndarray
    open_beam: np.ndarray
    pixel_size_mm: float
    fps_hz: float
    depth_mm: float
    grain: str
    truth: RadiographTruth
    provenance: dict[str, Any] = field(default_factory=dict)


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
    ``exp(M t) p0 / |exp(M t) p0|``; in planar flow M acts on (x, y) only, and the 2x2
    exponential is closed-form (:func:`orientflow.imaging._splat.turn_axis`, the kernel the
    sequences use).

    Args:
        axes: ``(n, 3)`` unit axes.
        gradient: ``(n, 2, 2)`` in-plane ``L[a, b] = d v_a / d x_b``, 1/s.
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
    from orientflow.imaging import _splat

    turned = np.array(axes, dtype=float, order="C")
    kicks = _kicks(turned.shape[0], rotary_diffusion_psi, rng)
    _splat.turn_axes(turned, np.ascontiguousarray(np.reshape(gradient, (-1, 4)), float),
                     float(lam), float(dt), float(rotary_diffusion_psi), kicks)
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
    """u, v, L11, L12, L21, L22 on a grid, a name and the field's provenance."""
    if isinstance(velocity, Scene):
        if velocity.geometry != "planar":
            raise ConfigError(f"velocity: scene {velocity.name!r} is {velocity.geometry}; the "
                              "synthetic radiographs support planar scenes only")
        if velocity.grad_exact is not None:
            L = velocity.grad_exact[..., :2, :2]
        else:
            L = np.empty((*velocity.u.shape, 2, 2))
            for a, component in enumerate((velocity.u, velocity.v)):
                L[..., a, 1], L[..., a, 0] = np.gradient(component, velocity.y, velocity.x)
        values = np.concatenate([velocity.u[..., None], velocity.v[..., None],
                                 L.reshape(*L.shape[:2], 4)], axis=-1)
        grid = _Grid(float(velocity.x[0]), float(velocity.y[0]), velocity.dx, velocity.dy,
                     values)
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


# ---------------------------------------------------------------------------------------------
# Rendering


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


# ---------------------------------------------------------------------------------------------
# Sequences


@dataclass
class _Flow:
    """The grains' domain and the steps that move them."""

    grid: _Grid
    x_range: tuple[float, float]
    y_enter: float
    y_exit: float
    entry_x: np.ndarray  # (k,) points of the entry row
    entry_cdf: np.ndarray  # (k,) cumulative inflow there, 0 .. 1

    def velocity(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return self.grid(x, y)

    def entry_positions(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """x of ``n`` grains entering, drawn in proportion to the inflow ``v(x, y_enter)``."""
        return np.interp(rng.uniform(0.0, 1.0, n), self.entry_cdf, self.entry_x)


def _make_flow(grid: _Grid, y_enter: float) -> _Flow:
    x0, x1, _, y1 = grid.extent
    entry_x = np.linspace(x0, x1, 4 * grid.values.shape[1] + 1)
    inflow = np.clip(grid(entry_x, np.full_like(entry_x, y_enter))[:, 1], 0.0, None)
    if not np.any(inflow > 0):
        raise ConfigError(f"the velocity field has no downward flow at the entry row y = "
                          f"{y_enter:.4g} mm, so no grain can enter")
    cdf = np.concatenate([[0.0], np.cumsum(0.5 * (inflow[1:] + inflow[:-1]))])
    return _Flow(grid, (x0, x1), y_enter, y1, entry_x, cdf / cdf[-1])


def synthesize(
    velocity: Scene | VelocityFunction, *, grain: str, n_grains: int, n_frames: int,
    shape: tuple[int, int], pixel_size_mm: float, fps_hz: float, depth_mm: float, seed: int,
    orientation: str | np.ndarray | OrientationFunction = "jeffery",
    cell_px: int = DEFAULT_CELL_PX,
    incident_counts: float | np.ndarray = DEFAULT_INCIDENT_COUNTS,
    attenuation_per_mm: float = DEFAULT_ATTENUATION_PER_MM,
    supersample: int = DEFAULT_SUPERSAMPLE,
    origin_mm: tuple[float, float] | None = None,
    domain_mm: tuple[float, float, float, float] | None = None,
    entry_orientation: str | np.ndarray = "inlet",
    lam: float | None = None, rotary_diffusion_psi: float = 0.0,
    warmup_s: float | None = None, cpu_seconds: dict[str, float] | None = None,
) -> RadiographSequence:
    """A radiograph sequence of grains flowing through ``velocity``, with its truth.

    See the module docstring for the model.  The image is a window on the velocity field's
    domain; grains fill the domain's full width from the entry row (one grain half-length
    above the image) down to the domain's bottom, where they leave and re-enter at the entry
    row.  Before the first frame the grains flow for ``warmup_s`` seconds.

    Args:
        velocity: an orientflow planar :class:`~orientflow.scenes.scene.Scene` (u, v and its
            exact gradient, or finite differences of u, v, interpolated bilinearly), or a
            function ``(x_mm, y_mm) -> (u, v, L)`` (mm/s, ``L[..., a, b] = d v_a / d x_b``
            1/s, in-plane block at least) evaluated once on a grid of the pixel spacing over
            ``domain_mm``; x to the right, y downward, in the field's own coordinates.
        grain: orientflow grain name (``"rice"``, ``"lentil"``, ``"beads_3mm"``).
        n_grains: grains in the domain (constant).
        n_frames, shape, pixel_size_mm, fps_hz: the stack: frames, ``(rows, cols)``, mm per
            pixel, frames per second.
        depth_mm: the hopper's depth along the beam (recorded; a parallel beam sees only the
            number of grains per area).
        seed: seed of every random draw (positions, axes, re-entry, counts).
        orientation: ``"jeffery"`` (axes turned by Jeffery's equation), or the second moment
            of the axes: a ``(3, 3)`` tensor, a field ``(ny, nx, 3, 3)`` on the scene's grid,
            or a function ``(x_mm, y_mm) -> (..., 3, 3)`` in the field's coordinates.
        cell_px: truth cell size, pixels.
        incident_counts: expected counts without grains, a number or a ``(rows, cols)`` array.
        attenuation_per_mm: mu, 1/mm.
        supersample: sub-pixels per pixel side over which intensity is averaged.
        origin_mm: field coordinates (mm) of the centre of pixel (0, 0); default: the image
            centred across the domain with its bottom edge on the domain's bottom.
        domain_mm: ``(x_min, x_max, y_min, y_max)``, required for a velocity function.
        entry_orientation: with ``"jeffery"``, the second moment of entering (and initial)
            grains: ``"inlet"`` (the scene's inlet tensors ``A_inlet``, per column; isotropic
            for a function) or a ``(3, 3)`` tensor.
        lam: Jeffery's tumbling parameter; default that of the grain's ellipsoid
            (:func:`jeffery_lambda`).
        rotary_diffusion_psi: psi of an isotropic rotary diffusion ``D_r = psi |D'| / 6``
            added to Jeffery's equation (0: none).
        warmup_s: flow time before the first frame, s; default the time the inflow takes at
            its mean speed to cross the domain's height.
        cpu_seconds: if given, a dict to which the CPU seconds of each phase are added
            (``setup``, ``warmup``, ``advance``, ``splat``, ``transmit``, ``counts``,
            ``truth``), for benchmarks.

    Returns:
        :class:`RadiographSequence`.
    """
    clock = _Clock(cpu_seconds)
    shape = _check_shape(shape)
    pixel = _positive("pixel_size_mm", pixel_size_mm)
    fps = _positive("fps_hz", fps_hz)
    _positive("depth_mm", depth_mm)
    n_grains, n_frames, cell_px = int(n_grains), int(n_frames), int(cell_px)
    if n_grains < 1 or n_frames < 1 or not 1 <= cell_px <= min(shape):
        raise ConfigError(f"n_grains and n_frames must be >= 1 and cell_px within the image, got "
                          f"{n_grains}, {n_frames}, {cell_px}")
    a, b = grain_semi_axes(grain)
    r_g = (a - b) / (a + b)
    lam = jeffery_lambda(r_g) if lam is None else float(lam)
    grid, field_name, field_provenance = _velocity_grid(velocity, domain_mm, pixel)
    x0, x1, y0, y1 = grid.extent
    rows, cols = shape
    if origin_mm is None:
        origin_mm = (0.5 * (x0 + x1) - 0.5 * (cols - 1) * pixel, y1 - (rows - 0.5) * pixel)
    origin_x, origin_y = (float(value) for value in origin_mm)
    image = (origin_x - 0.5 * pixel, origin_x + (cols - 0.5) * pixel,
             origin_y - 0.5 * pixel, origin_y + (rows - 0.5) * pixel)
    tolerance = 1e-9 * max(abs(x1 - x0), abs(y1 - y0))
    if (image[0] < x0 - tolerance or image[1] > x1 + tolerance or image[2] < y0 - tolerance
            or image[3] > y1 + tolerance):
        raise ConfigError(
            f"the {rows} x {cols} image at {pixel:g} mm per pixel spans x {image[0]:.4g} to "
            f"{image[1]:.4g} mm and y {image[2]:.4g} to {image[3]:.4g} mm, outside the velocity "
            f"field's domain (x {x0:.4g} to {x1:.4g}, y {y0:.4g} to {y1:.4g} mm); choose a "
            "smaller pixel_size_mm or shape, or another origin_mm")
    flow = _make_flow(grid, max(y0, image[2] - max(a, b)))

    streams = np.random.SeedSequence(seed).spawn(4)
    rng_place, rng_axes, rng_enter, rng_counts = (np.random.default_rng(s) for s in streams)
    jeffery = isinstance(orientation, str)
    if jeffery and orientation != "jeffery":
        raise ConfigError(f"orientation must be 'jeffery', a tensor, a field or a function, "
                          f"got {orientation!r}")
    if jeffery:
        entry_roots = _entry_roots(entry_orientation, velocity, grid, flow)
        orientation_grid = None
    else:
        orientation_grid = _orientation_grid(orientation, grid, 4.0 * pixel)  # type: ignore[arg-type]

    # Initial state: uniform in the domain (the steady density of an incompressible flow).
    x = rng_place.uniform(*flow.x_range, n_grains)
    y = rng_place.uniform(flow.y_enter, flow.y_exit, n_grains)
    normals = rng_axes.standard_normal((n_grains, 3))

    def axes_from_field(x: np.ndarray, y: np.ndarray, normals: np.ndarray) -> np.ndarray:
        assert orientation_grid is not None
        roots = orientation_grid(x, y).reshape(-1, 3, 3)
        return _unit(np.einsum("nij,nj->ni", roots, normals))

    axes = (_unit(np.einsum("nij,nj->ni", entry_roots(x), normals)) if jeffery
            else axes_from_field(x, y, normals))
    _kicks(0, rotary_diffusion_psi, rng_axes)  # checks psi

    from orientflow.imaging import _splat

    values = np.ascontiguousarray(grid.values)
    grid_geometry = np.array([grid.x0, grid.y0, grid.dx, grid.dy])
    bounds = np.array([*flow.x_range, flow.y_enter, flow.y_exit])
    exited = np.zeros(n_grains, bool)

    def advance(x, y, axes, normals, dt, steps):
        entered = 0
        for _ in range(steps):
            kicks = _kicks(n_grains, rotary_diffusion_psi if jeffery else 0.0, rng_axes)
            if _splat.advance_grains(x, y, axes, values, grid_geometry, bounds, dt, jeffery,
                                     lam, float(rotary_diffusion_psi), kicks, exited):
                out = np.flatnonzero(exited)
                entered += out.size
                x[out] = flow.entry_positions(out.size, rng_enter)
                inflow = np.clip(flow.velocity(x[out], np.full(out.size, flow.y_enter))[:, 1],
                                 0.0, None)
                y[out] = flow.y_enter + rng_enter.uniform(0.0, 1.0, out.size) * inflow * dt
                normals[out] = rng_enter.standard_normal((out.size, 3))
                if jeffery:
                    axes[out] = _unit(np.einsum("nij,nj->ni", entry_roots(x[out]), normals[out]))
        if not jeffery:
            axes[:] = axes_from_field(x, y, normals)
        return x, y, axes, entered

    strain_rate = float(np.max(np.linalg.norm(grid.values[..., 2:], axis=-1)))
    inflow_speed = float(np.mean(flow.velocity(flow.entry_x, np.full_like(
        flow.entry_x, flow.y_enter))[:, 1]))
    if warmup_s is None:
        warmup_s = (flow.y_exit - flow.y_enter) / max(inflow_speed, 1e-12)
    warmup_steps = max(1, int(math.ceil(warmup_s * strain_rate / WARMUP_STEP_STRAIN)))
    clock.lap("setup")
    if warmup_s > 0:
        x, y, axes, _ = advance(x, y, axes, normals, warmup_s / warmup_steps, warmup_steps)
    clock.lap("warmup")
    frame_steps = max(1, int(math.ceil(strain_rate / fps / MAX_STEP_STRAIN)))

    renderer = _Renderer(shape, pixel, a, b, _positive("attenuation_per_mm", attenuation_per_mm),
                         _open_beam(incident_counts, shape), _check_supersample(supersample))
    ny_cells, nx_cells = rows // cell_px, cols // cell_px
    sums = np.zeros((ny_cells * nx_cells, 6))
    counts = np.zeros(ny_cells * nx_cells)
    frames = np.empty((n_frames, rows, cols), np.float32)
    re_entered = 0
    in_image = []
    for k in range(n_frames):
        if k:
            x, y, axes, entered = advance(x, y, axes, normals, 1.0 / fps / frame_steps,
                                          frame_steps)
            re_entered += entered
            clock.lap("advance")
        col, row = (x - origin_x) / pixel, (y - origin_y) / pixel
        frames[k] = renderer.frame(col, row, axes, rng_counts, clock)
        cell_col = np.floor((col + 0.5) / cell_px).astype(np.intp)
        cell_row = np.floor((row + 0.5) / cell_px).astype(np.intp)
        inside = (cell_col >= 0) & (cell_col < nx_cells) & (cell_row >= 0) & (cell_row < ny_cells)
        in_image.append(int(np.count_nonzero((col >= -0.5) & (col < cols - 0.5)
                                             & (row >= -0.5) & (row < rows - 0.5))))
        index = cell_row[inside] * nx_cells + cell_col[inside]
        p = axes[inside]
        counts += np.bincount(index, minlength=counts.size)
        for c, (i, j) in enumerate(_PAIRS):
            sums[:, c] += np.bincount(index, weights=p[:, i] * p[:, j], minlength=counts.size)

        clock.lap("truth")
    truth = _truth(sums, counts, ny_cells, nx_cells, cell_px, pixel, origin_x, origin_y, flow)
    clock.lap("truth")
    provenance = {
        "generator": "orientflow.imaging.synthetic", "generator_version": GENERATOR_VERSION,
        "orientflow_version": __version__, "seed": int(seed), "velocity": field_name,
        "velocity_provenance": _jsonable(field_provenance), "grain": grain,
        "grain_axis_mm": 2.0 * a, "grain_diameter_mm": 2.0 * b, "r_g": r_g,
        "orientation": "jeffery" if jeffery else ("field" if callable(orientation)
                                                  or np.ndim(orientation) == 4 else "constant"),
        "lam": lam if jeffery else None, "rotary_diffusion_psi": rotary_diffusion_psi,
        "entry_orientation": (entry_orientation if isinstance(entry_orientation, str)
                              else np.asarray(entry_orientation).tolist()) if jeffery else None,
        "n_grains": n_grains, "n_frames": n_frames, "shape": [rows, cols],
        "pixel_size_mm": pixel, "fps_hz": fps, "depth_mm": float(depth_mm),
        "origin_mm": [origin_x, origin_y], "domain_mm": [x0, x1, y0, y1],
        "entry_y_mm": flow.y_enter, "exit_y_mm": flow.y_exit,
        "grains_per_mm2": n_grains / ((x1 - x0) * (flow.y_exit - flow.y_enter)),
        "attenuation_per_mm": float(attenuation_per_mm),
        "incident_counts": (float(incident_counts) if np.ndim(incident_counts) == 0
                            else "array"),
        "supersample": int(supersample), "cell_px": cell_px, "substeps_per_frame": frame_steps,
        "warmup_s": float(warmup_s), "warmup_steps": warmup_steps,
        "re_entered_during_frames": re_entered, "grains_in_image": in_image,
        "overlap": "grains may overlap (a radiograph integrates through the depth)",
    }
    return RadiographSequence(frames=frames, open_beam=renderer.open_beam, pixel_size_mm=pixel,
                              fps_hz=fps, depth_mm=float(depth_mm), grain=grain, truth=truth,
                              provenance=provenance)


_PAIRS = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


def _entry_roots(entry_orientation: str | np.ndarray, velocity: Scene | VelocityFunction,
                 grid: _Grid, flow: _Flow) -> Callable[[np.ndarray], np.ndarray]:
    """ACG roots ``(n, 3, 3)`` of entering grains at their x."""
    if isinstance(entry_orientation, str):
        if entry_orientation != "inlet":
            raise ConfigError(f"entry_orientation must be 'inlet' or a (3, 3) tensor, got "
                              f"{entry_orientation!r}")
        if isinstance(velocity, Scene):
            roots = acg_roots(velocity.A_inlet).reshape(-1, 9)
            columns = velocity.x

            def at(x: np.ndarray) -> np.ndarray:
                weights = np.stack([np.interp(x, columns, roots[:, c]) for c in range(9)], -1)
                return weights.reshape(-1, 3, 3)
            return at
        entry_orientation = np.eye(3) / 3.0
    root = acg_roots(np.asarray(entry_orientation, float).reshape(3, 3))
    return lambda x: np.broadcast_to(root, (np.size(x), 3, 3))


def _truth(sums: np.ndarray, counts: np.ndarray, ny: int, nx: int, cell_px: int, pixel: float,
           origin_x: float, origin_y: float, flow: _Flow) -> RadiographTruth:
    A = np.full((ny * nx, 3, 3), np.nan)
    seen = counts > 0
    for c, (i, j) in enumerate(_PAIRS):
        A[seen, i, j] = A[seen, j, i] = sums[seen, c] / counts[seen]
    x_mm = ((np.arange(nx) + 0.5) * cell_px - 0.5) * pixel
    y_mm = ((np.arange(ny) + 0.5) * cell_px - 0.5) * pixel
    X, Y = np.meshgrid(x_mm + origin_x, y_mm + origin_y)
    values = flow.velocity(X.ravel(), Y.ravel())
    return RadiographTruth(x_mm=x_mm, y_mm=y_mm, u_mm_s=values[:, 0].reshape(ny, nx),
                           v_mm_s=values[:, 1].reshape(ny, nx), A=A.reshape(ny, nx, 3, 3),
                           grains_per_cell=counts.reshape(ny, nx).astype(np.int64),
                           cell_px=cell_px)


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


# ---------------------------------------------------------------------------------------------
# Files


def sequence_paths(path_stem: str | Path) -> tuple[Path, Path]:
    """``(frames.npy, truth.npz)`` of a saved sequence: ``STEM.npy`` and ``STEM.truth.npz``."""
    stem = Path(path_stem)
    return stem.with_name(stem.name + ".npy"), stem.with_name(stem.name + ".truth.npz")


def save(sequence: RadiographSequence, path_stem: str | Path) -> tuple[Path, Path]:
    """Write ``STEM.npy`` (the ``(frames, rows, cols)`` float32 stack ``orientflow-measure``
    reads) and ``STEM.truth.npz`` (open beam, truth, scalars, provenance as JSON).

    Returns:
        The two paths.
    """
    frames_path, truth_path = sequence_paths(path_stem)
    frames_path.parent.mkdir(parents=True, exist_ok=True)
    np.save(frames_path, sequence.frames)
    truth = sequence.truth
    np.savez_compressed(
        truth_path, open_beam=sequence.open_beam, x_mm=truth.x_mm, y_mm=truth.y_mm,
        u_mm_s=truth.u_mm_s, v_mm_s=truth.v_mm_s, A=truth.A,
        grains_per_cell=truth.grains_per_cell, cell_px=truth.cell_px,
        pixel_size_mm=sequence.pixel_size_mm, fps_hz=sequence.fps_hz,
        depth_mm=sequence.depth_mm, grain=sequence.grain,
        provenance=json.dumps(_jsonable(sequence.provenance)))
    return frames_path, truth_path


def load(path_stem: str | Path) -> RadiographSequence:
    """Read a sequence written by :func:`save`."""
    frames_path, truth_path = sequence_paths(path_stem)
    for path in (frames_path, truth_path):
        if not path.is_file():
            raise ConfigError(f"synthetic sequence {path_stem}: {path} does not exist")
    with np.load(truth_path, allow_pickle=False) as data:
        truth = RadiographTruth(
            x_mm=data["x_mm"], y_mm=data["y_mm"], u_mm_s=data["u_mm_s"],
            v_mm_s=data["v_mm_s"], A=data["A"], grains_per_cell=data["grains_per_cell"],
            cell_px=int(data["cell_px"]))
        return RadiographSequence(
            frames=np.load(frames_path), open_beam=data["open_beam"],
            pixel_size_mm=float(data["pixel_size_mm"]), fps_hz=float(data["fps_hz"]),
            depth_mm=float(data["depth_mm"]), grain=str(data["grain"]), truth=truth,
            provenance=json.loads(str(data["provenance"])))
