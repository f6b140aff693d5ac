"""Velocity from radiographs: image velocimetry with OpenPIV, validated and averaged.

OpenPIV (GPL-3, the optional extra ``imaging``) is called as a library, never copied: its
multipass window-deformation PIV (``openpiv.windef``: a first pass, then passes with
deformed windows of decreasing size) gives one displacement field per frame pair.  What
this module adds:

- **Validation from the data's own distribution.**  On raw radiographs the correlation
  peak-to-peak ratio sits near 1, so a fixed signal-to-noise threshold (OpenPIV's 1.05 or
  1.3) flags almost everything.  A vector is flagged when its signal-to-noise (the last
  pass's peak-to-mean ratio, judged in logs) is far in the lower tail of the pair's own
  distribution, or when it departs from the median of its neighbours by far more than is
  typical for the pair (the normalised median test, never below the classic 2), both cut
  at ``median +- k * 1.4826 * MAD`` of the pair's values.
- **Outlier replacement** by the mean of valid neighbours, repeated until filled.
- **Ensemble averaging** over frame pairs of the validated vectors, with their scatter: the
  noise of the mean per node.
- **A frame gap per region.**  Window deformation fails where displacements exceed about
  8 px, and slow regions have displacements far below a pixel at a gap of one frame, so a
  pilot at gap 1 measures the local displacement and each node takes the gap that brings it
  near ``target_px`` (a quarter of the final window by default).

Units: displacements in px, rows down (positive v is towards larger row indices, the
scene's downward +y), columns to the right.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.ndimage
from scipy.interpolate import RegularGridInterpolator

from orientflow.imaging.stack import ImagingError

ROBUST_SIGMA = 1.4826  # MAD -> standard deviation for a normal distribution
MEDIAN_FLOOR = 2.0


def _openpiv() -> Any:
    try:
        from openpiv import windef
    except ImportError:
        raise ImagingError("velocimetry needs OpenPIV; install the extra with "
                           "pip install 'orientflow[imaging]'") from None
    return windef


@dataclass(frozen=True)
class PIVSettings:
    """The velocimetry's settings.

    ``windows``: interrogation window per pass, px (each at most half the previous);
    ``overlap``: overlap as a fraction of the window; ``sig2noise_k`` and ``median_k``: how
    many robust standard deviations below (signal-to-noise) or above (normalised median
    residual) the pair's median flag a vector; ``target_px``: the displacement a frame gap
    aims for (default a quarter of the last window); ``max_gap``: the largest frame gap;
    ``pairs_per_gap``: frame pairs averaged at each gap; ``pilot_pairs``: pairs of the gap-1
    pilot.
    """

    windows: tuple[int, ...] = (64, 32, 16)
    overlap: float = 0.5
    sig2noise_k: float = 3.0
    median_k: float = 4.0
    target_px: float | None = None
    max_gap: int = 16
    pairs_per_gap: int = 8
    pilot_pairs: int = 4

    @property
    def target(self) -> float:
        return self.target_px if self.target_px is not None else 0.25 * self.windows[-1]


@dataclass(frozen=True)
class PairField:
    """One pair's displacement field on the PIV grid (px), before ensemble averaging.

    ``rows_px, cols_px``: window centres ``(n_rows,), (n_cols,)``; ``u, v``: ``(n_rows,
    n_cols)`` px, rows down; ``valid``: vectors that passed validation; ``sig2noise``.
    """

    rows_px: np.ndarray
    cols_px: np.ndarray
    u: np.ndarray
    v: np.ndarray
    sig2noise: np.ndarray
    valid: np.ndarray


def _windef_settings(windef: Any, piv: PIVSettings) -> Any:
    settings = windef.PIVSettings()
    settings.windowsizes = tuple(piv.windows)
    settings.overlap = tuple(int(round(piv.overlap * w)) for w in piv.windows)
    settings.num_iterations = len(piv.windows)
    # Validation and replacement are ours (thresholds from the data); OpenPIV's fixed ones
    # would flag almost every vector of a radiograph.
    settings.validation_first_pass = False
    settings.sig2noise_validate = False
    settings.median_threshold = np.inf
    settings.std_threshold = np.inf
    settings.min_max_u_disp = (-np.inf, np.inf)
    settings.min_max_v_disp = (-np.inf, np.inf)
    settings.replace_vectors = False
    settings.smoothn = False
    settings.show_all_plots = False
    settings.show_plot = False
    settings.save_plot = False
    settings.scale_plot = 1
    return settings


def _robust_cut(values: np.ndarray, k: float, side: str) -> float:
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return np.inf if side == "upper" else -np.inf
    median = float(np.median(finite))
    spread = ROBUST_SIGMA * float(np.median(np.abs(finite - median)))
    return median + k * spread if side == "upper" else median - k * spread


def median_residual(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The normalised median residual of each vector (Westerweel and Scarano's test) over
    its 3x3 neighbourhood, ``(n_rows, n_cols)``: the distance to the neighbours' median over
    their median distance to it (plus 0.1 px for sub-pixel noise)."""
    residual = np.zeros(u.shape)
    for component in (u, v):
        padded = np.pad(component, 1, mode="edge")
        stack = np.stack([padded[i:i + u.shape[0], j:j + u.shape[1]]
                          for i in range(3) for j in range(3) if (i, j) != (1, 1)])
        median = np.median(stack, axis=0)
        spread = np.median(np.abs(stack - median), axis=0)
        residual += (np.abs(component - median) / (spread + 0.1)) ** 2
    return np.sqrt(residual)


