"""Nelder-Mead simplex search (scipy), with bounds, in range-scaled coordinates."""

from __future__ import annotations

import numpy as np

from orientflow.errors import ConfigError
from orientflow.optimizers.base import Box, Evaluations, Optimizer


class NelderMead(Optimizer):
    """Derivative-free simplex search, ``scipy.optimize.minimize(method="Nelder-Mead")``.

    The search runs in coordinates scaled by each parameter's range (see
    :class:`~orientflow.optimizers.base.Box`), so the simplex is not distorted by parameters
    of different magnitude; scipy keeps every vertex inside the bounds.  It is sequential:
    with several workers only the scenes of one evaluation are solved in parallel.

    Args:
        initial_step: edge length of the initial simplex as a fraction of each parameter's
            range (flipped towards the interior where a step would leave the box).
        adaptive: scipy's dimension-adapted coefficients (helps beyond ~5 parameters).
        budget, time_limit_s, tol, xtol, seed: see :class:`Optimizer` (tol is scipy's
            ``fatol``, xtol its ``xatol`` in range-scaled units; NM uses no randomness).
    """

    name = "nelder_mead"

    def __init__(self, initial_step: float = 0.05, adaptive: bool = False, **options) -> None:
        super().__init__(**options)
        # scipy.optimize is imported by the constructor, not with the module: it costs about
        # 0.2 s of CPU, which a run that does not fit need not pay (docs/speed.md), and an
        # import inside the search would count against its time limit.
        import scipy.optimize  # noqa: F401
        if not 0 < float(initial_step) <= 1:
            raise ConfigError(f"nelder_mead initial_step must be in (0, 1] (a fraction of each "
                             f"parameter's range), got {initial_step!r}")
        self.initial_step, self.adaptive = float(initial_step), bool(adaptive)

    def options(self) -> dict:
        return {**super().options(), "initial_step": self.initial_step,
                "adaptive": self.adaptive}

    def _run(self, evaluations: Evaluations, x0, lower, upper) -> str:
        # (imported by __init__, so the time limit does not pay for it)
        from scipy.optimize import minimize

        box = Box(x0, lower, upper)
        z_lower, z_upper = box.z_bounds
        n = x0.size
        simplex = np.zeros((n + 1, n))
        step = np.full(n, self.initial_step)
        step = np.where(step <= z_upper, step, -step)
        simplex[1:] += np.diag(step)
        simplex = np.clip(simplex, z_lower, z_upper)
        result = minimize(
            lambda z: evaluations.one(box.to_x(z)), np.zeros(n), method="Nelder-Mead",
            bounds=list(zip(z_lower, z_upper, strict=True)),
            options={"initial_simplex": simplex, "xatol": self.xtol, "fatol": self.tol,
                     "maxfev": self.budget, "maxiter": 1_000_000, "adaptive": self.adaptive},
        )
        # scipy's status 1 is "maxfev reached": the budget.
        return {0: "tolerance", 1: "budget"}.get(result.status, str(result.message))
