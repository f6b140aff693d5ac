"""Radiographs to one scene: orientation and velocity on one grid, and ``orientflow-measure``.

    orientflow-measure STACK --pixel-size MM --fps HZ --grain NAME -o SCENE.h5
        [--flat FILE] [--dark FILE] [--roi R0 R1 C0 C1] [--patch PX] [--step PX]
        [--frame-gap N] [--wall-mask FILE] [--piv-stack FILE] [--depth MM]
        [--calibration auto|none|FILE.json] [--neighbours N] [--inlet-row N] [--name NAME]

The scene's grid is the patch centres of the orientation measurement (spacing ``step`` px);
the velocity is interpolated onto it from the PIV grid.  Nodes whose patch overlaps a wall
(``--wall-mask``: nonzero pixels are walls or outside the hopper) or holds too little
material are not measured and have zero velocity.  The first row where grains flow across
the hopper is proposed as the inlet (rows above it are dropped) and the analysis window
covers the measured columns down to a margin above the outlet.  User errors print one line
and exit with status 2.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import scipy
from scipy.interpolate import RegularGridInterpolator

from orientflow.errors import OrientflowError, SceneError
from orientflow.imaging.calibration import calibrate_for
from orientflow.imaging.orientation import (
    Calibration,
    FrameAverage,
    PatchGrid,
    neighbour_mean,
    spectral_q,
)
from orientflow.imaging.stack import ImagingError, attenuation, read_image, read_stack
from orientflow.imaging.velocity import EnsembleField, PIVSettings, measure_velocity
from orientflow.lifetime import command
from orientflow.projections import lift, to_symmetry_axis
from orientflow.scenes.importers import from_arrays
from orientflow.scenes.io import save_scene
from orientflow.scenes.scene import Scene, check_name
from orientflow.synthetic.generate import GRAINS
from orientflow.version import __version__

# The smallest PIV interrogation window, px (a correlation peak needs a few pixels around it).
MIN_PIV_WINDOW_PX = 8


@dataclass(frozen=True)
class MeasureSettings:
    """How ``measure`` cuts the images.

    ``patch_px, step_px``: orientation patches and the scene's node spacing, px;
    ``k_min_cycles``: the spectral band's lower edge, cycles per patch; ``piv``: the
    velocimetry; ``frame_gap``: one PIV gap for all nodes (default: per region);
    ``wall_coverage``: patches with more of their area in the wall mask are not measured;
    ``empty_fraction``: patches whose mean attenuation is below this share of the median
    are empty; ``inlet_row``: the scene's first row as a patch-row index (default: proposed);
    ``outlet_margin``: rows above the last left out of the proposed window;
    ``neighbours``: calibrated Q averaged over ``neighbours x neighbours`` valid nodes (1:
    none; the default 3 trades resolution, a patch ``2 step`` px wider, for about a quarter
    less scatter; the flow scale is fitted without it, docs/imaging.md).
    """

    patch_px: int = 64
    step_px: int = 16
    k_min_cycles: float = 2.0
    piv: PIVSettings = field(default_factory=PIVSettings)
    frame_gap: int | None = None
    wall_coverage: float = 0.1
    empty_fraction: float = 0.25
    inlet_row: int | None = None
    outlet_margin: int = 2
    neighbours: int = 3


@dataclass(frozen=True)
class Measurement:
    """What ``measure`` found: the scene and the fields behind it.

    ``scene``: the validated scene (rows from the inlet down); ``orientation``: raw spectral
    components averaged over frames, on the full patch grid; ``velocity``: the PIV ensemble
    (px per frame, on its own grid); ``grid``: the patches; ``first_row``: the patch row that
    became the scene's row 0; ``timings_s``: CPU seconds per stage.
    """

    scene: Scene
    orientation: FrameAverage
    velocity: EnsembleField
    grid: PatchGrid
    first_row: int
    timings_s: dict[str, float]


def _interpolate(field_values: np.ndarray, rows: np.ndarray, cols: np.ndarray,
                 at_rows: np.ndarray, at_cols: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of ``field_values`` (len(rows), len(cols)) at the grid
    ``at_rows x at_cols``, constant beyond the edges."""
    interpolator = RegularGridInterpolator((rows, cols), field_values)
    R, C = np.meshgrid(np.clip(at_rows, rows[0], rows[-1]), np.clip(at_cols, cols[0], cols[-1]),
                       indexing="ij")
    return interpolator(np.stack([R, C], axis=-1))


