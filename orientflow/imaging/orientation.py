"""Orientation from radiographs: the spectral structure tensor of image patches.

Each patch of the attenuation image ``a = -log(I / I_flat)`` has its mean removed, is
multiplied by a 2-D Hann window and Fourier transformed (``scipy.fft.rfft2``, all patches of
a frame in one call).  Its power spectrum ``P(k)`` weighted by ``k k^T / |k|^2`` over the band
``k_min <= |k| <= 1/2`` cycles per pixel gives a 2x2 tensor ``T`` of trace 1, and
``Q = sqrt(2) (T - I/2)``: Q11 and Q12 per patch.  Elongated grains put their power across
their long axis, so the principal axis of ``T`` is **perpendicular** to the grains' long axes:
the scene's ``measurement_convention`` is ``"spectral"``.

Axes: ``x`` along columns (right), ``y`` along rows (down), the scene's frame; angles follow
:func:`orientflow.projections.principal_angle`.

Components are averaged over frames (never magnitudes: a magnitude's noise does not average
out), and the scatter over frames is kept as the measurement's noise.  The spectral
``|Q|`` is not the grains' order (perfectly aligned rice reads about half); a
:class:`Calibration` maps it to the order of the grains' 2D second moment.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import scipy.fft

from orientflow.imaging.stack import ImagingError

SQRT2 = float(np.sqrt(2.0))
MIN_ORDER = 1e-3  # calibrated |Q| floor: keeps a noisy node's direction


@dataclass(frozen=True)
class PatchGrid:
    """Square patches of ``size`` px whose top-left corners step by ``step`` px.

    ``row0, col0``: the first patch's top-left pixel; ``n_rows, n_cols``: patches along each
    axis.  Patch centres are at pixel ``row0 + i step + (size - 1) / 2`` (and the same for
    columns), so in mm ``y = pixel_size * that`` (rows down) and likewise ``x``.
    """

    size: int
    step: int
    row0: int
    col0: int
    n_rows: int
    n_cols: int

    @classmethod
    def covering(cls, shape: tuple[int, int], size: int, step: int,
                 roi: tuple[int, int, int, int] | None = None) -> PatchGrid:
        """The patches that fit in ``roi = (row_start, row_stop, col_start, col_stop)``
        (0-based, stop excluded; default the whole ``(rows, cols)`` image)."""
        r0, r1, c0, c1 = roi if roi is not None else (0, shape[0], 0, shape[1])
        if r0 >= r1 or c0 >= c1:
            raise ImagingError(f"region of interest {roi} is empty: each start (R0, C0) must "
                               "be less than its stop (R1, C1)")
        if not (0 <= r0 < r1 <= shape[0] and 0 <= c0 < c1 <= shape[1]):
            raise ImagingError(f"region of interest {roi} is not inside the {shape[0]} x "
                               f"{shape[1]} image")
        if size < 8 or step < 1:
            raise ImagingError(f"patch size must be at least 8 px and step at least 1 px, got "
                               f"{size} and {step}")
        n_rows, n_cols = (r1 - r0 - size) // step + 1, (c1 - c0 - size) // step + 1
        if n_rows < 3 or n_cols < 3:
            raise ImagingError(f"a {r1 - r0} x {c1 - c0} px region holds fewer than 3 x 3 "
                               f"patches of {size} px at step {step}; use smaller patches")
        return cls(size, step, r0, c0, n_rows, n_cols)

    def centres_px(self) -> tuple[np.ndarray, np.ndarray]:
        """Patch-centre pixel coordinates ``(rows (n_rows,), cols (n_cols,))``."""
        half = 0.5 * (self.size - 1)
        return (self.row0 + self.step * np.arange(self.n_rows) + half,
                self.col0 + self.step * np.arange(self.n_cols) + half)

    def patches(self, image: np.ndarray) -> np.ndarray:
        """A view of the patches of ``image`` ``(..., rows, cols)``:
        ``(..., n_rows, n_cols, size, size)``."""
        view = np.lib.stride_tricks.sliding_window_view(image, (self.size, self.size),
                                                        axis=(-2, -1))
        return view[..., self.row0:self.row0 + self.step * (self.n_rows - 1) + 1:self.step,
                    self.col0:self.col0 + self.step * (self.n_cols - 1) + 1:self.step, :, :]

    def coverage(self, mask: np.ndarray) -> np.ndarray:
        """The fraction of each patch where ``mask`` (rows, cols) is True, ``(n_rows, n_cols)``."""
        return self.patches(np.asarray(mask, dtype=np.float32)).mean(axis=(-2, -1))


def _spectral_weights(size: int, k_min: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``kx^2/k^2, ky^2/k^2, kx ky/k^2`` on ``rfft2``'s half plane, zero outside the band,
    each ``(size, size // 2 + 1)``; interior columns count twice (the other half plane)."""
    ky = scipy.fft.fftfreq(size)[:, None]
    kx = scipy.fft.rfftfreq(size)[None, :]
    k2 = kx**2 + ky**2
    band = (k2 >= k_min**2) & (k2 <= 0.25)
    twice = np.where((kx == 0) | (kx == 0.5), 1.0, 2.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        weight = np.where(band, twice / k2, 0.0)
    return ((weight * kx**2).astype(np.float32), (weight * ky**2).astype(np.float32),
            (weight * kx * ky).astype(np.float32))


def spectral_q(attenuation: np.ndarray, grid: PatchGrid, *, k_min_cycles: float = 2.0,
               chunk: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Q11 and Q12 of every patch of every frame (spectral convention).

    Args:
        attenuation: ``(frames, rows, cols)`` attenuation images.
        grid: the patches.
        k_min_cycles: the band's lower edge in cycles per patch (2 leaves out the mean and
            the window's leakage of gradients across the patch).
        chunk: frames transformed at once (memory: ``chunk * n_patches * size^2`` floats).

    Returns:
        ``(Q11, Q12)``, each ``(frames, n_rows, n_cols)``.
    """
    size = grid.size
    hann = np.hanning(size + 2)[1:-1].astype(np.float32)
    window = np.outer(hann, hann)
    weights = np.stack([w.ravel() for w in _spectral_weights(size, k_min_cycles / size)], -1)
    n_frames = attenuation.shape[0]
    Q11 = np.empty((n_frames, grid.n_rows, grid.n_cols))
    Q12 = np.empty_like(Q11)
    for start in range(0, n_frames, chunk):
        patches = grid.patches(np.asarray(attenuation[start:start + chunk], dtype=np.float32))
        centred = patches - patches.mean(axis=(-2, -1), keepdims=True)
        spectrum = scipy.fft.rfft2(centred * window, axes=(-2, -1), workers=1)
        power = (spectrum.real**2 + spectrum.imag**2).reshape(*spectrum.shape[:-2], -1)
        txx, tyy, txy = np.moveaxis(power @ weights, -1, 0)
        trace = np.maximum(txx + tyy, np.finfo(np.float32).tiny)
        Q11[start:start + chunk] = (txx - tyy) / (SQRT2 * trace)
        Q12[start:start + chunk] = SQRT2 * txy / trace
    return Q11, Q12


@dataclass(frozen=True)
class FrameAverage:
    """Q components averaged over frames, with their scatter (all ``(n_rows, n_cols)``).

    ``Q11, Q12``: the means; ``scatter11, scatter12``: the standard deviations over frames;
    ``n_frames``: frames averaged.  ``standard_error`` is the noise of the means when frames
    are independent views of the grains (flowing grains, frames a grain size apart or more).
    """

    Q11: np.ndarray
    Q12: np.ndarray
    scatter11: np.ndarray
    scatter12: np.ndarray
    n_frames: int

    @classmethod
    def of(cls, Q11: np.ndarray, Q12: np.ndarray) -> FrameAverage:
        """The average of per-frame ``(frames, n_rows, n_cols)`` components."""
        n = Q11.shape[0]
        ddof = 1 if n > 1 else 0
        return cls(Q11.mean(axis=0), Q12.mean(axis=0), Q11.std(axis=0, ddof=ddof),
                   Q12.std(axis=0, ddof=ddof), n)

    @property
    def magnitude(self) -> np.ndarray:
        """``|Q|_F = sqrt(2 (Q11^2 + Q12^2))`` of the means."""
        return SQRT2 * np.hypot(self.Q11, self.Q12)

    @property
    def scatter(self) -> np.ndarray:
        """The mean square scatter of Q over frames in ``|Q|_F`` units,
        ``2 (s11^2 + s12^2)``."""
        return 2.0 * (self.scatter11**2 + self.scatter12**2)

    @property
    def standard_error(self) -> np.ndarray:
        """The noise of ``|Q|_F`` of the means if frames are independent,
        ``sqrt(2 (s11^2 + s12^2) / n)``."""
        return np.sqrt(self.scatter / self.n_frames)

    def mean_square_error(self, frame_noise: np.ndarray | None = None) -> np.ndarray:
        """The mean square noise of the means (``|Q|_F`` units), ``(n_rows, n_cols)``.

        Without ``frame_noise`` the frames are taken as independent (``scatter / n``).  With
        it (the mean square noise of one frame's Q, from a calibration) frames may be
        correlated, as in slowly flowing regions where grains barely move between frames:
        for equally correlated frames the scatter over frames is ``frame_noise (1 - rho)``
        and the mean's noise ``frame_noise (1 + (n - 1) rho) / n``, so the mean's noise is
        ``frame_noise - scatter (n - 1) / n``, between ``frame_noise / n`` (independent
        frames) and ``frame_noise`` (identical frames).
        """
        if frame_noise is None:
            return self.scatter / self.n_frames
        n = self.n_frames
        return np.clip(frame_noise - self.scatter * (n - 1) / n, frame_noise / n, frame_noise)

    def debiased_magnitude(self, frame_noise: np.ndarray | None = None) -> np.ndarray:
        """``|Q|_F`` with the noise's mean square taken out (see :meth:`mean_square_error`):
        a noisy isotropic patch reads about 0, not the noise level."""
        return np.sqrt(np.maximum(self.magnitude**2 - self.mean_square_error(frame_noise), 0.0))


@dataclass(frozen=True)
class Calibration:
    """The map from spectral ``|Q|`` (debiased) to the grains' 2D order ``|Q|_F``.

    ``spectral`` and ``order`` are increasing tables (linear interpolation between them,
    constant beyond); ``conditions`` records what it was measured for (grain, pixel size,
    depth, patch size, grains) and ``accuracy`` how well it recovers known orders.
    ``scale`` multiplies the table's order: the correction from static grains to flowing
    ones (:func:`orientflow.imaging.calibration.flow_scale`; 1 for the static table alone).
    """

    spectral: tuple[float, ...]
    order: tuple[float, ...]
    conditions: dict[str, Any] = field(default_factory=dict)
    accuracy: dict[str, Any] = field(default_factory=dict)
    frame_noise: tuple[float, ...] | None = None
    scale: float = 1.0

    def __post_init__(self) -> None:
        spectral, order = np.asarray(self.spectral), np.asarray(self.order)
        if (spectral.shape != order.shape or spectral.size < 2
                or np.any(np.diff(spectral) <= 0) or np.any(np.diff(order) < 0)
                or (self.frame_noise is not None and len(self.frame_noise) != spectral.size)):
            raise ImagingError("a calibration needs at least two points with spectral |Q| "
                               "increasing and order not decreasing (and one frame noise "
                               "per point, if any)")
        if not (np.isfinite(self.scale) and self.scale > 0):
            raise ImagingError(f"a calibration's scale must be a positive number, got "
                               f"{self.scale!r}")

    def frame_noise_at(self, spectral_magnitude: np.ndarray) -> np.ndarray | None:
        """One frame's mean square noise of Q (``|Q|_F`` units) at a spectral ``|Q|_F``, or
        None if the calibration has none."""
        if self.frame_noise is None:
            return None
        return np.interp(spectral_magnitude, self.spectral, self.frame_noise)

    def order_of(self, spectral_magnitude: np.ndarray) -> np.ndarray:
        """The grains' order for a debiased spectral ``|Q|_F``, same shape, in [0, 1]."""
        return np.clip(self.scale * np.interp(spectral_magnitude, self.spectral, self.order),
                       0.0, 1.0)

    def apply(self, average: FrameAverage) -> tuple[np.ndarray, np.ndarray]:
        """Calibrated ``(Q11, Q12)`` (spectral convention): the mean's direction with the
        calibrated magnitude."""
        magnitude = average.magnitude
        # Debiased as if frames were independent: the correction for correlated frames
        # (mean_square_error with frame_noise) over-corrects on the synthetic hopper
        # (benchmarks/imaging_end_to_end.py: mean |error| 0.132 against 0.110, docs/imaging.md).
        target = self.order_of(average.debiased_magnitude())
        # Where the noise swallows the order the direction is still the best guess: kept, at
        # a magnitude too small to matter (a zero tensor would have no angle at all).
        target = np.maximum(target, MIN_ORDER)
        with np.errstate(invalid="ignore", divide="ignore"):
            scale = np.where(magnitude > 0, target / magnitude, 0.0)
        return average.Q11 * scale, average.Q12 * scale

    def to_json(self) -> str:
        return json.dumps(asdict(self))

    @classmethod
    def from_json(cls, text: str, where: str = "calibration") -> Calibration:
        try:
            data = json.loads(text)
            noise = data.get("frame_noise")
            return cls(tuple(data["spectral"]), tuple(data["order"]),
                       dict(data.get("conditions", {})), dict(data.get("accuracy", {})),
                       None if noise is None else tuple(noise), float(data.get("scale", 1.0)))
        except (ValueError, KeyError, TypeError, AttributeError):  # AttributeError: not {...}
            raise ImagingError(f"{where}: not a calibration (JSON with increasing 'spectral' "
                               "and 'order' lists)") from None


def neighbour_mean(Q11: np.ndarray, Q12: np.ndarray, valid: np.ndarray, size: int
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Q components averaged over the ``size x size`` valid nodes around each valid node.

    Components, not magnitudes, are averaged (a magnitude average would keep the noise's
    bias).  Invalid nodes neither contribute nor change; ``size`` 1 returns the inputs.
    The resolution becomes that of a patch ``(size - 1) * step`` px wider.
    """
    if size < 1 or size % 2 == 0:
        raise ImagingError(f"the neighbourhood must be an odd number of nodes, got {size}")
    if size == 1:
        return Q11, Q12
    from scipy.ndimage import uniform_filter

    weight = np.asarray(valid, dtype=float)
    count = uniform_filter(weight, size, mode="constant")
    with np.errstate(invalid="ignore", divide="ignore"):
        means = [np.where(weight > 0, uniform_filter(Q * weight, size, mode="constant") / count,
                          Q) for Q in (Q11, Q12)]
    return means[0], means[1]
