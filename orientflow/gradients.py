"""Velocity fields from noisy data: noise model, noise level, and gradient estimators.

Measured velocities (grain image velocimetry) carry roughly absolute noise, a fraction of a
pixel per frame, so the relative noise is large where grains are slow.  The march divides by
v and differentiates u and v, and both amplify that noise (docs/model.md).  This module

- adds documented PIV-like noise to a clean field (:func:`piv_noise`,
  :func:`add_velocity_noise`), for synthetic scenes and benchmarks;
- estimates the noise level of a gridded field from its high-frequency residual
  (:func:`estimate_noise`);
- offers gradient estimators (:data:`GRADIENT_ESTIMATORS`): each one smooths ``u`` and ``v``
  (or leaves them as they are) and differentiates the result with the finite differences of
  :mod:`orientflow.kinematics`.  The *same* smoothed ``u, v`` are the ones the march uses for
  its advection term and its ``1/v``, so the gradient and the transport describe one velocity
  field.  ``auto`` chooses its smoothing from the estimated noise level.

Units: lengths mm, velocities mm/s, noise levels mm/s (or as a fraction of ``max |v|``,
the largest speed ``sqrt(u^2 + v^2)`` of the field).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from orientflow.divergence import divergence_free_projection

# The tensor product of two fourth differences: it annihilates every field that is cubic in
# x or in y, so on a smooth field it leaves only h^8 f_xxxxyyyy and the noise (a coarse
# grid's own resolution is not mistaken for noise); the root of the sum of its squared
# weights is 70.  Grids under 5 nodes use Immerkaer's 3x3 mask of second differences.
_NOISE_MASKS = ((np.outer([1.0, -4.0, 6.0, -4.0, 1.0], [1.0, -4.0, 6.0, -4.0, 1.0]), 70.0),
                (np.outer([1.0, -2.0, 1.0], [1.0, -2.0, 1.0]), 6.0))


def max_speed(u: np.ndarray, v: np.ndarray) -> float:
    """Largest speed ``max sqrt(u^2 + v^2)`` of a field, mm/s (the scale of noise levels)."""
    return float(np.sqrt(np.max(np.asarray(u, float) ** 2 + np.asarray(v, float) ** 2)))


def piv_noise(
    u: np.ndarray,
    v: np.ndarray,
    *,
    absolute: float = 0.005,
    multiplicative: float = 0.0,
    seed: int | np.random.Generator = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """PIV-like noisy copies of a velocity field.

    The noise model: independent Gaussian noise on every node and component,
    ``u' = u (1 + m e1) + a s n1`` and ``v' = v (1 + m e2) + a s n2`` with ``e, n ~ N(0, 1)``,
    ``a = absolute``, ``m = multiplicative`` and ``s = max sqrt(u^2 + v^2)`` of the clean
    field.  The absolute part is what image velocimetry produces (a fraction of a pixel per
    frame, the same everywhere, so it dominates in slow regions, where ``v'`` may become
    slightly negative); the multiplicative part models errors that scale with the
    displacement.  Nothing is clipped.

    Args:
        u, v: clean velocity components, shape ``(ny, nx)``, mm/s.
        absolute: standard deviation of the additive noise as a fraction of ``max |v|``.
        multiplicative: standard deviation of the relative noise (0.05 = 5 %).
        seed: seed of ``numpy.random.default_rng``, or a generator.

    Returns:
        ``(u_noisy, v_noisy)``, same shape, mm/s.
    """
    if absolute < 0 or multiplicative < 0:
        raise ValueError(f"noise levels must be non-negative, got absolute={absolute!r}, "
                         f"multiplicative={multiplicative!r}")
    u, v = np.asarray(u, dtype=float), np.asarray(v, dtype=float)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    scale = absolute * max_speed(u, v)
    # Four independent draws in a fixed order, so a seed gives the same field for any levels.
    e_u, e_v, n_u, n_v = rng.standard_normal((4, *u.shape))
    return (u * (1.0 + multiplicative * e_u) + scale * n_u,
            v * (1.0 + multiplicative * e_v) + scale * n_v)


def add_velocity_noise(scene: Any, *, absolute: float = 0.005, multiplicative: float = 0.0,
                       seed: int = 0, name: str | None = None) -> Any:
    """A copy of ``scene`` whose ``u, v`` carry the noise of :func:`piv_noise`.

    ``scene`` is a :class:`~orientflow.scenes.scene.Scene` (typed ``Any``: scenes are a
    layer above the velocity fields, and this module must not import them).

    The copy has no exact gradient (it would no longer be exact) and records the noise in
    ``provenance["velocity_noise"]`` (model, levels, seed); the clean scene stays the
    validation reference.  Everything else is kept.

    Args:
        scene: the clean scene.
        absolute, multiplicative, seed: see :func:`piv_noise`.
        name: the copy's name (default: the scene's name with the levels appended).
    """
    u, v = piv_noise(scene.u, scene.v, absolute=absolute, multiplicative=multiplicative,
                     seed=seed)
    record = {"model": "orientflow.gradients.piv_noise", "absolute_fraction": float(absolute),
              "multiplicative_fraction": float(multiplicative), "seed": int(seed),
              "max_speed_mm_s": max_speed(scene.u, scene.v)}
    tag = f"{scene.name}_vnoise-a{absolute:g}" + (f"-m{multiplicative:g}" if multiplicative
                                                   else "")
    return dataclasses.replace(scene, u=u, v=v, grad_exact=None, name=name or tag,
                               provenance={**scene.provenance, "velocity_noise": record})


def estimate_noise(u: np.ndarray, v: np.ndarray, quantile: float = 0.9) -> float:
    """Standard deviation of the noise in ``u`` and ``v`` (mm/s), from the residual.

    The field is convolved with the 5x5 mask ``[1,-4,6,-4,1] x [1,-4,6,-4,1]`` (which removes
    everything cubic in x or y, so only eighth derivatives of the clean field remain; 3x3
    ``[1,-2,1] x [1,-2,1]`` on grids under 5 nodes), and the ``quantile`` (default the 90th
    percentile) of the absolute response of both components, scaled to a Gaussian's
    standard deviation, is the estimate.  For noise of one level everywhere (PIV's absolute
    noise) this is that level; a quantile ignores the few nodes where the clean field itself
    curves sharply (the outlet).  For noise that grows with the speed (multiplicative) it is
    the level of the faster tenth of the field, where the gradients that matter are.

    Args:
        u, v: velocity components, shape ``(ny, nx)`` with at least 3 nodes each way, mm/s.
        quantile: in (0, 1).  The median (0.5) is the most robust to local structure (a
            patch of genuine upward flow cannot inflate it), at the price of sizing
            multiplicative noise by the slow part of the field.

    Returns:
        The estimated noise standard deviation per component, mm/s (0 for a clean field up
        to its smoothness).
    """
    if not 0.0 < quantile < 1.0:
        raise ValueError(f"quantile must be in (0, 1), got {quantile!r}")
    u, v = np.asarray(u, dtype=float), np.asarray(v, dtype=float)
    mask, norm = _NOISE_MASKS[0] if min(u.shape) >= 5 else _NOISE_MASKS[1]
    residuals = [_correlate_inner(f, mask) for f in (u, v)]
    absolute = np.abs(np.concatenate([r.ravel() for r in residuals]))
    # The quantile q of |N(0, 1)| converts that quantile of |noise| into a standard deviation
    # (the standard library's inverse normal CDF: 3 ulps from scipy's ndtri at q = 0.9).
    to_sigma = ABSOLUTE_NORMAL_QUANTILES.get(quantile) or _absolute_normal_quantile(quantile)
    return linear_quantile(absolute, quantile) / to_sigma / norm


# The quantiles of |N(0, 1)| that the package's noise estimates use (q = 0.9 and the
# measurement check's 0.5), as statistics.NormalDist gives them (tests/test_lazy_imports.py
# checks they are its values): importing statistics costs 3.3 ms of CPU with fractions
# (fresh processes after the yardstick's imports), for two constants.
ABSOLUTE_NORMAL_QUANTILES = {0.9: 1.6448536269514715, 0.5: 0.6744897501960817}


def _absolute_normal_quantile(q: float) -> float:
    """The quantile ``q`` of ``|N(0, 1)|``: ``NormalDist().inv_cdf(0.5 + q / 2)``."""
    from statistics import NormalDist

    return NormalDist().inv_cdf(0.5 + 0.5 * q)


# np.quantile and np.median call np.unique or np.ma.isMaskedArray, which import numpy.ma on
# first use: 18 ms of CPU (interleaved fresh processes after the yardstick's imports, load 6),
# a tenth of what orientflow's own imports cost, in a run that has no other use for it.  The
# two below take the same order statistics with np.partition and combine them with the same
# float operations as numpy 2's linear method and mean (tests/test_lazy_imports.py compares
# them bit for bit).
def linear_quantile(values: np.ndarray, q: float) -> float:
    """``np.quantile(values, q)`` (the default, linear method) of the values of an array,
    to the last bit; NaN if any value is NaN.  ``q`` in [0, 1]; at least one value."""
    values = np.asarray(values, dtype=float).ravel()
    last = values.size - 1
    position = last * float(q)  # numpy's virtual index (n - 1) q
    # numpy takes the largest value (index -1) for both neighbours at and above the end.
    below = math.floor(position) if position < last else -1
    above = below + 1 if position < last else -1
    ordered = np.partition(values, sorted({below % values.size, above % values.size, last}))
    if np.isnan(ordered[last]):
        return math.nan
    low, high = ordered[below], ordered[above]
    weight = position - below
    step = high - low
    # numpy's _lerp: from the nearer neighbour, so that a weight of 1 gives high exactly.
    return float(high - step * (1.0 - weight) if weight >= 0.5 else low + step * weight)


def median(values: np.ndarray) -> float:
    """``np.median(values)`` of the values of an array, to the last bit; NaN if any value is
    NaN.  At least one value."""
    values = np.asarray(values, dtype=float).ravel()
    half = values.size // 2
    middle = [half - 1, half] if values.size % 2 == 0 else [half]
    ordered = np.partition(values, [*middle, values.size - 1])
    if np.isnan(ordered[-1]):
        return math.nan
    return float(ordered[middle[0]:middle[-1] + 1].mean())


def _correlate_inner(field: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The correlation of ``field`` ``(ny, nx)`` with the square ``mask`` ``(k, k)`` at the
    nodes the whole mask fits around: ``(ny - k + 1, nx - k + 1)``.

    numpy, not scipy.ndimage (whose import costs a first result about 0.3 s of CPU,
    docs/speed.md); the terms are summed in ndimage's order (the mask row by row).
    """
    ny, nx = field.shape
    size = mask.shape[0]
    out = np.zeros((ny - size + 1, nx - size + 1))
    for row in range(size):
        for column in range(size):
            out += field[row:row + ny - size + 1, column:column + nx - size + 1] * mask[row, column]
    return out