def _proposed_inlet(valid: np.ndarray, flowing: np.ndarray, open_nodes: np.ndarray) -> int:
    share = (valid & flowing & open_nodes).sum(axis=1) / np.maximum(open_nodes.sum(axis=1), 1)
    good = np.flatnonzero((share >= 0.8) & (open_nodes.sum(axis=1) >= 3))
    if good.size == 0:
        raise ImagingError("no patch row has grains measured and flowing across 80 % of the "
                           "width away from walls, so no inlet row can be proposed; check the "
                           "masks or give --inlet-row")
    return int(good[0])


def _proposed_window(valid: np.ndarray, margin: int) -> tuple[int, int, int, int]:
    ny = valid.shape[0]
    row_stop = max(2, ny - margin)
    rows = valid[1:row_stop]
    columns = np.flatnonzero(rows.mean(axis=0) >= 0.8) if rows.size else np.zeros(0, int)
    if columns.size < 3:
        columns = np.flatnonzero(valid.any(axis=0))
    return (1, int(row_stop), int(columns[0]), int(columns[-1]) + 1)


def _inlet_tensors(Q11: np.ndarray, Q12: np.ndarray, valid: np.ndarray, r_g: float
                   ) -> tuple[np.ndarray, dict[str, Any]]:
    """The inlet row's lift ``(nx, 3, 3)``; unmeasured columns take their nearest measured
    neighbour's Q first (they are walls or empty, so never scored)."""
    columns = np.arange(Q11.size)
    measured = np.flatnonzero(valid)
    nearest = measured[np.abs(columns[:, None] - measured[None, :]).argmin(axis=1)]
    q11, q12 = Q11[nearest], Q12[nearest]
    Q = np.stack([np.stack([q11, q12], -1), np.stack([q12, -q11], -1)], -2)
    lifted = lift(to_symmetry_axis(Q, r_g, "spectral"), "round_trip")
    return lifted.A, lifted.report()


def tool_versions() -> dict[str, str]:
    """Versions of the tools a measurement used (OpenPIV only if installed)."""
    versions = {"orientflow": __version__, "numpy": np.__version__, "scipy": scipy.__version__}
    try:
        from importlib.metadata import version

        versions["openpiv"] = version("openpiv")
    except Exception:  # noqa: BLE001 - not installed: not used
        pass
    return versions


MIN_PATCHES = 4  # patch rows and columns a measurement needs (cubic splines: more than 3)


