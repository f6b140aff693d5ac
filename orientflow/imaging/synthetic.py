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
  the midpoint rule, each grain with its own steps, short enough that the velocity changes
  by at most ``MAX_STEP_STRAIN`` over a step and no step is longer than a grid spacing (so
  the few fast grains above an outlet take many steps and the slow bulk one per frame).
  Grains leaving through the bottom re-enter at the top at that moment, at a position drawn
  in proportion to the inflow there, so the count is constant and the number density stays
  uniform (the fields are incompressible).  An axisymmetric scene (a silo) is a cylinder:
  grains fill it in 3D, the beam crosses it, the image spans its diameter, and tensors of
  the scene (inlet, A fields) are read in the local (r, y, theta) frame.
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
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from orientflow.errors import ConfigError
from orientflow.imaging.flow import (
    OrientationFunction,
    VelocityFunction,
    _Flow,
    _orientation_grid,
    _velocity_grid,
)
from orientflow.imaging.grains import (
    _kicks,
    _unit,
    acg_roots,
    acg_second_moment,
    grain_semi_axes,
    jeffery_lambda,
    jeffery_step,
    projected_thickness,
    sample_axes,
    shadow_ellipses,
)
from orientflow.imaging.render import (
    DEFAULT_ATTENUATION_PER_MM,
    DEFAULT_CELL_PX,
    DEFAULT_INCIDENT_COUNTS,
    DEFAULT_SUPERSAMPLE,
    MAX_STEP_STRAIN,
    WARMUP_STEP_STRAIN,
    _check_shape,
    _check_supersample,
    _Clock,
    _open_beam,
    _positive,
    _Renderer,
    render_frames,
    static_patch_frames,
)
from orientflow.scenes.scene import Scene
from orientflow.version import __version__

# The generator's public names live in its job modules (grains, render, flow); they are
# re-exported here so that orientflow.imaging.synthetic stays the one place to import from.
__all__ = [
    "DEFAULT_ATTENUATION_PER_MM", "DEFAULT_CELL_PX", "DEFAULT_INCIDENT_COUNTS",
    "DEFAULT_SUPERSAMPLE", "GENERATOR_VERSION", "MAX_STEP_STRAIN", "WARMUP_STEP_STRAIN",
    "OrientationFunction", "RadiographSequence", "RadiographTruth", "VelocityFunction",
    "acg_roots", "acg_second_moment", "grain_semi_axes", "jeffery_lambda", "jeffery_step",
    "load", "projected_thickness", "render_frames", "sample_axes", "save", "sequence_paths",
    "shadow_ellipses", "static_patch_frames", "synthesize",
]

