"""A seeded parametric bootstrap (:class:`Bootstrap`), as
:func:`orientflow.fitting.uncertainty.refits.parametric_bootstrap` makes it: refits on
replicates of the measurement noise."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from orientflow.fitting.uncertainty.local import LocalUncertainty, normal_quantile


@dataclass
class Bootstrap:
    """A seeded parametric bootstrap: refits on replicates ``model(generating law) + noise``.

    Attributes:
        parameter_names: the free parameters; ``generating`` ``(p,)`` their values in the
            law that generated the replicates (the fit's estimate by default).
        estimates: ``(B, p)`` refitted values; ``objective`` ``(B,)``; ``standard_errors``
            ``(B, p)`` each refit's local s.e. (NaN when not computed).
        sigma: noise sd per scene; ``seed``: replicate k uses ``default_rng([seed, k])``.
        level: of the intervals; ``coverage`` ``(p,)``: share of refits whose
            ``estimate -+ z se`` interval holds the generating value (NaN without s.e.).
        stalled: ``(B,)`` refits whose local uncertainty found them stopped short of the
            minimum (their s.e. are not valid; they still count in ``coverage``, since a
            user would have seen those intervals); ``uncertainty_messages``: per refit, why
            its local uncertainty could not be computed ("" where it was; those refits have
            NaN s.e. and are left out of ``coverage``).
        n_evaluations, wall_time_s, executor: cost and where it ran.
    """

    parameter_names: list[str]
    generating: np.ndarray
    estimates: np.ndarray
    objective: np.ndarray
    standard_errors: np.ndarray
    sigma: list[float]
    seed: int
    level: float = 0.95
    n_evaluations: int = 0
    wall_time_s: float = 0.0
    executor: str = ""
    stalled: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    uncertainty_messages: list[str] = field(default_factory=list)

    @property
    def mean(self) -> np.ndarray:
        return self.estimates.mean(axis=0)

    @property
    def sd(self) -> np.ndarray:
        return self.estimates.std(axis=0, ddof=1)

    @property
    def percentile_interval(self) -> np.ndarray:
        """``(p, 2)`` the central ``level`` interval of the refitted values."""
        tail = 50.0 * (1.0 - self.level)
        return np.percentile(self.estimates, [tail, 100.0 - tail], axis=0).T

    @property
    def coverage(self) -> np.ndarray:
        z = normal_quantile(self.level)
        with np.errstate(invalid="ignore"):
            inside = np.abs(self.estimates - self.generating) <= z * self.standard_errors
        known = np.isfinite(self.standard_errors)
        return np.where(known.any(axis=0), (inside & known).sum(0) / np.maximum(
            known.sum(0), 1), np.nan)

    def table_markdown(self, local: LocalUncertainty | None = None) -> str:
        """Bootstrap summary per parameter, beside the local s.e. when given."""
        lines = [f"| parameter | generating | bootstrap mean | bias | bootstrap sd | median "
                 f"local s.e. | local s.e. of the fit | {100 * self.level:.0f} % percentile "
                 f"interval | coverage of local {100 * self.level:.0f} % intervals |",
                 "|---|---|---|---|---|---|---|---|---|"]
        median_se = np.nanmedian(self.standard_errors, axis=0) if np.isfinite(
            self.standard_errors).any() else np.full(len(self.parameter_names), np.nan)
        interval, coverage = self.percentile_interval, self.coverage
        for j, name in enumerate(self.parameter_names):
            own = (local.standard_errors[local.parameter_names.index(name)]
                   if local is not None and local.ok and name in local.parameter_names
                   else math.nan)
            lines.append(f"| {name} | {self.generating[j]:.5g} | {self.mean[j]:.5g} | "
                         f"{self.mean[j] - self.generating[j]:.2g} | {self.sd[j]:.3g} | "
                         f"{median_se[j]:.3g} | {own:.3g} | [{interval[j, 0]:.4g}, "
                         f"{interval[j, 1]:.4g}] | {coverage[j]:.2f} |")
        if self.stalled.any():
            lines += ["", f"{int(self.stalled.sum())} of {len(self.stalled)} refits stopped "
                      "short of the minimum of their local model (their s.e. are flagged not "
                      "valid)."]
        return "\n".join(lines) + "\n"