def measure(frames: np.ndarray, *, pixel_size_mm: float, fps_hz: float, grain: str,
            flat: np.ndarray | None = None, dark: np.ndarray | None = None,
            roi: tuple[int, int, int, int] | None = None, wall_mask: np.ndarray | None = None,
            piv_frames: np.ndarray | None = None, calibration: Calibration | None = None,
            settings: MeasureSettings | None = None, name: str = "measured",
            source: dict[str, Any] | None = None) -> Measurement:
    """Orientation and velocity of a radiograph stack as one scene.

    Args:
        frames: ``(frames, rows, cols)`` transmitted intensity, rows down.
        pixel_size_mm: mm per pixel (the same along rows and columns).
        fps_hz: frames per second.
        grain: an orientflow grain name (``rice``, ``lentil``, ``beads_3mm``): its r_g.
        flat, dark: open-beam and dark images ``(rows, cols)`` (see
            :func:`~orientflow.imaging.stack.attenuation`).
        roi: ``(row_start, row_stop, col_start, col_stop)`` px, 0-based, stop excluded.
        wall_mask: ``(rows, cols)``, True (nonzero) on walls and outside the hopper.
        piv_frames: separate ``(frames, rows, cols)`` images for velocimetry (same pixel
            grid and frame rate); default the radiographs.
        calibration: maps spectral |Q| to the grains' order; None keeps the raw spectral
            magnitude (recorded as uncalibrated).
        settings: patches, PIV and masks (default :class:`MeasureSettings`).
        name, source: the scene's name and what to record about the input.

    Returns:
        :class:`Measurement`; its ``scene`` has ``measurement_convention="spectral"``.

    Raises:
        ImagingError: inputs of the wrong shape, a region too small, no inlet row.
    """
    settings = settings or MeasureSettings()
    if grain not in GRAINS:
        raise ImagingError(f"grain {grain!r} is unknown; choose one of {', '.join(GRAINS)}")
    if not (pixel_size_mm > 0 and fps_hz > 0):
        raise ImagingError(f"pixel size and frame rate must be positive, got {pixel_size_mm} mm "
                           f"and {fps_hz} Hz")
    if settings.neighbours < 1 or settings.neighbours % 2 == 0:
        raise ImagingError(f"--neighbours must be an odd number of nodes, got "
                           f"{settings.neighbours}")
    frames = np.asarray(frames)
    shape = frames.shape[1:]
    # Before any arithmetic: empty, non-finite or featureless stacks fail deep in the
    # spectral and PIV steps otherwise (a reduction of nothing, an unpacking of no peak).
    if frames.ndim != 3 or frames.size == 0 or frames.dtype.kind not in "fiu":
        raise ImagingError(f"the radiographs must be a non-empty (frames, rows, cols) array of "
                           f"numbers, got shape {frames.shape} of {frames.dtype}")
    for label, image in (("flat", flat), ("dark", dark), ("wall mask", wall_mask)):
        if image is not None and np.shape(image) != shape:
            raise ImagingError(f"the {label} is {np.shape(image)} but the radiographs are "
                               f"{shape}")
    if piv_frames is not None and np.shape(piv_frames)[1:] != shape:
        raise ImagingError(f"the PIV images are {np.shape(piv_frames)[1:]} but the radiographs "
                           f"are {shape}")
    timings: dict[str, float] = {}
    clock = time.process_time()
    absorbed = attenuation(frames, flat, dark)
    grid = PatchGrid.covering(shape, settings.patch_px, settings.step_px, roi)
    if min(grid.n_rows, grid.n_cols) < MIN_PATCHES:  # the velocimetry's splines need 4
        raise ImagingError(f"the region holds {grid.n_rows} x {grid.n_cols} patches of "
                           f"{settings.patch_px} px (step {settings.step_px}); at least "
                           f"{MIN_PATCHES} x {MIN_PATCHES} are needed: use a smaller --patch "
                           "or --step, or a larger region")
    if settings.neighbours > min(grid.n_rows, grid.n_cols):
        raise ImagingError(f"--neighbours {settings.neighbours} is more than the region's "
                           f"{grid.n_rows} x {grid.n_cols} nodes: the average would span the "
                           "whole scene; use 1 (none), 3 or 5")
    windows = settings.piv.windows
    if not windows or min(windows) < MIN_PIV_WINDOW_PX or any(
            later > earlier for earlier, later in zip(windows[:-1], windows[1:], strict=True)):
        # OpenPIV fails deep inside (an unpacking, "overlap has to be smaller") otherwise.
        raise ImagingError(f"--windows must be PIV windows of at least {MIN_PIV_WINDOW_PX} px, "
                           f"each no larger than the one before, got {list(windows)}")
    r0, r1, c0, c1 = roi if roi is not None else (0, shape[0], 0, shape[1])
    first = settings.piv.windows[0]
    stride = max(first - int(round(settings.piv.overlap * first)), 1)
    vectors = [(extent - first) // stride + 1 for extent in (r1 - r0, c1 - c0)]
    if min(vectors) < MIN_PATCHES:
        raise ImagingError(f"the region of {r1 - r0} x {c1 - c0} px holds {vectors[0]} x "
                           f"{vectors[1]} first-pass PIV windows of {first} px; at least "
                           f"{MIN_PATCHES} x {MIN_PATCHES} are needed: use smaller --windows "
                           "or a larger region")
    for label, images in (("radiographs", frames), ("flat", flat), ("dark", dark),
                          ("wall mask", wall_mask), ("PIV images", piv_frames),
                          ("corrected radiographs", absorbed)):
        # A NaN column of a flat or of the PIV images reached OpenPIV (an unpacking error).
        bad = 0 if images is None else int(np.size(images) - np.isfinite(images).sum())
        if bad:
            # A NaN wall-mask pixel is neither wall nor hopper: refused, not taken as wall.
            verb = "holds" if label in ("flat", "dark", "wall mask") else "hold"
            raise ImagingError(f"the {label} {verb} {bad} NaN or infinite pixel(s)")
    if float(np.ptp(frames)) == 0.0:
        raise ImagingError("the radiographs are constant (every pixel the same value): "
                           "nothing to measure")
    if float(np.ptp(absorbed)) == 0.0:  # OpenPIV fails on it with an unpacking error
        raise ImagingError("the radiographs are constant after the dark and flat correction "
                           "(is the dark image brighter than the frames, or the flat darker?)")
    Q11_frames, Q12_frames = spectral_q(absorbed, grid, k_min_cycles=settings.k_min_cycles)
    orientation = FrameAverage.of(Q11_frames, Q12_frames)
    Q11, Q12 = (calibration.apply(orientation) if calibration is not None
                else (orientation.Q11, orientation.Q12))
    # The noise of the frame-averaged |Q| per node (spectral units), as the debiasing uses it
    # (frames taken as independent).
    noise_of_Q = orientation.standard_error
    timings["orientation"] = time.process_time() - clock

    walls = np.zeros(shape, dtype=bool) if wall_mask is None else np.asarray(wall_mask) != 0
    rows_px, cols_px = grid.centres_px()
    centre_in_wall = walls[np.round(rows_px).astype(int)[:, None],
                           np.round(cols_px).astype(int)[None, :]]
    near_wall = grid.coverage(walls) > settings.wall_coverage
    material = grid.patches(absorbed.mean(axis=0)).mean(axis=(-2, -1))
    typical = np.median(material[~centre_in_wall]) if (~centre_in_wall).any() else 0.0
    empty = material < settings.empty_fraction * typical
    valid = ~(centre_in_wall | near_wall | empty)
    Q11, Q12 = neighbour_mean(Q11, Q12, valid, settings.neighbours)

    clock = time.process_time()
    piv_source = absorbed if piv_frames is None else attenuation(piv_frames)
    r0, r1, c0, c1 = roi if roi is not None else (0, shape[0], 0, shape[1])
    ensemble = measure_velocity(piv_source[:, r0:r1, c0:c1], settings.piv, settings.frame_gap)
    to_mm_s = pixel_size_mm * fps_hz
    piv_rows, piv_cols = ensemble.rows_px + r0, ensemble.cols_px + c0
    u = to_mm_s * _interpolate(ensemble.u, piv_rows, piv_cols, rows_px, cols_px)
    v = to_mm_s * _interpolate(ensemble.v, piv_rows, piv_cols, rows_px, cols_px)
    error = to_mm_s * _interpolate(ensemble.standard_error, piv_rows, piv_cols, rows_px, cols_px)
    noise_mm_s = float(np.median(error[valid])) if valid.any() else 0.0
    timings["velocity"] = time.process_time() - clock
    still = centre_in_wall | empty
    u[still], v[still] = 0.0, 0.0
    # A hopper has no upward flow: negative v is noise about a dead zone; clipped, counted.
    upward = v < 0
    v = np.where(upward, 0.0, v)

    flowing = v > max(noise_mm_s, 1e-3 * float(v.max(initial=0.0)))
    open_nodes = ~(centre_in_wall | near_wall)
    first = (settings.inlet_row if settings.inlet_row is not None
             else _proposed_inlet(valid, flowing, open_nodes))
    if not 0 <= first <= valid.shape[0] - 3:
        raise ImagingError(f"inlet row {first} must leave at least 3 patch rows below it "
                           f"(the grid has {valid.shape[0]})")
    rows = slice(first, None)
    if not valid[first].any():
        raise ImagingError(f"the inlet row {first} has no measured node")
    r_g = GRAINS[grain].r_g
    A_inlet, lift_report = _inlet_tensors(Q11[first], Q12[first], valid[first], r_g)
    window = _proposed_window(valid[rows], settings.outlet_margin)
    x_mm = cols_px * pixel_size_mm
    y_mm = rows_px[rows] * pixel_size_mm
    provenance = {
        "source": "orientflow-measure", **(source or {}),
        "frames": int(frames.shape[0]), "image_shape": [int(s) for s in shape],
        "pixel_size_mm": pixel_size_mm, "fps_hz": fps_hz,
        "roi_px": list(roi) if roi is not None else None,
        "tools": tool_versions(),
        "orientation": {
            "method": "spectral structure tensor of -log(I/I_flat), Hann window, "
                      "components averaged over frames",
            "patch_px": settings.patch_px, "step_px": settings.step_px,
            "neighbours_averaged": settings.neighbours,
            "k_min_cycles_per_patch": settings.k_min_cycles, "frames_averaged":
                orientation.n_frames,
            "median_standard_error_of_Q": float(np.median(noise_of_Q[valid]))
            if valid.any() else None,
            "standard_error_of_Q": np.round(noise_of_Q[first:], 4).tolist(),
            "calibration": ({"calibrated": False, "note": "raw spectral |Q|, not the grains' "
                             "order"} if calibration is None else
                            {"calibrated": True, "spectral": list(calibration.spectral),
                             "order": list(calibration.order), "scale": calibration.scale,
                             "frame_noise": (list(calibration.frame_noise)
                                             if calibration.frame_noise else None),
                             "conditions": calibration.conditions,
                             "accuracy": calibration.accuracy}),
        },
        "velocity": {"method": "OpenPIV windef multipass, own validation, ensemble mean",
                     **ensemble.report, "noise_mm_s": noise_mm_s,
                     "upward_nodes_clipped": int(upward.sum())},
        "masks": {"wall_nodes": int(centre_in_wall.sum()), "near_wall_nodes":
                  int((near_wall & ~centre_in_wall).sum()), "empty_nodes": int(empty.sum()),
                  "wall_coverage_max": settings.wall_coverage,
                  "empty_fraction": settings.empty_fraction},
        "inlet_row": {"patch_row": first, "y_px": float(rows_px[first]),
                      "proposed": settings.inlet_row is None, "inlet_lift": lift_report},
        "timings_cpu_s": timings,
    }
    scene = from_arrays(
        x_mm, y_mm, u[rows], v[rows], Q11[rows], Q12[rows], r_g, convention="spectral",
        name=name, window=window, A_inlet=A_inlet, measurement_valid=valid[rows],
        grain=GRAINS[grain].metadata(), provenance=provenance, where=name)
    return Measurement(scene, orientation, ensemble, grid, first, timings)


def _parse(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="orientflow-measure",
        description="Measure orientation (spectral structure tensor) and velocity (OpenPIV) "
                    "from a radiograph stack and write one scene file.")
    parser.add_argument("stack", help="(frames, rows, cols) .npy, multi-page .tif, or a "
                        "DynamiX .seq with its .log; transmitted intensity, rows down")
    parser.add_argument("--pixel-size", type=float, required=True, metavar="MM",
                        help="mm per pixel")
    parser.add_argument("--fps", type=float, required=True, metavar="HZ",
                        help="frames per second")
    parser.add_argument("--grain", required=True, choices=sorted(GRAINS))
    parser.add_argument("-o", "--output", required=True, metavar="SCENE.h5")
    parser.add_argument("--flat", metavar="FILE", help="open-beam image or stack (default: "
                        "each pixel's brightest value over the frames)")
    parser.add_argument("--dark", metavar="FILE", help="dark image or stack")
    parser.add_argument("--roi", type=int, nargs=4, metavar=("R0", "R1", "C0", "C1"),
                        help="region of interest, px, 0-based, stop excluded")
    parser.add_argument("--patch", type=int, default=64, metavar="PX",
                        help="orientation patch size (default 64)")
    parser.add_argument("--step", type=int, default=16, metavar="PX",
                        help="node spacing of the scene (default 16)")
    parser.add_argument("--frame-gap", type=int, metavar="N",
                        help="one PIV frame gap everywhere (default: chosen per region)")
    parser.add_argument("--neighbours", type=int, default=3, metavar="N",
                        help="average Q over N x N neighbouring nodes (odd; default 3, 1: "
                             "none); the resolution becomes a patch (N - 1) * step px wider")
    parser.add_argument("--max-gap", type=int, default=16, metavar="N")
    parser.add_argument("--pairs", type=int, default=8, metavar="N",
                        help="frame pairs averaged per frame gap (default 8)")
    parser.add_argument("--windows", default="64,32,16", metavar="W1,W2,...",
                        help="PIV window per pass, px (default 64,32,16)")
    parser.add_argument("--wall-mask", metavar="FILE",
                        help="(rows, cols) image, nonzero on walls and outside the hopper")
    parser.add_argument("--piv-stack", metavar="FILE",
                        help="separate images for velocimetry (same pixels and frame rate)")
    parser.add_argument("--calibration", default="none", metavar="none|auto|FILE.json",
                        help="magnitude calibration: none (raw spectral |Q|), auto (from "
                        "synthetic radiographs; needs --depth), or a saved JSON")
    parser.add_argument("--depth", type=float, metavar="MM",
                        help="hopper depth along the beam (for --calibration auto)")
    parser.add_argument("--inlet-row", type=int, metavar="N",
                        help="patch row to use as the inlet (default: proposed)")
    parser.add_argument("--name", help="scene name (default: the output file's stem)")
    args = parser.parse_args(argv)
    if args.neighbours < 1 or args.neighbours % 2 == 0:
        parser.error(f"--neighbours must be an odd number of nodes, got {args.neighbours}")
    for option, value in (("--max-gap", args.max_gap), ("--pairs", args.pairs),
                          ("--frame-gap", args.frame_gap)):
        if value is not None and value < 1:  # --max-gap 0 was used as 1 without a word
            parser.error(f"{option} must be a positive number of frames, got {value}")
    if args.depth is not None and not (math.isfinite(args.depth) and args.depth > 0):
        parser.error(f"--depth must be a positive number of mm, got {args.depth:g}")
    if args.name is not None:
        try:  # before the measurement, not after it (a whole stack's work)
            check_name(args.name, "--name: scene ")
        except SceneError as error:
            parser.error(str(error))
    return args


def _calibration(args: argparse.Namespace, frames: np.ndarray, settings: MeasureSettings,
                 flat: np.ndarray | None = None) -> Calibration | None:
    if args.calibration == "none":
        return None
    if args.calibration == "auto":
        if args.depth is None:
            raise ImagingError("--calibration auto needs --depth (the hopper's depth along "
                               "the beam, mm)")
        return calibrate_for(frames, grain=args.grain, pixel_size_mm=args.pixel_size,
                             depth_mm=args.depth, patch_px=settings.patch_px,
                             k_min_cycles=settings.k_min_cycles, flat=flat, fps_hz=args.fps)
    path = Path(args.calibration)
    if not path.is_file():
        raise ImagingError(f"{path}: no such calibration file (or use none or auto)")
    return Calibration.from_json(path.read_text(), str(path))


@command("orientflow-measure")
def main(argv: list[str] | None = None) -> int:
    """Entry point of ``orientflow-measure``; returns the exit status."""
    args = _parse(argv)
    try:
        try:
            windows = tuple(int(w) for w in args.windows.split(","))
        except ValueError:
            raise ImagingError(f"--windows must be integers separated by commas, got "
                               f"{args.windows!r}") from None
        settings = MeasureSettings(
            patch_px=args.patch, step_px=args.step, frame_gap=args.frame_gap,
            inlet_row=args.inlet_row, neighbours=args.neighbours,
            piv=replace(PIVSettings(), windows=windows, max_gap=args.max_gap,
                        pairs_per_gap=args.pairs))
        frames = read_stack(args.stack)
        shape = frames.shape[1:]
        flat = read_image(args.flat, shape, "flat") if args.flat else None
        dark = read_image(args.dark, shape, "dark") if args.dark else None
        walls = read_image(args.wall_mask, shape, "wall mask") if args.wall_mask else None
        piv_frames = read_stack(args.piv_stack) if args.piv_stack else None
        calibration = _calibration(args, frames, settings, flat)
        output = Path(args.output)
        source = {"stack": os.path.basename(args.stack),
                  "piv_stack": os.path.basename(args.piv_stack) if args.piv_stack else None,
                  "flat": bool(args.flat), "dark": bool(args.dark),
                  "wall_mask": bool(args.wall_mask)}
        result = measure(frames, pixel_size_mm=args.pixel_size, fps_hz=args.fps,
                         grain=args.grain, flat=flat, dark=dark,
                         roi=tuple(args.roi) if args.roi else None, wall_mask=walls,
                         piv_frames=piv_frames, calibration=calibration, settings=settings,
                         name=args.name or output.stem, source=source)
        save_scene(result.scene, output)
    except OrientflowError as error:
        print(f"orientflow-measure: {error}", file=sys.stderr)
        return 2
    except OSError as error:
        print(f"orientflow-measure: {error.filename or args.output}: {error.strerror}",
              file=sys.stderr)
        return 2
    scene = result.scene
    measured = (scene.shape[0] * scene.shape[1] if scene.measurement_valid is None
                else int(np.sum(scene.measurement_valid)))
    gaps = scene.provenance.get("velocity", {}).get("frame_gaps", [])
    print(f"{output}: {scene.shape[1]} x {scene.shape[0]} nodes at {scene.dx:g} mm, {measured} "
          f"measured, window {scene.window}, frame gaps {gaps}, "
          f"{'calibrated' if calibration is not None else 'uncalibrated'} |Q|; CPU "
          + ", ".join(f"{k} {t:.1f} s" for k, t in result.timings_s.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