def _gaussian_1d(field: np.ndarray, sigma: float, axis: int, truncate: float = 4.0
                 ) -> np.ndarray:
    """``field`` smoothed along ``axis`` by a Gaussian of ``sigma`` nodes cut at ``truncate``
    sigma, the edges continued by their nearest node: ``scipy.ndimage.gaussian_filter1d``
    with ``mode="nearest"``, with the same weights summed in the same order (the centre,
    then the symmetric pairs from the outermost in), in numpy."""
    radius = int(truncate * sigma + 0.5)
    offsets = np.arange(-radius, radius + 1)
    weights = np.exp(-0.5 / (sigma * sigma) * offsets**2)
    weights = weights / weights.sum()
    lines = np.moveaxis(field, axis, -1)
    n = lines.shape[-1]
    padded = np.concatenate([np.repeat(lines[..., :1], radius, axis=-1), lines,
                             np.repeat(lines[..., -1:], radius, axis=-1)], axis=-1)
    out = padded[..., radius:radius + n] * weights[radius]
    for offset in range(radius, 0, -1):
        out += (padded[..., radius - offset:radius - offset + n]
                + padded[..., radius + offset:radius + offset + n]) * weights[radius - offset]
    return np.moveaxis(out, -1, axis)


def _gaussian_2d(field: np.ndarray, sigma: float) -> np.ndarray:
    """``scipy.ndimage.gaussian_filter(field, sigma, mode="nearest", truncate=4.0)`` of a
    2D field: along axis 0, then axis 1."""
    return _gaussian_1d(_gaussian_1d(field, sigma, 0), sigma, 1)


