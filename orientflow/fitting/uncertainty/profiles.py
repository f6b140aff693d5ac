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
        parameter: the profiled parameter; ``values`` ``(n,)`` its grid.
        objective: ``(n,)`` the objective minimised over the other free parameters.
        others: ``(n, n_parameters)`` the minimising full parameter vectors.
        best_value: the fit's objective; ``threshold``: the rise of the objective that
            bounds the profile interval at ``level`` (calibrated by the local covariance:
            ``z^2 cov_jj / (2 (H^-1)_jj)``; NaN without a local uncertainty);
            ``interval``: the grid's range where ``objective - best_value <= threshold``.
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
