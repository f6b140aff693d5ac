"""The magnitude calibration of the spectral |Q|, from synthetic radiographs of known order.

The spectral tensor's angle is unbiased but its magnitude is not the grains' order: it
depends on the grain's shape and size in pixels, on how many grains overlap along the beam
and on the photon noise.  :func:`calibrate` renders static patches
(:func:`orientflow.imaging.synthetic.static_patch_frames`) whose grains have a known second
moment ``A = s e e^T + (1 - s) I / 3`` (``e`` in the image plane, so the 2D order of the
projection, eq. 4.1, is exactly ``s``), measures the population spectral ``|Q|`` at each
``s`` and tabulates the map.  Its accuracy is measured on fresh seeds, per patch with
``frames`` frames averaged, and stored with it.

:func:`calibrate_for` matches a stack: the same grain, pixel size, depth and patch size, the
grain count that gives the stack's median attenuation, and the stack's open-beam counts;
given the stack's frame rate it also applies :func:`flow_scale`, the correction of the
static table to flowing grains, fitted on a training flow (not on the stack).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from orientflow.imaging import synthetic
from orientflow.imaging.accuracy import truth_on_grid
from orientflow.imaging.orientation import Calibration, FrameAverage, PatchGrid, spectral_q
from orientflow.imaging.stack import ImagingError, attenuation
from orientflow.imaging.synthetic import grain_semi_axes, static_patch_frames
from orientflow.projections import ordering_2d
from orientflow.scenes.hopper import kinematic_hopper

ORDERS = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)


def order_tensor(order: float) -> np.ndarray:
    """``s e e^T + (1 - s) I / 3`` with ``e`` horizontal in the image: 2D order ``s``."""
    A = np.eye(3) * (1.0 - order) / 3.0
    A[0, 0] += order
    return A


def _render(order: float, *, grain: str, n_grains: int, patches: int, patch_px: int,
            pixel_size_mm: float, depth_mm: float, n_frames: int, seed: int,
            incident_counts: float) -> np.ndarray:
    shape = (patches * patch_px, patches * patch_px)
    frames, open_beam = static_patch_frames(
        order_tensor(order), grain=grain, n_grains=n_grains, shape=shape,
        pixel_size_mm=pixel_size_mm, depth_mm=depth_mm, seed=seed, n_frames=n_frames,
        incident_counts=incident_counts)
    return attenuation(frames, open_beam)


def _patch_q(absorbed: np.ndarray, patch_px: int, k_min_cycles: float
             ) -> tuple[np.ndarray, np.ndarray]:
    grid = PatchGrid.covering(absorbed.shape[1:], patch_px, patch_px)
    return spectral_q(absorbed, grid, k_min_cycles=k_min_cycles)


def calibrate(*, grain: str, pixel_size_mm: float, depth_mm: float, n_grains: int,
              patch_px: int = 64, k_min_cycles: float = 2.0, incident_counts: float = 1e4,
              orders: tuple[float, ...] = ORDERS, patches: int = 4, n_frames: int = 8,
              accuracy_frames: int = 10, seed: int = 0) -> Calibration:
    """The calibration for one grain, pixel size, depth and density.

    Args:
        grain: orientflow grain name.
        pixel_size_mm, depth_mm: as in the measurement, mm.
        n_grains: grains in a ``patches * patch_px`` square image (the density).
        patch_px, k_min_cycles: as in the measurement.
        incident_counts: open-beam counts per pixel (the photon noise).
        orders: the 2D orders ``s`` tabulated.
        patches, n_frames: the rendered image is ``patches x patches`` patches, ``n_frames``
            independent frames per order (the table's population estimate).
        accuracy_frames: frames averaged per patch when the accuracy is measured.
        seed: random seed (the accuracy uses ``seed + 1000`` and up).

    Returns:
        A :class:`Calibration` with its conditions and measured accuracy (rms and largest
        error of the calibrated ``|Q|`` per patch, per order).
    """
    common: dict[str, Any] = {
        "grain": grain, "n_grains": n_grains, "patches": patches, "patch_px": patch_px,
        "pixel_size_mm": pixel_size_mm, "depth_mm": depth_mm, "incident_counts": incident_counts}
    spectral, frame_noise = [], []
    for index, order in enumerate(orders):
        Q11, Q12 = _patch_q(_render(order, n_frames=n_frames, seed=seed + index, **common),
                            patch_px, k_min_cycles)
        spectral.append(float(np.sqrt(2.0) * np.hypot(Q11.mean(), Q12.mean())))
        # Every patch of every frame is an independent view of the same order.
        frame_noise.append(float(2.0 * (Q11.var() + Q12.var())))
    spectral_table = np.maximum.accumulate(np.asarray(spectral))
    if np.any(np.diff(spectral_table) <= 0):
        raise ImagingError(f"the spectral |Q| of {grain} at {pixel_size_mm} mm/px does not grow "
                           f"with the grains' order ({np.round(spectral, 3).tolist()}); the "
                           "grains are too small or too crowded for these patches")
    table = Calibration(tuple(float(s) for s in spectral_table), tuple(orders),
                        frame_noise=tuple(frame_noise))
    errors: dict[str, Any] = {}
    worst = 0.0
    squares = []
    for index, order in enumerate(orders):
        Q11, Q12 = _patch_q(_render(order, n_frames=accuracy_frames,
                                    seed=seed + 1000 + index, **common), patch_px, k_min_cycles)
        average = FrameAverage.of(Q11, Q12)
        calibrated = table.order_of(average.debiased_magnitude())
        error = calibrated - order
        errors[f"{order:g}"] = {"bias": round(float(error.mean()), 4),
                                "rms": round(float(np.sqrt(np.mean(error**2))), 4)}
        worst = max(worst, float(np.abs(error).max()))
        squares.append(error.ravel() ** 2)
    accuracy = {"frames_averaged": accuracy_frames, "patches_per_order": patches**2,
                "rms": round(float(np.sqrt(np.mean(np.concatenate(squares)))), 4),
                "max_abs": round(worst, 4), "per_order": errors}
    conditions = {**common, "k_min_cycles": k_min_cycles, "orders": list(orders),
                  "frames_per_order": n_frames, "seed": seed,
                  "A": "s e e^T + (1 - s) I/3, e in the image plane"}
    return Calibration(table.spectral, table.order, conditions, accuracy, table.frame_noise)


def calibrate_for(frames: np.ndarray, *, grain: str, pixel_size_mm: float, depth_mm: float,
                  patch_px: int = 64, k_min_cycles: float = 2.0, seed: int = 0,
                  flat: np.ndarray | None = None, fps_hz: float | None = None,
                  rotary_diffusion_psi: float = 1.0) -> Calibration:
    """A calibration matched to a stack ``(frames, rows, cols)``: the grain count that gives
    its median attenuation (found by one probe render, attenuation being linear in the
    count) and its median open-beam counts.  With ``fps_hz`` (the stack's frame rate) the
    static table is corrected to flowing grains (:func:`flow_scale`, a training flow of as
    many frames as the stack, on an image of at least 256 px and 4 patches a side, with
    rotary diffusion ``rotary_diffusion_psi``)."""
    frames = np.asarray(frames, dtype=np.float32)
    open_beam = frames.max(axis=0) if flat is None else np.asarray(flat, dtype=np.float32)
    incident = float(np.median(open_beam))
    target = float(np.median(attenuation(frames[: min(len(frames), 5)], open_beam)))
    if not target > 0:
        raise ImagingError("the stack shows no attenuation, so no grain density can be matched "
                           "for the calibration")
    patches, probe = 4, 500
    absorbed = _render(0.0, grain=grain, n_grains=probe, patches=patches, patch_px=patch_px,
                       pixel_size_mm=pixel_size_mm, depth_mm=depth_mm, n_frames=1,
                       seed=seed + 5000, incident_counts=incident)
    per_grain = float(np.mean(absorbed)) / probe
    n_grains = max(1, int(round(target / per_grain)))
    table = calibrate(grain=grain, pixel_size_mm=pixel_size_mm, depth_mm=depth_mm,
                      n_grains=n_grains, patch_px=patch_px, k_min_cycles=k_min_cycles,
                      incident_counts=incident, patches=patches, seed=seed)
    if fps_hz is None:
        return table
    side = max(256, 16 * int(np.ceil(4 * patch_px / 16)))
    return flow_scale(table, fps_hz=fps_hz, shape=(side, side), n_frames=len(frames),
                      rotary_diffusion_psi=rotary_diffusion_psi, seed=seed + 7000)


def grains_per_mm2(calibration: Calibration, grain: str) -> float:
    """The grain density of a calibration's static renders, grains per mm^2 of image:
    ``static_patch_frames`` spreads them over the image and a margin of a grain half-length
    on each side."""
    conditions = calibration.conditions
    side = conditions["patches"] * conditions["patch_px"] * conditions["pixel_size_mm"]
    margin = max(grain_semi_axes(grain))
    return float(conditions["n_grains"]) / (side + 2.0 * margin) ** 2


def flow_scale(calibration: Calibration, *, fps_hz: float, shape: tuple[int, int] = (256, 256),
               n_frames: int = 40, rotary_diffusion_psi: float = 1.0, seed: int = 0,
               step_px: int = 16) -> Calibration:
    """The static table corrected to flowing grains by one scale factor.

    The spectral ``|Q|`` is not a function of the second moment A alone: it depends on the
    whole distribution of the axes (grains tilted out of the image plane project short and
    weigh differently in the spectrum than in A), and grains turned by a flow are
    distributed differently from the static renders' angular central Gaussian at the same A.
    So a training sequence of grains flowing through a kinematic hopper (Jeffery's equation
    with rotary diffusion ``rotary_diffusion_psi``; the bulk moves half a pixel per frame)
    is rendered under the calibration's conditions (grain, pixel size, density, open-beam
    counts, patch size) at the stack's frame rate, measured like a stack, and the scale
    ``c = sum(true order) / sum(static table's order)`` over its nodes (a ratio of sums:
    zero-mean noise in the measured order does not bias it, unlike a least-squares slope)
    multiplies the table's order.  The
    training flow is not the stack being measured: it is another sequence with its own
    seed, geometry and psi.

    Args:
        calibration: the static table (:func:`calibrate`).
        fps_hz: the stack's frame rate (how far grains move between frames).
        shape: the training images ``(rows, cols)``, px.
        n_frames: training frames.
        rotary_diffusion_psi: the training flow's rotary diffusion.
        seed: the training sequence's seed.
        step_px: node spacing of the training measurement (a multiple of the truth's 16-px
            cells, like the patch size).

    Returns:
        The calibration with ``scale`` set and the training recorded in ``conditions``
        (``flow_training``) and ``accuracy`` (``flow``: the mean absolute and rms error of
        the scaled order on the training nodes).
    """
    average, true_order, nodes, training = flow_training(
        calibration, fps_hz=fps_hz, shape=shape, n_frames=n_frames,
        rotary_diffusion_psi=rotary_diffusion_psi, seed=seed, step_px=step_px)
    static = Calibration(calibration.spectral, calibration.order,
                         frame_noise=calibration.frame_noise)
    measured = static.order_of(average.debiased_magnitude())
    if nodes.sum() < 9 or not measured[nodes].sum() > 0:
        raise ImagingError("the calibration's training flow has too few measured nodes to "
                           "fit the flow scale; use a larger training image")
    scale = float(true_order[nodes].sum() / measured[nodes].sum())
    error = np.clip(scale * measured[nodes], 0.0, 1.0) - true_order[nodes]
    accuracy = {**calibration.accuracy,
                "flow": {"scale": round(scale, 4),
                         "mean_abs": round(float(np.abs(error).mean()), 4),
                         "rms": round(float(np.sqrt(np.mean(error**2))), 4),
                         "nodes": int(nodes.sum())}}
    return Calibration(calibration.spectral, calibration.order,
                       {**calibration.conditions, "flow_training": training}, accuracy,
                       calibration.frame_noise, scale)


def flow_training(calibration: Calibration, *, fps_hz: float, shape: tuple[int, int],
                  n_frames: int, rotary_diffusion_psi: float, seed: int, step_px: int = 16
                  ) -> tuple[FrameAverage, np.ndarray, np.ndarray, dict[str, Any]]:
    """The training flow of :func:`flow_scale`, rendered and measured.

    Returns ``(average, true_order, nodes, training)``: the frame-averaged spectral
    components on the training grid, the truth's 2D order there, the nodes that count
    (grains in the truth, material in the images) and what the training was.
    """
    conditions = calibration.conditions
    grain, pixel = str(conditions["grain"]), float(conditions["pixel_size_mm"])
    patch_px, cell_px = int(conditions["patch_px"]), 16
    a, _ = synthetic.grain_semi_axes(grain)
    rows, cols = shape
    spacing = 4.0 * pixel
    # A hopper a little wider than the image, deep enough for the image and the entry margin.
    width = 1.1 * cols * pixel
    nx = int(np.ceil(width / spacing)) + 1
    ny = int(np.ceil((1.2 * rows * pixel + 2.0 * a) / spacing)) + 1
    hopper = kinematic_hopper(width=width, outlet_width=0.15 * width, nx=nx, ny=ny,
                              spacing=spacing, mean_velocity=0.5 * pixel * fps_hz,
                              window=None, name="calibration_flow")
    # The domain the grains fill: the grid's width times the image's height and the entry
    # margin above it (synthesize puts the image's bottom on the domain's bottom).
    area = (nx - 1) * spacing * (rows * pixel + a)
    n_grains = max(1, int(round(grains_per_mm2(calibration, grain) * area)))
    sequence = synthetic.synthesize(
        hopper, grain=grain, n_grains=n_grains, n_frames=n_frames, shape=shape,
        pixel_size_mm=pixel, fps_hz=fps_hz, depth_mm=float(conditions["depth_mm"]), seed=seed,
        cell_px=cell_px, incident_counts=float(conditions["incident_counts"]),
        rotary_diffusion_psi=rotary_diffusion_psi)
    absorbed = attenuation(sequence.frames, sequence.open_beam)
    grid = PatchGrid.covering(shape, patch_px, step_px)
    Q11, Q12 = spectral_q(absorbed, grid,
                          k_min_cycles=float(conditions.get("k_min_cycles", 2.0)))
    average = FrameAverage.of(Q11, Q12)
    on_grid = truth_on_grid(grid, pixel, sequence.truth)
    true_order = ordering_2d(on_grid.A2D)
    material = grid.patches(absorbed.mean(axis=0)).mean(axis=(-2, -1))
    nodes = (on_grid.grains > 0) & (material > 0.25 * np.median(material))
    training = {"hopper_width_mm": round(width, 3), "outlet_width_mm": round(0.15 * width, 3),
                "shape": list(shape), "frames": n_frames, "fps_hz": fps_hz,
                "n_grains": n_grains, "rotary_diffusion_psi": rotary_diffusion_psi,
                "seed": seed, "patch_px": patch_px, "step_px": step_px,
                "nodes": int(nodes.sum())}
    return average, true_order, nodes, training