# -- gradient estimators ------------------------------------------------------------------


def _pad_odd(field: np.ndarray, width: int) -> np.ndarray:
    """``field`` padded by ``width`` nodes with odd reflection about its edge nodes.

    ``f(-k) = 2 f(0) - f(k)`` continues a linear trend through the edge, so a symmetric
    smoother applied to the padded field leaves the edge derivative unbiased to first order
    (an even reflection would force it towards zero).
    """
    width_y = min(width, field.shape[0] - 1)
    width_x = min(width, field.shape[1] - 1)
    return np.pad(field, ((width_y, width_y), (width_x, width_x)), mode="reflect",
                  reflect_type="odd")


@dataclass(frozen=True)
class GradientEstimator:
    """How the velocity field a march uses, and its gradient, are made from gridded data.

    An estimator smooths ``u`` and ``v`` (:meth:`smooth`); the kinematics differentiate the
    smoothed field with second-order finite differences, and the march advects with and
    divides by the same smoothed field.  Subclasses set :attr:`name` and implement
    :meth:`settings` (the smoothing chosen for a field) and :meth:`apply`.

    Attributes:
        divergence_free: after smoothing, project ``(u, v)`` onto the fields whose discrete
            divergence ``du/dx + dv/dy`` (the finite differences of the kinematics) is zero,
            the nearest such field in the least-squares sense.  Planar hopper flow is close
            to incompressible (docs/model.md); the projection removes the compressible part
            of the noise.
    """

    name = "estimator"
    divergence_free: bool = field(default=False, kw_only=True)

    def settings(self, u: np.ndarray, v: np.ndarray, dx: float, dy: float,
                 noise: float) -> dict[str, float | str]:
        """The smoothing this estimator uses on the field, e.g. ``{"sigma_nodes": 1.5}``.

        Args:
            u, v: the raw velocity components ``(ny, nx)``, mm/s.
            dx, dy: spacings, mm.
            noise: estimated noise level of ``u, v`` (:func:`estimate_noise`), mm/s.
        """
        return {}

    def apply(self, field: np.ndarray, settings: dict[str, float | str]) -> np.ndarray:
        """One velocity component ``(ny, nx)`` smoothed with ``settings``."""
        return field

    def smooth(self, u: np.ndarray, v: np.ndarray, dx: float, dy: float,
               noise: float | None = None, radius: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray, dict]:
        """The smoothed ``(u, v)`` (shape ``(ny, nx)``, mm/s) and the settings used.

        ``settings["method"]`` names what was applied (``auto`` reports its choice).
        ``radius`` (signed distance of the columns from the axis, mm) makes the
        divergence the axisymmetric one (:func:`divergence_free_projection`).
        """
        u, v = np.asarray(u, dtype=float), np.asarray(v, dtype=float)
        if noise is None:
            noise = estimate_noise(u, v)
        settings = {"method": self.name, **self.settings(u, v, dx, dy, noise)}
        u_s, v_s = self.apply(u, settings), self.apply(v, settings)
        if self.divergence_free:
            u_s, v_s = divergence_free_projection(u_s, v_s, dx, dy, radius)
        settings["divergence_free"] = "yes" if self.divergence_free else "no"
        return u_s, v_s, settings


