"""A profile of the objective along one parameter (:class:`Profile`), as
:func:`orientflow.fitting.uncertainty.refits.profile` makes it: the objective minimised over
the other free parameters on a grid of one."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Profile:
    """Profile of the objective along one parameter.

    Attributes:
        parameter: the profiled parameter; ``values`` ``(n,)`` its grid (ascending).
        objective: ``(n,)`` the objective minimised over the other free parameters.
        others: ``(n, n_parameters)`` the minimising full parameter vectors.
        best_value: the fit's objective; ``threshold``: the rise of the objective that
            bounds the profile interval at ``level`` (calibrated by the local covariance:
            ``z^2 cov_jj / (2 (H^-1)_jj)``; NaN without a local uncertainty).
        minimum, minimum_at: the profile's own lowest value and where on the grid.
        interval: where ``objective - minimum <= threshold``, the run of grid points around
            the minimum, its ends interpolated linearly to the threshold; ``open_lower``,
            ``open_upper``: the run reaches that end of the grid, so the interval extends at
            least that far (the grid is too narrow).
        below_fit: the profile lies below the fit's value by more than a tenth of the
            threshold: the fit is not at the minimum.
        quantity: what ``objective`` and ``best_value`` are: ``"objective"`` (the fit's
            objective, e.g. Err) or ``"sum of squares"`` (of a least-squares fit's residual
            vector, which its refits minimise; ``threshold`` is then ``chi2_1(level)
            noise_variance inflation``, see
            :func:`~orientflow.fitting.uncertainty.refits.profile`).
        noise_variance, inflation: for a sum-of-squares profile, the residuals' variance
            estimated from the lowest sum of squares, and the local variance of the
            parameter over the naive least-squares one (spatial correlation, kinds of
            different variance; 1 without a local uncertainty); NaN otherwise.
        n_evaluations, wall_time_s: cost of all its refits.
    """

    parameter: str
    values: np.ndarray
    objective: np.ndarray
    others: np.ndarray
    best_value: float
    threshold: float = float("nan")
    interval: tuple[float, float] = (float("nan"), float("nan"))
    level: float = 0.95
    n_evaluations: int = 0
    wall_time_s: float = 0.0
    minimum: float = float("nan")
    minimum_at: float = float("nan")
    open_lower: bool = False
    open_upper: bool = False
    below_fit: bool = False
    quantity: str = "objective"
    noise_variance: float = float("nan")
    inflation: float = float("nan")

    def locate(self, threshold: float) -> None:
        """Set ``threshold`` and, from the profile's own minimum, ``interval``, its open
        ends and ``below_fit``."""
        self.threshold = float(threshold)
        values, objective = np.asarray(self.values, float), np.asarray(self.objective, float)
        finite = np.isfinite(objective)
        if not finite.any():
            return
        k = int(np.argmin(np.where(finite, objective, np.inf)))
        self.minimum, self.minimum_at = float(objective[k]), float(values[k])
        rise = self.best_value - self.minimum
        scale = self.threshold if np.isfinite(self.threshold) else 1e-6 * max(
            abs(self.best_value), 1e-300)
        self.below_fit = bool(rise > 0.1 * scale)
        if not np.isfinite(self.threshold):
            return
        excess = np.where(finite, objective - self.minimum - self.threshold, np.inf)
        ends = []
        for direction in (-1, 1):
            i = k
            while 0 <= i + direction < len(values) and excess[i + direction] <= 0:
                i += direction
            outside = i + direction
            if not 0 <= outside < len(values):
                ends.append(float(values[i]))
                continue
            if np.isfinite(excess[outside]):
                # Linear between the last grid point inside and the first outside.
                share = -excess[i] / (excess[outside] - excess[i])
                ends.append(float(values[i] + share * (values[outside] - values[i])))
            else:
                ends.append(float(values[i]))
        self.interval = (ends[0], ends[1])
        self.open_lower = bool(excess[0] <= 0)
        self.open_upper = bool(excess[-1] <= 0)

    def warnings(self) -> list[str]:
        """What a user must know about this profile."""
        out = []
        if self.below_fit:
            out.append(f"the profile of {self.parameter} lies "
                       f"{self.best_value - self.minimum:.3g} below the fit's value (at "
                       f"{self.parameter} = {self.minimum_at:.4g}): the fit is not at the "
                       "minimum; refit from there")
        ends = [side for side, is_open in (("lower", self.open_lower),
                                           ("upper", self.open_upper)) if is_open]
        if ends:
            out.append(f"the profile interval of {self.parameter} runs to the "
                       f"{' and '.join(ends)} end of its grid: it extends at least that far; "
                       "widen the grid (checks.profile_width)")
        return out