def validate(u: np.ndarray, v: np.ndarray, sig2noise: np.ndarray, piv: PIVSettings
             ) -> tuple[np.ndarray, dict[str, float]]:
    """Vectors that pass both tests, ``(n_rows, n_cols)`` bool, and the thresholds used."""
    # The peak-to-mean ratio spreads over decades: its distribution is judged in logs.
    positive = sig2noise[sig2noise > 0]
    s2n_cut = float(np.exp(_robust_cut(np.log(positive), piv.sig2noise_k, "lower")))
    residual = median_residual(u, v)
    # Below 2 (the classic threshold of the normalised median test) a vector is never
    # flagged: on a clean field the residuals' spread is tiny and its tail would cut valid
    # vectors.
    residual_cut = max(MEDIAN_FLOOR, _robust_cut(residual, piv.median_k, "upper"))
    # OpenPIV reports 0 where it finds no peak (or one on the correlation's border).
    valid = (np.isfinite(u) & np.isfinite(v) & (sig2noise > 0) & (sig2noise >= s2n_cut)
             & (residual <= residual_cut))
    return valid, {"sig2noise_min": s2n_cut, "median_residual_max": residual_cut}


def replace_outliers(field_values: np.ndarray, valid: np.ndarray,
                     max_iterations: int = 50) -> np.ndarray:
    """``field_values`` with invalid entries replaced by the mean of valid 3x3 neighbours,
    repeated until all are filled (a constant field if nothing is valid)."""
    filled = np.where(valid, field_values, 0.0)
    known = valid.astype(float)
    kernel = np.ones((3, 3))
    for _ in range(max_iterations):
        if known.all():
            break
        total = scipy.ndimage.convolve(filled * known, kernel, mode="nearest")
        count = scipy.ndimage.convolve(known, kernel, mode="nearest")
        grow = (known == 0) & (count > 0)
        filled = np.where(grow, total / np.maximum(count, 1), filled)
        known = np.where(grow, 1.0, known)
    return np.where(known > 0, filled, 0.0)


def pair_displacement(frame_a: np.ndarray, frame_b: np.ndarray, piv: PIVSettings
                      ) -> tuple[PairField, dict[str, float]]:
    """The validated displacement field from ``frame_a`` to ``frame_b`` (both ``(rows,
    cols)``), px, rows down.

    OpenPIV's passes (``first_pass``, then ``multipass_img_deform``) run with its own
    validation switched off; a last pass of the smallest window on both images deformed
    symmetrically by the field so far gives the residual displacement and the
    signal-to-noise (peak to mean) that OpenPIV's multipass does not return.
    """
    windef = _openpiv()
    settings = _windef_settings(windef, piv)
    # Scaled to unit contrast: OpenPIV reports no signal (signal-to-noise 0) where the
    # correlation peak is below 1e-3 in absolute terms, which faint images reach.
    a = np.asarray(frame_a, dtype=np.float64)
    b = np.asarray(frame_b, dtype=np.float64)
    level, contrast = 0.5 * (a.mean() + b.mean()), 0.5 * (a.std() + b.std())
    contrast = contrast if contrast > 0 else 1.0
    a, b = (a - level) / contrast, (b - level) / contrast
    x, y, u, v, _ = windef.first_pass(a, b, settings)
    for iteration in range(1, len(piv.windows)):
        # A window without a correlation peak comes back NaN; the next pass's predictor
        # must be finite everywhere, so such vectors take their neighbours' mean.
        u, v = _finite(u, v)
        x, y, u, v, _, _ = windef.multipass_img_deform(
            a, b, iteration, x, y, np.ma.masked_array(u, mask=False),
            np.ma.masked_array(v, mask=False), settings)
    rows_px, cols_px = np.asarray(y, dtype=float)[:, 0], np.asarray(x, dtype=float)[0, :]
    u = np.ma.filled(u, np.nan).astype(float)
    v = np.ma.filled(v, np.nan).astype(float)
    # OpenPIV's windef gives v positive towards increasing rows (down) before any
    # coordinate transform: the scene's convention already.
    du, dv, sig2noise = _checking_pass(a, b, rows_px, cols_px, *_finite(u, v), piv)
    u, v = u + du, v + dv
    valid, thresholds = validate(u, v, sig2noise, piv)
    return PairField(rows_px, cols_px, u, v, sig2noise, valid), thresholds