@dataclass(frozen=True)
class FiniteDifference(GradientEstimator):
    """No smoothing: the raw field, differentiated by finite differences (the thesis's)."""

    name = "finite_difference"


@dataclass(frozen=True)
class Gaussian(GradientEstimator):
    """Gaussian smoothing of ``u`` and ``v`` over ``sigma_nodes`` grid nodes (each axis).

    ``twicing`` applies the bias-corrected kernel ``2 G - G * G`` (Tukey's twicing: the
    smoothed field plus the smoothed residual), whose smoothing error is of fourth instead
    of second order in ``sigma``, so a wider kernel removes more noise for the same bias.
    Edges are padded by odd reflection (:func:`_pad_odd`), so the smoothing does not bend a
    field's slope at the border of the grid.  ``sigma_nodes = 0`` is no smoothing.
    """

    name = "gaussian"
    sigma_nodes: float = 2.0
    twicing: bool = False

    def __post_init__(self) -> None:
        if not self.sigma_nodes >= 0:
            raise ValueError(f"gradient sigma_nodes must be >= 0, got {self.sigma_nodes!r}")

    def settings(self, u, v, dx, dy, noise):
        return {"sigma_nodes": float(self.sigma_nodes), "twicing": "yes" if self.twicing
                else "no"}

    def apply(self, field, settings):
        return gaussian_smooth(field, float(settings["sigma_nodes"]),
                               settings.get("twicing") == "yes")


