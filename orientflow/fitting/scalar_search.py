"""Brent's bounded search for the minimum of a scalar function on an interval, written out
(scipy's ``fminbound``, step for step) so that a run does not import scipy.optimize for it."""

from __future__ import annotations

import math
from collections.abc import Callable

# The golden section's fraction of an interval, and the relative resolution of a double.
_GOLDEN = 0.5 * (3.0 - math.sqrt(5.0))
_SQRT_EPS = math.sqrt(2.2e-16)


def bounded_search(function: Callable[[float], float], low: float, high: float,
                   tolerance: float, max_evaluations: int = 500) -> float:
    """The minimiser of ``function`` on ``[low, high]`` by Brent's bounded search (golden
    sections and parabolic steps, never at the bounds), to ``tolerance`` in x.

    The algorithm of ``scipy.optimize.minimize_scalar(method="bounded")`` (Brent 1973,
    ``fminbound``), step for step: the same points are evaluated in the same order, so the
    estimate is the one scipy's search gives; written out so that a run does not import
    scipy.optimize for it (about 0.4 s of CPU, docs/speed.md).
    """
    a, b = low, high
    x = far = near = a + _GOLDEN * (b - a)  # best, third best, second best
    fx = f_far = f_near = function(x)
    evaluations = 1
    step = previous = 0.0
    middle = 0.5 * (a + b)
    tol1 = _SQRT_EPS * abs(x) + tolerance / 3.0
    tol2 = 2.0 * tol1
    while abs(x - middle) > tol2 - 0.5 * (b - a):
        golden = True
        if abs(previous) > tol1:  # try a parabola through the three best points
            golden = False
            r = (x - near) * (fx - f_far)
            q = (x - far) * (fx - f_near)
            p = (x - far) * q - (x - near) * r
            q = 2.0 * (q - r)
            if q > 0.0:
                p = -p
            q = abs(q)
            r, previous = previous, step
            if abs(p) < abs(0.5 * q * r) and q * (a - x) < p < q * (b - x):
                step = (p + 0.0) / q
                candidate = x + step
                if (candidate - a) < tol2 or (b - candidate) < tol2:
                    step = tol1 * (1.0 if middle - x >= 0.0 else -1.0)
            else:
                golden = True
        if golden:
            previous = (a - x) if x >= middle else (b - x)
            step = _GOLDEN * previous
        u = x + (1.0 if step >= 0.0 else -1.0) * max(abs(step), tol1)
        fu = function(u)
        evaluations += 1
        if fu <= fx:
            if u >= x:
                a = x
            else:
                b = x
            far, f_far, near, f_near, x, fx = near, f_near, x, fx, u, fu
        else:
            if u < x:
                a = u
            else:
                b = u
            if fu <= f_near or near == x:
                far, f_far, near, f_near = near, f_near, u, fu
            elif fu <= f_far or far == x or far == near:
                far, f_far = u, fu
        middle = 0.5 * (a + b)
        tol1 = _SQRT_EPS * abs(x) + tolerance / 3.0
        tol2 = 2.0 * tol1
        if evaluations >= max_evaluations:
            break
    return x