GENERATOR_VERSION = 1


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
# Sequences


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
        velocity: an orientflow :class:`~orientflow.scenes.scene.Scene` (u, v and its
            exact gradient, or finite differences of u, v, interpolated bilinearly; planar,
            or axisymmetric with x the radius from the axis at x = 0), or a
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
            or a function ``(x_mm, y_mm) -> (..., 3, 3)`` in the field's coordinates (in a
            silo all of them in the local (r, y, theta) frame).
        cell_px: truth cell size, pixels.
        incident_counts: expected counts without grains, a number or a ``(rows, cols)`` array.
        attenuation_per_mm: mu, 1/mm.
        supersample: sub-pixels per pixel side over which intensity is averaged.
        origin_mm: field coordinates (mm) of the centre of pixel (0, 0); default: the image
            centred across the domain (in a silo: on the axis, x from -R to R) with its
            bottom edge on the domain's bottom.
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
    axisymmetric = isinstance(velocity, Scene) and velocity.geometry == "axisymmetric"
    x0, x1, y0, y1 = grid.extent
    if axisymmetric:
        x0 = -x1  # the image sees the cylinder from -R to R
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
    flow = _Flow(grid, max(y0, image[2] - max(a, b)), axisymmetric)

    streams = np.random.SeedSequence(seed).spawn(4)
    rng_place, rng_axes, rng_enter, rng_counts = (np.random.default_rng(s) for s in streams)
    jeffery = isinstance(orientation, str)
    if jeffery and orientation != "jeffery":
        raise ConfigError(f"orientation must be 'jeffery', a tensor, a field or a function, "
                          f"got {orientation!r}")
    _kicks(0, rotary_diffusion_psi, rng_axes)  # checks psi
    if rotary_diffusion_psi > 0 and not jeffery:
        raise ConfigError("rotary_diffusion_psi applies to orientation='jeffery' only; axes "
                          "drawn from a given A already have its spread")
    if jeffery:
        entry_roots = _entry_roots(entry_orientation, velocity)
    else:
        orientation_grid = _orientation_grid(orientation, grid, 4.0 * pixel)  # type: ignore[arg-type]

    def axes_of(x: np.ndarray, y: np.ndarray, z: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """Axes ``C z / |C z|`` with the roots C of the entry or the given field, turned from
        the (r, y, theta) frame into (x, y, z) in a cylinder."""
        radial = flow.radial(x, z)
        roots = (entry_roots(radial) if jeffery
                 else orientation_grid(radial, y).reshape(-1, 3, 3))
        axes = _unit(np.einsum("nij,nj->ni", roots, normals))
        frames = flow.local_frames(x, z)
        return axes if frames is None else np.einsum("nij,nj->ni", frames, axes)

    x, y, z = flow.place(n_grains, rng_place)
    normals = rng_axes.standard_normal((n_grains, 3))
    axes = axes_of(x, y, z, normals)
    exited = np.zeros(n_grains, bool)

    tally = np.zeros(1, np.int64)

    def advance(axes: np.ndarray, duration: float, max_strain: float) -> tuple[np.ndarray, int]:
        """Every grain flows for ``duration`` s; those leaving re-enter and flow on."""
        durations = np.full(n_grains, duration)
        entered = 0
        while True:
            seed = int(rng_axes.integers(2**31)) if jeffery and rotary_diffusion_psi > 0 else 0
            if not flow.step(x, y, z, axes, durations, max_strain, jeffery, lam,
                             float(rotary_diffusion_psi), seed, exited, tally):
                break
            out = np.flatnonzero(exited)
            entered += out.size
            flow.enter(out, x, y, z, rng_enter)
            normals[out] = rng_enter.standard_normal((out.size, 3))
            if jeffery:
                axes[out] = axes_of(x[out], y[out], z[out], normals[out])
        if not jeffery:
            axes = np.ascontiguousarray(axes_of(x, y, z, normals))
        return axes, entered

    if warmup_s is None:
        warmup_s = (flow.y_exit - flow.y_enter) / max(flow.inflow_speed, 1e-12)
    clock.lap("setup")
    if warmup_s > 0:
        axes, _ = advance(axes, warmup_s, WARMUP_STEP_STRAIN)
    clock.lap("warmup")
    warmup_steps = int(tally[0])
    tally[0] = 0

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
            axes, entered = advance(axes, 1.0 / fps, MAX_STEP_STRAIN)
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
        "geometry": "axisymmetric" if axisymmetric else "planar",
        "grains_per_mm2": n_grains / (flow.area_mm2 * (flow.y_exit - flow.y_enter))
        if not axisymmetric else None,
        "grains_per_mm3": n_grains / (flow.area_mm2 * (flow.y_exit - flow.y_enter))
        if axisymmetric else None,
        "attenuation_per_mm": float(attenuation_per_mm),
        "incident_counts": (float(incident_counts) if np.ndim(incident_counts) == 0
                            else "array"),
        "supersample": int(supersample), "cell_px": cell_px,
        "steps_per_grain_frame": int(tally[0]) / (n_grains * max(n_frames - 1, 1)),
        "warmup_s": float(warmup_s), "warmup_steps_per_grain": warmup_steps / n_grains,
        "re_entered_during_frames": re_entered, "grains_in_image": in_image,
        "overlap": "grains may overlap (a radiograph integrates through the depth)",
    }
    return RadiographSequence(frames=frames, open_beam=renderer.open_beam, pixel_size_mm=pixel,
                              fps_hz=fps, depth_mm=float(depth_mm), grain=grain, truth=truth,
                              provenance=provenance)


_PAIRS = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


def _entry_roots(entry_orientation: str | np.ndarray,
                 velocity: Scene | VelocityFunction) -> Callable[[np.ndarray], np.ndarray]:
    """ACG roots ``(n, 3, 3)`` of entering grains at their grid x (the radius in a cylinder,
    the roots then in the (r, y, theta) frame)."""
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
    u, v = flow.mid_plane_velocity(X.ravel(), Y.ravel())
    return RadiographTruth(x_mm=x_mm, y_mm=y_mm, u_mm_s=u.reshape(ny, nx),
                           v_mm_s=v.reshape(ny, nx), A=A.reshape(ny, nx, 3, 3),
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