def gaussian_smooth(field: np.ndarray, sigma_nodes: float, twicing: bool = False
                    ) -> np.ndarray:
    """``field`` ``(ny, nx)`` smoothed by a Gaussian of ``sigma_nodes`` nodes, odd-padded;
    with ``twicing`` the bias-corrected ``2 G f - G G f``."""
    if sigma_nodes <= 0:
        return np.array(field, dtype=float)
    field = np.asarray(field, dtype=float)
    # Twicing's second pass is a Gaussian of sqrt(2) sigma: pad for the wider one.
    width = int(math.ceil(4.0 * sigma_nodes * (math.sqrt(2.0) if twicing else 1.0)))
    padded = _pad_odd(field, width)
    smoothed = _gaussian_2d(padded, sigma_nodes)
    if twicing:
        smoothed = 2.0 * smoothed - _gaussian_2d(smoothed, sigma_nodes)
    pad_y = (padded.shape[0] - field.shape[0]) // 2
    pad_x = (padded.shape[1] - field.shape[1]) // 2
    return smoothed[pad_y:pad_y + field.shape[0], pad_x:pad_x + field.shape[1]]


@dataclass(frozen=True)
class SavitzkyGolay(GradientEstimator):
    """Savitzky-Golay smoothing: a least-squares polynomial of degree ``order`` over
    ``window`` nodes along x, then along y (the tensor-product local fit).  At the edges the
    polynomial of the last full window is used (scipy's ``mode="interp"``)."""

    name = "savitzky_golay"
    window: int = 7
    order: int = 3

    def __post_init__(self) -> None:
        if int(self.window) != self.window or self.window < 3 or self.window % 2 == 0:
            raise ValueError(f"gradient window must be an odd integer >= 3, got {self.window!r}")
        if int(self.order) != self.order or not 0 <= self.order < self.window:
            raise ValueError(f"gradient order must be an integer in [0, window), "
                             f"got {self.order!r}")

    def settings(self, u, v, dx, dy, noise):
        return {"window": int(self.window), "order": int(self.order)}

    def apply(self, field, settings):
        from scipy.signal import savgol_filter

        window, order = int(settings["window"]), int(settings["order"])
        out = np.asarray(field, dtype=float)
        for axis in (1, 0):
            n = out.shape[axis]
            w = min(window, n if n % 2 else n - 1)
            if w > order:
                out = savgol_filter(out, w, order, axis=axis, mode="interp")
        return out


