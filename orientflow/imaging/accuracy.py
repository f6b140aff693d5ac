"""How close a measured scene is to a synthetic sequence's truth.

Used by the end-to-end benchmark and tests: a :class:`~orientflow.imaging.measure.Measurement`
of frames from :func:`orientflow.imaging.synthetic.synthesize` is compared, node by node,
with the truth stored beside the frames:

- **velocity**: the rms of the vector error ``|u_measured - u_true|`` over the flowing nodes
  (true speed above 5 % of the largest) inside the scene's proposed window (which stops
  ``outlet_margin`` rows above the image's bottom, where the outlet is), relative to the
  largest true speed over those nodes;
- **angle**: the mean axial difference (radians) between the measured principal axis turned
  to the grains' symmetry axis and the truth's, over measured nodes where the truth's 2D
  order exceeds 0.2;
- **|Q|**: the mean and rms of ``|Q_measured|_F - order_true`` over measured nodes.

The truth of a patch is the mean of the truth cells it covers, weighted by their grain
counts and by the squared Hann window the spectrum applies (averaged over each cell), so the
patch grid must be aligned with the truth's cells (``step``, ``size`` and the patch origin
multiples of ``cell_px``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.interpolate import RegularGridInterpolator

from orientflow.imaging.orientation import PatchGrid
from orientflow.imaging.stack import ImagingError
from orientflow.projections import (
    ordering_2d,
    principal_angle,
    project_2d,
    to_symmetry_axis,
    visual_form,
    wrap_axial,
)

FLOWING_SHARE = 0.05
ORDERED = 0.2


@dataclass(frozen=True)
class TruthOnNodes:
    """The truth on a measured scene's nodes, all ``(ny, nx)`` (``A`` ``(ny, nx, 3, 3)``, its
    projection ``A2D`` ``(ny, nx, 2, 2)``; NaN where no grain was seen)."""

    u_mm_s: np.ndarray
    v_mm_s: np.ndarray
    A: np.ndarray
    A2D: np.ndarray
    grains: np.ndarray


def truth_on_grid(grid: PatchGrid, pixel_size_mm: float, truth: Any) -> TruthOnNodes:
    """The truth (a :class:`~orientflow.imaging.synthetic.RadiographTruth`) on every patch of
    ``grid`` (``(n_rows, n_cols)`` fields; pixel size in mm)."""
    cell = int(truth.cell_px)
    if grid.step % cell or grid.size % cell or grid.row0 % cell or grid.col0 % cell:
        raise ImagingError(f"patches (size {grid.size}, step {grid.step}, origin {grid.row0}, "
                           f"{grid.col0} px) are not aligned with the truth's {cell}-px cells")
    counts = np.nan_to_num(truth.grains_per_cell.astype(float))
    weighted = np.nan_to_num(truth.A) * counts[..., None, None]
    per = grid.size // cell
    n_rows, n_cols = grid.n_rows, grid.n_cols
    A_sum = np.zeros((n_rows, n_cols, 3, 3))
    count_sum = np.zeros((n_rows, n_cols))
    r_first = grid.row0 // cell + np.arange(n_rows) * (grid.step // cell)
    c_first = grid.col0 // cell + np.arange(n_cols) * (grid.step // cell)
    # Cells weighted as the spectrum weights the patch's pixels: by the squared Hann window.
    hann = np.hanning(grid.size + 2)[1:-1] ** 2
    cell_weight = hann.reshape(per, cell).mean(axis=1)
    cell_weight = cell_weight / cell_weight.max()
    for dr in range(per):
        for dc in range(per):
            rr = np.clip(r_first + dr, 0, counts.shape[0] - 1)
            cc = np.clip(c_first + dc, 0, counts.shape[1] - 1)
            weight = cell_weight[dr] * cell_weight[dc]
            A_sum += weight * weighted[rr[:, None], cc[None, :]]
            count_sum += weight * counts[rr[:, None], cc[None, :]]
    with np.errstate(invalid="ignore", divide="ignore"):
        A = A_sum / count_sum[..., None, None]
    rows_px, cols_px = grid.centres_px()
    points = np.stack(np.meshgrid(
        np.clip(rows_px * pixel_size_mm, truth.y_mm[0], truth.y_mm[-1]),
        np.clip(cols_px * pixel_size_mm, truth.x_mm[0], truth.x_mm[-1]), indexing="ij"), axis=-1)
    u = RegularGridInterpolator((truth.y_mm, truth.x_mm), truth.u_mm_s)(points)
    v = RegularGridInterpolator((truth.y_mm, truth.x_mm), truth.v_mm_s)(points)
    return TruthOnNodes(u, v, A, project_2d(A), count_sum)


def truth_on_nodes(measurement: Any, truth: Any) -> TruthOnNodes:
    """The truth (a :class:`~orientflow.imaging.synthetic.RadiographTruth`) on the nodes
    of ``measurement`` (a :class:`~orientflow.imaging.measure.Measurement`)."""
    on_grid = truth_on_grid(measurement.grid, float(measurement.scene.provenance["pixel_size_mm"]),
                            truth)
    rows = slice(measurement.first_row, None)
    return TruthOnNodes(on_grid.u_mm_s[rows], on_grid.v_mm_s[rows], on_grid.A[rows],
                        on_grid.A2D[rows], on_grid.grains[rows])


def accuracy(measurement: Any, truth: Any) -> dict[str, float]:
    """Velocity, angle and |Q| errors of a measurement against the truth (see the module
    docstring); also the node counts each average is over."""
    scene = measurement.scene
    on_nodes = truth_on_nodes(measurement, truth)
    measured = (np.ones(scene.shape, dtype=bool) if scene.measurement_valid is None
                else np.asarray(scene.measurement_valid, dtype=bool))
    measured &= on_nodes.grains > 0
    r0, r1, c0, c1 = scene.window or (0, scene.shape[0], 0, scene.shape[1])
    in_window = np.zeros(scene.shape, dtype=bool)
    in_window[r0:r1, c0:c1] = True
    speed = np.hypot(on_nodes.u_mm_s, on_nodes.v_mm_s)
    flowing = in_window & (speed > FLOWING_SHARE * speed[in_window].max())
    max_speed = float(speed[flowing].max())
    error = np.hypot(scene.u - on_nodes.u_mm_s, scene.v - on_nodes.v_mm_s)[flowing]

    T_measured = visual_form(to_symmetry_axis(scene.measurement, scene.r_g, "spectral"))
    order_true = ordering_2d(on_nodes.A2D)
    ordered = measured & (order_true > ORDERED)
    angle_error = np.abs(wrap_axial(principal_angle(T_measured) - principal_angle(on_nodes.A2D)))
    magnitude_error = (ordering_2d(T_measured) - order_true)[measured]
    return {
        "velocity_rms_over_max_speed": float(np.sqrt(np.mean(error**2)) / max_speed),
        "velocity_nodes": int(flowing.sum()), "max_speed_mm_s": max_speed,
        "angle_mean_abs_rad": float(angle_error[ordered].mean()) if ordered.any() else np.nan,
        "angle_nodes": int(ordered.sum()),
        "order_mean_error": float(magnitude_error.mean()),
        "order_mean_abs_error": float(np.abs(magnitude_error).mean()),
        "order_rms_error": float(np.sqrt(np.mean(magnitude_error**2))),
        "order_nodes": int(measured.sum()),
        "true_order_mean": float(order_true[measured].mean()),
    }
