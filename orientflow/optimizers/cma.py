"""CMA-ES through nevergrad's ``ParametrizedCMA`` (plain CMA-ES, not a meta-optimizer)."""

from __future__ import annotations

import numpy as np

from orientflow.errors import ConfigError
from orientflow.optimizers.base import Box, Evaluations, Optimizer


class CMA(Optimizer):
    """Covariance matrix adaptation evolution strategy, seeded and bounded.

    Each generation asks a whole population, evaluates it as one batch (in parallel when the
    objective supports it) and tells the values back in order, so for a given seed the
    history is the same whatever the number of workers.  The start point is the first
    candidate evaluated.  Bounds are set on the nevergrad parametrisation ("bouncing"), and
    every parameter needs finite bounds.  The initial standard deviation is
    ``0.05 * scale * (upper - lower)`` (nevergrad: range / 6, times 0.3 for bounded problems).

    Args:
        scale: multiplier of the initial step (see above).
        popsize: population per generation (default ``4 + int(3 ln n)``).
        elitist: keep the best point in the population ("plus" strategy).
        budget, time_limit_s, tol, xtol, seed: see :class:`Optimizer`; the tolerances apply
            to the spread of one generation's values and points.
    """

    name = "cma"

    def __init__(self, scale: float = 1.0, popsize: int | None = None, elitist: bool = False,
                 **options) -> None:
        super().__init__(**options)
        if not float(scale) > 0:
            raise ConfigError(f"cma scale must be positive, got {scale!r}")
        if popsize is not None and int(popsize) < 2:
            raise ConfigError(f"cma popsize must be at least 2, got {popsize!r}")
        self.scale, self.elitist = float(scale), bool(elitist)
        self.popsize = None if popsize is None else int(popsize)
        # nevergrad is imported by the constructor, not with the module (only CMA fits need
        # it) and not inside the search, where its import would count against the time limit.
        import nevergrad  # noqa: F401

    def options(self) -> dict:
        return {**super().options(), "scale": self.scale, "popsize": self.popsize,
                "elitist": self.elitist}

    def _run(self, evaluations: Evaluations, x0, lower, upper) -> str:
        # (imported by __init__, so the time limit does not pay for it)
        import nevergrad as ng

        if x0.size < 2:
            # nevergrad switches one-dimensional CMA to the optional fcmaes package.
            raise ConfigError("cma needs at least 2 free parameters; fit a single parameter "
                             "with nelder_mead")
        if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))):
            raise ConfigError(f"cma needs finite bounds for every parameter, got lower={lower}, "
                             f"upper={upper}; give finite bounds for the fit")
        popsize = self.popsize or 4 + int(3.0 * np.log(x0.size))
        parametrization = ng.p.Array(init=x0, lower=lower, upper=upper)
        parametrization.random_state = np.random.RandomState(self.seed)
        optimizer = ng.optimizers.ParametrizedCMA(
            scale=self.scale, popsize=popsize, elitist=self.elitist,
        )(parametrization=parametrization, budget=self.budget, num_workers=popsize)
        optimizer.suggest(x0)
        box = Box(x0, lower, upper)
        while True:
            candidates = [optimizer.ask() for _ in range(min(popsize, evaluations.remaining))]
            X = np.array([candidate.value for candidate in candidates])
            values = evaluations.batch(X)
            for candidate, value in zip(candidates, values, strict=True):
                optimizer.tell(candidate, float(value))
            # A generation cut short by the budget is the last one.
            if len(values) == popsize and len(values) > 1:
                spread_z = np.ptp(box.to_z(X), axis=0).max()
                if np.ptp(values) <= self.tol and spread_z <= self.xtol:
                    return "tolerance"