@dataclass(frozen=True)
class SmoothingSpline(GradientEstimator):
    """Discrete smoothing splines along x, then along y, smoothing chosen by generalised
    cross-validation (GCV).

    Along each axis every grid line ``y`` is replaced by the minimiser of
    ``|f - y|^2 + lam |D2 f|^2`` (``D2`` the second difference: the discrete analogue of the
    cubic smoothing spline, natural at the ends, so linear trends pass unchanged).  One
    ``lam`` per axis, shared by all its lines (the noise is the same everywhere), minimises
    the pooled GCV score ``n RSS / (n - tr H)^2``; it needs no noise estimate.  Computed in
    the eigenbasis of ``D2^T D2``, for all lines and all candidate ``lam`` at once.
    """

    name = "smoothing_spline"

    def settings(self, u, v, dx, dy, noise):
        lam_x = min(_gcv_lambda(u, 1), _gcv_lambda(v, 1))
        lam_y = min(_gcv_lambda(u, 0), _gcv_lambda(v, 0))
        return {"lam_x": lam_x, "lam_y": lam_y}

    def apply(self, field, settings):
        out = _whittaker(np.asarray(field, dtype=float), 1, float(settings["lam_x"]))
        return _whittaker(out, 0, float(settings["lam_y"]))


# Candidate smoothing weights of the GCV search (GCV is undefined at 0, an interpolant);
# 1e-3 changes a clean field by far less than its discretisation error.
_GCV_LAMBDAS = np.logspace(-3, 5, 49)


