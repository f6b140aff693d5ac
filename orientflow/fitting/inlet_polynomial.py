"""The inlet-fraction estimate from one batched march: the solution interpolated in f.

The inlet lift changes one scalar, the out-of-plane fraction f (:mod:`orientflow.fitting.inlet`),
and the solution's 2D forms at every scored node are smooth functions of it (the march is
not affine in the inlet, it renormalises A at every step, but it is analytic in f wherever
no limiter or failure acts).  So the inlets at the ``degree + 1`` Chebyshev-Lobatto points
of [0, 1] (its ends included) are marched together once, the model's 2D forms at the scored
nodes are interpolated in f by their Chebyshev series, and the objective is minimised on
that interpolant, which costs no further march.  The interpolant's own error is estimated
by dropping its two highest modes: the minimiser of the shorter series must agree with the
full one's to ``ACCEPTED_SHARE`` (a quarter) of the tolerance, or the estimate is not
accepted (and the caller searches on marched grids instead).  On the packaged scenes the
error of the accepted minimiser is far below that: docs/speed.md.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from orientflow.fitting.scalar_search import bounded_search

# The interpolant's degree: inlets marched are DEGREE + 1.
DEGREE = 12
# Modes dropped for the interpolant's error estimate, and the share of the tolerance on f
# within which the shorter series' minimiser must lie for the interpolant to be accepted.
DROPPED_MODES = 2
ACCEPTED_SHARE = 0.25


def lobatto_points(degree: int = DEGREE) -> np.ndarray:
    """The ``degree + 1`` Chebyshev-Lobatto points of [0, 1], ascending, ends exact."""
    points = 0.5 * (1.0 - np.cos(np.pi * np.arange(degree + 1) / degree))
    points[0], points[-1] = 0.0, 1.0
    return points


def chebyshev_coefficients(values: np.ndarray) -> np.ndarray:
    """The Chebyshev coefficients ``(n + 1, ...)`` of the degree-n interpolant through
    ``values`` ``(n + 1, ...)`` taken at :func:`lobatto_points` (a discrete cosine
    transform of type I)."""
    n = values.shape[0] - 1
    # Lobatto point j of [0, 1] is t = -cos(pi j / n) of [-1, 1]: T_k(t) = (-1)^k cos(...).
    j = np.arange(n + 1)
    weights = np.cos(np.pi * np.outer(j, j) / n) * (-1.0) ** j[:, None]
    weights[:, 0] *= 0.5
    weights[:, -1] *= 0.5
    coefficients = (2.0 / n) * np.tensordot(weights, values, axes=(1, 0))
    coefficients[0] *= 0.5
    coefficients[-1] *= 0.5
    return coefficients


def chebyshev_basis(x: np.ndarray, degree: int) -> np.ndarray:
    """``T_k(2 x - 1)`` for ``k = 0 .. degree`` at points ``x`` ``(p,)`` of [0, 1],
    ``(p, degree + 1)``."""
    t = 2.0 * np.asarray(x, float) - 1.0
    basis = np.empty((t.size, degree + 1))
    basis[:, 0] = 1.0
    if degree:
        basis[:, 1] = t
    for k in range(2, degree + 1):
        basis[:, k] = 2.0 * t * basis[:, k - 1] - basis[:, k - 2]
    return basis


def minimise_cheap(objective: Callable[[np.ndarray], np.ndarray], resolution: float,
                   grid_points: int = 33) -> tuple[float, float]:
    """``(x, objective(x))``: the minimiser on [0, 1] of a cheap function evaluated many
    points at a time (``objective(points (p,)) -> (p,)``), to ``resolution`` in x.

    A grid of ``grid_points`` over [0, 1] in one call, then Brent's bounded search
    (:func:`~orientflow.fitting.scalar_search.bounded_search`) over the two spacings
    around the best grid point; the better of the two points.
    """
    points = np.linspace(0.0, 1.0, grid_points)
    values = objective(points)
    best = int(np.argmin(values))
    x, value = float(points[best]), float(values[best])
    spacing = 1.0 / (grid_points - 1)
    found: dict[float, float] = {}

    def one(point: float) -> float:
        found[point] = float(objective(np.array([point]))[0])
        return found[point]

    bounded_search(one, max(x - spacing, 0.0), min(x + spacing, 1.0), resolution)
    refined = min(found, key=found.__getitem__)
    return (refined, found[refined]) if found[refined] < value else (x, value)


@dataclass
class Interpolated:
    """The outcome of :func:`interpolated_minimum`.

    Attributes:
        fraction: the interpolant's minimiser; value: the objective there.
        shorter_fraction: the minimiser with the series' top ``DROPPED_MODES`` modes dropped.
        accepted: whether the two agree to ``ACCEPTED_SHARE * tolerance``.
    """

    fraction: float
    value: float
    shorter_fraction: float
    accepted: bool


def interpolated_minimum(forms: np.ndarray, objective: Callable[[np.ndarray], np.ndarray],
                         tolerance: float) -> Interpolated:
    """The minimiser in f of ``objective`` on the interpolant of the model forms ``forms``
    ``(n + 1, nodes, 3)`` marched at the ``n + 1`` :func:`lobatto_points`.

    Args:
        forms: the model's 2D forms at the scored nodes (``T11, T12, T22``), one stack per
            Lobatto point.
        objective: the objective of stacks of forms ``(p, nodes, 3) -> (p,)``.
        tolerance: the estimate's tolerance on f; the minimiser is found to 1 % of it.
    """
    degree = forms.shape[0] - 1
    coefficients = chebyshev_coefficients(forms)

    def on_series(modes: int) -> Callable[[np.ndarray], np.ndarray]:
        def evaluate(points: np.ndarray) -> np.ndarray:
            basis = chebyshev_basis(points, degree)[:, :modes]
            return objective(np.tensordot(basis, coefficients[:modes], axes=(1, 0)))
        return evaluate

    fraction, value = minimise_cheap(on_series(degree + 1), 0.01 * tolerance)
    shorter, _ = minimise_cheap(on_series(degree + 1 - DROPPED_MODES), 0.01 * tolerance)
    return Interpolated(fraction=fraction, value=value, shorter_fraction=shorter,
                        accepted=abs(fraction - shorter) <= ACCEPTED_SHARE * tolerance)