def _finite(u: Any, v: Any) -> tuple[np.ndarray, np.ndarray]:
    u = np.ma.filled(u, np.nan).astype(float)
    v = np.ma.filled(v, np.nan).astype(float)
    finite = np.isfinite(u) & np.isfinite(v)
    return replace_outliers(u, finite), replace_outliers(v, finite)


def _checking_pass(a: np.ndarray, b: np.ndarray, rows_px: np.ndarray, cols_px: np.ndarray,
                   u: np.ndarray, v: np.ndarray, piv: PIVSettings
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Residual displacement and signal-to-noise of the smallest window after deforming
    ``a`` back and ``b`` forward by half the field each (bilinear field, cubic images)."""
    from openpiv.pyprocess import extended_search_area_piv, get_field_shape

    window = piv.windows[-1]
    overlap = int(round(piv.overlap * window))
    rows, cols = np.arange(a.shape[0], dtype=float), np.arange(a.shape[1], dtype=float)
    R, C = np.meshgrid(rows, cols, indexing="ij")
    points = np.stack([np.clip(R, rows_px[0], rows_px[-1]),
                       np.clip(C, cols_px[0], cols_px[-1])], axis=-1)
    dense_u = RegularGridInterpolator((rows_px, cols_px), u)(points)
    dense_v = RegularGridInterpolator((rows_px, cols_px), v)(points)
    a_back = scipy.ndimage.map_coordinates(a, [R - 0.5 * dense_v, C - 0.5 * dense_u],
                                           order=3, mode="nearest")
    b_forward = scipy.ndimage.map_coordinates(b, [R + 0.5 * dense_v, C + 0.5 * dense_u],
                                              order=3, mode="nearest")
    du, dv, sig2noise = extended_search_area_piv(
        a_back, b_forward, window_size=window, overlap=overlap, search_area_size=window,
        sig2noise_method="peak2mean", width=2, subpixel_method="gaussian",
        correlation_method="circular", use_vectorized=True)
    shape = tuple(get_field_shape(a.shape, window, overlap))
    return (np.reshape(du, shape).astype(float), np.reshape(dv, shape).astype(float),
            np.reshape(sig2noise, shape).astype(float))


@dataclass(frozen=True)
class EnsembleField:
    """Displacement per frame (px/frame) averaged over frame pairs, on the PIV grid.

    ``u, v``: ``(n_rows, n_cols)`` px per frame, rows down; ``standard_error``: the noise
    of the mean speed, px per frame; ``gap``: the frame gap each node's value came from;
    ``valid_fraction``: the share of pairs whose vector passed validation.
    """

    rows_px: np.ndarray
    cols_px: np.ndarray
    u: np.ndarray
    v: np.ndarray
    standard_error: np.ndarray
    gap: np.ndarray
    valid_fraction: np.ndarray
    report: dict[str, Any] = field(default_factory=dict)


def _pair_starts(n_frames: int, gap: int, n_pairs: int) -> np.ndarray:
    last = n_frames - 1 - gap
    if last < 0:
        return np.zeros(0, dtype=int)
    return np.unique(np.linspace(0, last, min(n_pairs, last + 1)).round().astype(int))


def ensemble_at_gap(frames: np.ndarray, gap: int, piv: PIVSettings, n_pairs: int
                    ) -> tuple[PairField, np.ndarray, np.ndarray, list[dict[str, float]]]:
    """Pairs ``(t, t + gap)`` spread over the stack, validated and averaged.

    Returns the mean field (px per ``gap`` frames, invalid vectors left out and filled
    where no pair was valid), the per-node standard error of the mean speed, the valid
    fraction, and each pair's thresholds.
    """
    fields, thresholds = [], []
    for start in _pair_starts(frames.shape[0], gap, n_pairs):
        pair, used = pair_displacement(frames[start], frames[start + gap], piv)
        fields.append(pair)
        thresholds.append(used)
    if not fields:
        raise ImagingError(f"a frame gap of {gap} needs more than {frames.shape[0]} frames")
    valid = np.stack([f.valid for f in fields])
    u = np.stack([np.where(f.valid, f.u, np.nan) for f in fields])
    v = np.stack([np.where(f.valid, f.v, np.nan) for f in fields])
    count = valid.sum(axis=0)
    with np.errstate(invalid="ignore"), np.testing.suppress_warnings() as sup:
        sup.filter(RuntimeWarning)
        mean_u, mean_v = np.nanmean(u, axis=0), np.nanmean(v, axis=0)
        spread = np.sqrt(np.nanvar(u, axis=0) + np.nanvar(v, axis=0))
    have = count > 0
    mean_u, mean_v = replace_outliers(mean_u, have), replace_outliers(mean_v, have)
    error = np.where(count > 1, spread / np.sqrt(np.maximum(count, 1)), np.nan)
    typical = np.nanmedian(error) if np.isfinite(error).any() else 0.0
    error = np.where(np.isfinite(error), error, typical)
    first = fields[0]
    mean = PairField(first.rows_px, first.cols_px, mean_u, mean_v, first.sig2noise, have)
    return mean, error, count / len(fields), thresholds


def measure_velocity(frames: np.ndarray, piv: PIVSettings | None = None,
                     frame_gap: int | None = None) -> EnsembleField:
    """Displacement per frame on the PIV grid, with a frame gap per region.

    Args:
        frames: ``(frames, rows, cols)`` images with grains bright (the attenuation).
        piv: settings (default :class:`PIVSettings`).
        frame_gap: one gap for every node; default: chosen per node from a gap-1 pilot so
            the displacement is near ``piv.target`` px.

    Returns:
        :class:`EnsembleField` in px per frame.
    """
    piv = piv or PIVSettings()
    frames = np.asarray(frames, dtype=np.float32)
    if frames.shape[0] < 2:
        raise ImagingError("velocimetry needs at least two frames")
    largest = max(1, min(piv.max_gap, frames.shape[0] - 1))
    if frame_gap is not None:
        if not 1 <= frame_gap <= frames.shape[0] - 1:
            raise ImagingError(f"frame gap {frame_gap} must be between 1 and the number of "
                               f"frames minus one ({frames.shape[0] - 1})")
        gaps = [frame_gap]
        pilot = None
    else:
        pilot, pilot_error, _, _ = ensemble_at_gap(frames, 1, piv, piv.pilot_pairs)
        speed = np.hypot(pilot.u, pilot.v)
        ideal = piv.target / np.maximum(speed, 1e-3)
        powers = [g for g in (2 ** k for k in range(12)) if g <= largest]
        assigned = np.array(powers)[np.clip(np.searchsorted(powers, ideal, side="right") - 1,
                                            0, len(powers) - 1)]
        gaps = sorted(set(int(g) for g in np.unique(assigned)))
    per_gap: dict[int, tuple[PairField, np.ndarray, np.ndarray, list[dict[str, float]]]] = {}
    for gap in gaps:
        if gap == 1 and pilot is not None and piv.pairs_per_gap <= piv.pilot_pairs:
            per_gap[1] = (pilot, pilot_error, pilot.valid.astype(float), [])
        else:
            per_gap[gap] = ensemble_at_gap(frames, gap, piv, piv.pairs_per_gap)
    reference = per_gap[gaps[0]][0]
    gap_map = (np.full(reference.u.shape, gaps[0]) if pilot is None else assigned)
    u = np.zeros(reference.u.shape)
    v = np.zeros(reference.u.shape)
    error = np.zeros(reference.u.shape)
    valid_fraction = np.zeros(reference.u.shape)
    for gap, (mean, gap_error, fraction, _) in per_gap.items():
        here = gap_map == gap
        u[here] = mean.u[here] / gap
        v[here] = mean.v[here] / gap
        error[here] = gap_error[here] / gap
        valid_fraction[here] = fraction[here]
    cuts = [c for _, _, _, used in per_gap.values() for c in used]
    report = {
        "windows_px": list(piv.windows), "overlap": piv.overlap,
        "frame_gaps": [int(g) for g in gaps], "target_px": piv.target,
        "pairs_per_gap": {int(g): int(len(_pair_starts(frames.shape[0], g, piv.pairs_per_gap)))
                          for g in gaps},
        "validation": {"rule": "median +- k * 1.4826 MAD of each pair's values",
                       "sig2noise_k": piv.sig2noise_k, "median_k": piv.median_k,
                       "sig2noise_min_median": float(np.median([c["sig2noise_min"]
                                                                for c in cuts]))
                       if cuts else None,
                       "median_residual_max_median": float(np.median(
                           [c["median_residual_max"] for c in cuts])) if cuts else None},
        "valid_fraction_mean": float(valid_fraction.mean()),
    }
    return EnsembleField(reference.rows_px, reference.cols_px, u, v, error, gap_map,
                         valid_fraction, report)