@functools.lru_cache(maxsize=8)
def _second_difference_basis(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues and eigenvectors ``(n,), (n, n)`` of ``D2^T D2`` for ``n`` nodes (cached:
    a grid has two line lengths)."""
    D2 = np.diff(np.eye(n), 2, axis=0)
    eigenvalues, basis = np.linalg.eigh(D2.T @ D2)
    eigenvalues.setflags(write=False)
    basis.setflags(write=False)
    return eigenvalues, basis


def _gcv_lambda(field: np.ndarray, axis: int) -> float:
    """The GCV choice of ``lam`` for smoothing the lines of ``field`` along ``axis``."""
    lines = np.moveaxis(np.asarray(field, dtype=float), axis, -1)
    n = lines.shape[-1]
    if n < 4:
        return 0.0
    eigenvalues, basis = _second_difference_basis(n)
    c2 = (lines.reshape(-1, n) @ basis) ** 2  # (lines, n) squared coefficients
    shrink = (_GCV_LAMBDAS[:, None] * eigenvalues) / (1.0 + _GCV_LAMBDAS[:, None] * eigenvalues)
    rss = (shrink**2) @ c2.sum(axis=0)  # (candidates,)
    trace = (1.0 / (1.0 + _GCV_LAMBDAS[:, None] * eigenvalues)).sum(axis=1)
    gcv = n * rss / np.maximum(n - trace, 1e-12) ** 2
    return float(_GCV_LAMBDAS[int(np.argmin(gcv))])


def _whittaker(field: np.ndarray, axis: int, lam: float) -> np.ndarray:
    """The lines of ``field`` along ``axis`` smoothed with weight ``lam`` (0: unchanged)."""
    if lam <= 0.0 or field.shape[axis] < 4:
        return field.copy()
    lines = np.moveaxis(field, axis, -1)
    eigenvalues, basis = _second_difference_basis(lines.shape[-1])
    smoothed = ((lines @ basis) / (1.0 + lam * eigenvalues)) @ basis.T
    return np.moveaxis(smoothed, -1, axis)


# Auto: bias-corrected Gaussian smoothing (twicing) whose width grows with the noise-to-signal
# ratio.  The smoothing error of a derivative grows with sigma and the noise in it falls like
# 1/sigma^2 in 2D, so the best width grows slowly with the noise, here like (noise)^(1/4);
# the constant is the best fixed width at 0.5 % noise on the thesis-size analytic scenes
# (benchmarks/noise_ladder.py, docs/benchmarks.md).  Below AUTO_MIN_NOISE (relative to the
# largest speed) the field is left as it is, so clean data keeps the finite differences'
# accuracy: there finite differences cost at most 2.6e-3 in mean error on the thesis-size
# rice hopper (smoothing: 1.4e-3), and a clean but barely resolved grid (16 x 24 nodes at
# 8.6 mm: its residual reads as 1e-4) is not smoothed.
AUTO_MIN_NOISE = 2.5e-4
AUTO_SIGMA_AT_REFERENCE = 3.0
AUTO_REFERENCE_NOISE = 0.005
AUTO_MAX_SIGMA = 6.0


@dataclass(frozen=True)
class Auto(GradientEstimator):
    """The default: chooses its smoothing from the estimated noise level.

    With the noise ``n`` as a fraction of ``max |v|`` (:func:`estimate_noise`):
    ``n < AUTO_MIN_NOISE`` (2.5e-4) leaves the field as it is (finite differences, no
    projection); above it a bias-corrected Gaussian (:class:`Gaussian` with twicing) of
    ``sigma = 3 (n / 0.005)^(1/4)`` nodes (at most 6), followed by the divergence-free
    projection when ``divergence_free`` (the default here: planar granular flow is close to
    incompressible, and the projection removes the compressible half of the noise).  The
    choice is reported in the settings (``chosen``, ``sigma_nodes``, ``noise_fraction``).
    """

    name = "auto"
    divergence_free: bool = field(default=True, kw_only=True)

    def settings(self, u, v, dx, dy, noise):
        relative = noise / max(max_speed(u, v), np.finfo(float).tiny)
        if relative < AUTO_MIN_NOISE:
            return {"chosen": FiniteDifference.name, "sigma_nodes": 0.0, "twicing": "no",
                    "noise_fraction": relative}
        sigma = AUTO_SIGMA_AT_REFERENCE * (relative / AUTO_REFERENCE_NOISE) ** 0.25
        return {"chosen": Gaussian.name, "sigma_nodes": float(min(sigma, AUTO_MAX_SIGMA)),
                "twicing": "yes", "noise_fraction": relative}

    def apply(self, field, settings):
        return gaussian_smooth(field, float(settings["sigma_nodes"]),
                               settings["twicing"] == "yes")

    def smooth(self, u, v, dx, dy, noise=None, radius=None):
        if noise is None:
            noise = estimate_noise(u, v)
        settings = self.settings(u, v, dx, dy, noise)
        if settings["chosen"] == FiniteDifference.name:  # clean data: nothing to remove
            u, v = np.asarray(u, dtype=float), np.asarray(v, dtype=float)
            return u, v, {"method": self.name, **settings, "divergence_free": "no"}
        return super().smooth(u, v, dx, dy, noise, radius)


GRADIENT_ESTIMATORS: dict[str, type[GradientEstimator]] = {
    cls.name: cls for cls in (Auto, FiniteDifference, Gaussian, SavitzkyGolay, SmoothingSpline)
}


# The estimator orientflow.solve uses unless told otherwise.
DEFAULT_GRADIENT = "auto"


def make_estimator(estimator: str | GradientEstimator | None) -> GradientEstimator:
    """An estimator from its name (see :data:`GRADIENT_ESTIMATORS`) or the instance itself.

    None means :class:`FiniteDifference`.
    """
    if estimator is None:
        return FiniteDifference()
    if isinstance(estimator, GradientEstimator):
        return estimator
    if estimator not in GRADIENT_ESTIMATORS:
        raise ValueError(f"unknown gradient estimator {estimator!r}; choose one of "
                         f"{sorted(GRADIENT_ESTIMATORS)}")
    return GRADIENT_ESTIMATORS[estimator]()
