"""The inlet row of a measured scene: its out-of-plane share, a per-scene nuisance.

A measurement gives 2D tensors; the march needs 3D ones on the inlet row.  The default lift
(:func:`orientflow.projections.lift_round_trip`) inverts the projection exactly, and leaves
one thing unmeasured: the out-of-plane share ``A33 = f * 2 lambda_min(T)``, with one scalar
``f`` in [0, 1] per scene.  It matters downstream (on analytic twins the true law's E_A goes
from well under 1 % at the right f to 5-13 % at f = 0 or 1, docs/lifts.md), so it is estimated
like a parameter: :func:`estimate_fraction` picks the f that makes a law fit the scene's
measurement best, the app does that per scene by default (``inlet.fraction=fit``), and a fit
can re-estimate it for the fitted law.

Only scenes whose inlet was lifted with the round-trip lift (``provenance["inlet_lift"]``
says so) have an f to estimate; a scene with a given 3D inlet keeps it.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from orientflow.fitting.inlet_polynomial import interpolated_minimum, lobatto_points
from orientflow.fitting.scalar_search import bounded_search
from orientflow.fitting.window import fitting_scene
from orientflow.laws import Law
from orientflow.projections import lift_round_trip, project_2d, to_symmetry_axis
from orientflow.scenes.scene import Scene
from orientflow.schemes import inlet_batch, kernels
from orientflow.schemes.inlet_batch import InletBatch
from orientflow.schemes.march import DEFAULT_SCHEME, SolverError, solve
from orientflow.schemes.numpy_march import set_up
from orientflow.schemes.options import SolveOptions, solve_arguments
from orientflow.schemes.registry import make_scheme
from orientflow.schemes.spaces import choose_space
from orientflow.scores import NodeObjective, components, score, scored_nodes
from orientflow.solution import Solution
from orientflow.tensors import check_realisable

log = logging.getLogger(__name__)

# Tolerance of the bounded scalar search on f (absolute, in units of f).
FRACTION_TOLERANCE = 2e-3
# The objective of a trial that failed or could not be scored.
WORST = 1e300


def has_lifted_inlet(scene: Scene) -> bool:
    """True when ``scene``'s inlet was lifted from its measured first row by the round-trip
    lift, so that its out-of-plane fraction can be re-chosen."""
    lift = scene.provenance.get("inlet_lift") or {}
    return lift.get("method") == "round_trip" and scene.measurement is not None


def relift(scene: Scene, fraction: float) -> Scene:
    """``scene`` with its inlet lifted again from its measured first row with ``fraction``.

    Args:
        scene: a scene with a measurement (row 0 must be measured).
        fraction: the round-trip lift's out-of-plane fraction f in [0, 1].

    Returns:
        A new scene sharing every array but ``A_inlet``; ``provenance["inlet_lift"]`` holds
        the new lift's report.
    """
    lifted = lift_round_trip(_measured_inlet(scene), fraction)
    provenance = dict(scene.provenance)
    provenance["inlet_lift"] = {**(scene.provenance.get("inlet_lift") or {}), **lifted.report()}
    return dataclasses.replace(scene, A_inlet=lifted.A, provenance=provenance)


def _measured_inlet(scene: Scene) -> np.ndarray:
    """The measured first row of ``scene`` as 2D tensors about the symmetry axis."""
    if scene.measurement is None:
        raise ValueError(f"scene {scene.name!r} has no measurement to lift its inlet from")
    return to_symmetry_axis(scene.measurement[0], scene.r_g, scene.measurement_convention)


def _lifted_inlets(scene: Scene, fractions: list[float]) -> np.ndarray:
    """The inlet rows ``(k, nx, 3, 3)`` that :func:`relift` gives ``scene`` for each of
    ``fractions``, without making a scene of each (a scene checks its fields when made:
    about as costly as a numpy march of a few rows)."""
    measured = _measured_inlet(scene)
    inlets = []
    for fraction in fractions:
        A = lift_round_trip(measured, fraction).A
        # A scene repairs an inlet that is realisable only within its stored precision;
        # the lift's are realisable to round-off, but if not, take the scene's repair.
        if check_realisable(A).n_failing:
            A = relift(scene, fraction).A_inlet
        inlets.append(A)
    return np.stack(inlets)


@dataclasses.dataclass
class FractionEstimate:
    """The outcome of :func:`estimate_fraction`.

    Attributes:
        fraction: the best f in [0, 1].
        value: the objective there.
        n_solves: solves spent.
        objective: ``"e_a"`` or ``"err"``; ``representation``: the 2D form of E_A.
        method: how f was searched.
    """

    fraction: float
    value: float
    n_solves: int
    objective: str
    representation: str
    method: str = "bounded scalar search (Brent) on [0, 1]"

    def report(self) -> dict[str, Any]:
        return {"fraction_estimated_by": f"{self.objective} ({self.representation}) of the "
                                         f"run's law, {self.method}",
                "objective_value": self.value, "n_solves": self.n_solves}


def estimate_fraction(scene: Scene, law: Law,
                      solve_options: SolveOptions | dict[str, Any] | None = None, *,
                      scheme: Any = None,
                      objective: str = "e_a", representation: str = "T",
                      tolerance: float = FRACTION_TOLERANCE) -> FractionEstimate:
    """The out-of-plane fraction f of the inlet lift that fits ``scene`` best under ``law``.

    Minimises ``objective`` of the solution against the measurement over f in [0, 1], on
    the rows that can reach the analysis window only.  Where the trial solves run on the
    numpy path and :func:`orientflow.schemes.inlet_batch.supports` the problem (the default
    semi-Lagrangian scheme with a law that does not depend on A), the trial inlets are
    marched together (:class:`~orientflow.schemes.inlet_batch.InletBatch`): first those
    at the 13 Lobatto points of [0, 1], and the estimate is the minimiser of the objective
    on the Chebyshev interpolant in f of their solutions (:func:`_interpolated_estimate`,
    :mod:`orientflow.fitting.inlet_polynomial`) where its error estimate accepts it; else
    a search on grids (:func:`grid_search`) seeded with those 13.  Otherwise one solve at
    a time by a bounded scalar search (Brent, :func:`bounded_search`).  The searches'
    estimate is the best fraction evaluated; each is within ``tolerance``.  A solve that
    fails costs the worst value, so the search moves away from it.

    Args:
        scene: a scene with a round-trip-lifted inlet (:func:`has_lifted_inlet`).
        law: the law to solve with.
        solve_options: a :class:`~orientflow.schemes.options.SolveOptions` or the keyword
            arguments of :func:`orientflow.solve`.
        scheme: the scheme when ``solve_options`` names none (None: the default).
        objective: ``"e_a"`` (eq. 4.5) or ``"err"`` (thesis 3.3).
        representation: the 2D form of E_A (``"T"`` or ``"Q"``).
        tolerance: absolute tolerance on f.

    Returns:
        The :class:`FractionEstimate`.
    """
    if not has_lifted_inlet(scene):
        raise ValueError(f"scene {scene.name!r} has no round-trip-lifted inlet whose "
                         "out-of-plane fraction could be estimated")
    if objective not in ("e_a", "err"):
        raise ValueError(f"objective must be 'e_a' or 'err', got {objective!r}")
    scheme, chosen = solve_arguments(solve_options, scheme)
    cut, options = fitting_scene(scene, dataclasses.replace(chosen, on_failure="mask"))
    values: dict[float, float] = {}

    def value(fraction: float) -> float:
        fraction = float(np.clip(fraction, 0.0, 1.0))
        try:
            with np.errstate(all="ignore"):
                trial = relift(cut, fraction)
                result = getattr(score(solve(trial, law, scheme, options), trial,
                                       representation), objective)
        except (SolverError, ValueError, FloatingPointError, np.linalg.LinAlgError):
            result = np.inf
        values[fraction] = _finite_or_worst(result)
        return values[fraction]

    batch = _batch(cut, law, scheme, options)
    if batch is None:
        method = "bounded scalar search (Brent) on [0, 1]"
        bounded_search(value, 0.0, 1.0, tolerance)
        # The bounded search never evaluates the end points; they are the physical extremes
        # (no out-of-plane share, or a minor in-plane eigenvalue of 0), so try them too.
        for end in (0.0, 1.0):
            value(end)
    else:
        interpolated = _interpolated_estimate(cut, batch, objective, representation,
                                              tolerance, values)
        if interpolated is not None:
            return interpolated
        method = "grid search on [0, 1], inlets marched together"

        def many(fractions: list[float]) -> list[float]:
            try:
                with np.errstate(all="ignore"):
                    solutions = batch.march(_lifted_inlets(cut, fractions))
                    results = _objectives(solutions, cut, objective, representation)
            except (SolverError, ValueError, FloatingPointError, np.linalg.LinAlgError):
                # One trial spoilt the batch: each alone, so that only it costs the worst.
                return [value(fraction) for fraction in fractions]
            values.update(zip(fractions, results, strict=True))
            return results

        grid_search(many, tolerance, known=dict(values))
    best = min(values, key=values.__getitem__)
    return FractionEstimate(fraction=best, value=values[best], n_solves=len(values),
                            objective=objective, representation=representation,
                            method=method)


def _batch(cut: Scene, law: Law, scheme: Any, options: SolveOptions) -> InletBatch | None:
    """The batch that marches the trial inlets of ``cut`` together, or None where the trial
    solves would not run on the numpy path (``compiled``, or the kernels' ``auto`` rule)
    or the batch march does not support the problem."""
    ny, nx = cut.shape
    if options.compiled or kernels.wanted(ny * nx * options.substeps, options.compiled):
        return None
    stepper = make_scheme(DEFAULT_SCHEME if scheme is None else scheme)
    try:
        # The trials' realisability is what matters, not the report of a check per solve.
        setup = set_up(cut, law, stepper, dataclasses.replace(options, check=False))
    except SolverError:
        return None
    # Every trial inlet must lie in the prepared state space (planar or general): the lift
    # changes the out-of-plane share only, but the extremes are asked.
    spaces = {type(choose_space(setup.kinematics, A, options.space))
              for A in _lifted_inlets(cut, [0.0, 1.0])}
    if not inlet_batch.supports(setup) or spaces != {type(setup.space)}:
        return None
    return InletBatch(setup)


def _interpolated_estimate(cut: Scene, batch: InletBatch, objective: str,
                           representation: str, tolerance: float,
                           values: dict[float, float]) -> FractionEstimate | None:
    """The estimate of :func:`~orientflow.fitting.inlet_polynomial.interpolated_minimum`:
    the inlets at the Lobatto points of [0, 1] marched together once, the solutions' 2D
    forms at the scored nodes interpolated in f, the objective minimised on the
    interpolant.  None where that does not apply: a march raised, the inlets' solutions
    differ in their valid nodes (a failure acted on some), a form is not finite, or the
    interpolant's error estimate exceeds a quarter of ``tolerance``; ``values`` then holds
    the objective at the points marched, for the grid search that follows."""
    points = [float(x) for x in lobatto_points()]
    try:
        with np.errstate(all="ignore"):
            solutions = batch.march(_lifted_inlets(cut, points))
    except (SolverError, ValueError, FloatingPointError, np.linalg.LinAlgError):
        return None
    valid = solutions[0].valid
    nodes = scored_nodes(cut, valid)
    with np.errstate(all="ignore"):
        forms = np.stack([components(project_2d(solution.A[nodes]))
                          for solution in solutions])
    if (not nodes.any() or any(not np.array_equal(s.valid, valid) for s in solutions[1:])
            or not np.isfinite(forms).all()):
        with np.errstate(all="ignore"):
            values.update(zip(points, _objectives(solutions, cut, objective, representation),
                              strict=True))
        return None
    with np.errstate(all="ignore"):
        measure = NodeObjective(cut, nodes, objective, representation)
        marched = measure.values(forms)
        values.update({x: _finite_or_worst(v) for x, v in zip(points, marched, strict=True)})
        found = interpolated_minimum(forms, measure.values, tolerance)
    if not (found.accepted and np.isfinite(found.value)):
        log.debug("%s: the inlet fraction's interpolant was not accepted (f %.5f, %.5f "
                  "without its top modes); searching on grids", cut.name, found.fraction,
                  found.shorter_fraction)
        return None
    return FractionEstimate(
        fraction=found.fraction, value=found.value, n_solves=len(points),
        objective=objective, representation=representation,
        method=f"minimum of the Chebyshev interpolant in f of {len(points)} inlets at the "
               "Lobatto points of [0, 1], marched together")


def _objectives(solutions: list[Solution], cut: Scene, objective: str,
                representation: str) -> list[float]:
    """``objective`` of each of ``solutions`` against ``cut`` (:func:`score`; a score reads
    the measurement and the window, not the inlet), the worst value (:data:`WORST`) where it is
    not finite or cannot be scored (no valid node left in the window)."""
    results = []
    for solution in solutions:
        try:
            result = float(getattr(score(solution, cut, representation), objective))
        except (ValueError, FloatingPointError, np.linalg.LinAlgError):
            result = np.inf
        results.append(_finite_or_worst(result))
    return results


def _finite_or_worst(value: float) -> float:
    """``value``, or the worst value :data:`WORST` where it is not finite (a failed or
    unscorable trial), so that a search moves away from it."""
    return float(value) if np.isfinite(value) else WORST


# The grid search's grids: a coarse one over [0, 1] (its end points included: they are the
# physical extremes, no out-of-plane share or a minor in-plane eigenvalue of 0), then fine
# ones of spacing tolerance / 2 around the best point so far.
COARSE_POINTS = 11
FINE_POINTS = 21


def grid_search(evaluate: Callable[[list[float]], list[float]], tolerance: float,
                max_rounds: int = 20, known: dict[float, float] | None = None) -> float:
    """The minimiser on [0, 1], to ``tolerance``, of a function evaluated a list of points
    at a time (``evaluate(points) -> values``, in order).

    A coarse grid of ``COARSE_POINTS`` over [0, 1]; then a grid of ``FINE_POINTS`` of
    spacing ``tolerance / 2`` centred on the vertex of the parabola through the best coarse
    point and its neighbours, moved on to the best point while that lies at an edge of
    what was evaluated, until the best point's neighbours are one fine spacing away (or it
    is an end of [0, 1]).  For a unimodal function the minimiser then lies within one fine
    spacing of the best point; points are never evaluated twice.  ``known``: values already
    evaluated (point -> value), taken as evaluated points.
    """
    known = dict(known or {})

    def run(points: np.ndarray) -> None:
        # sorted(set()), not np.unique: that imports numpy.ma (18 ms, docs/speed.md).
        new = [x for x in sorted({float(x) for x in np.clip(points, 0.0, 1.0)}) if x not in known]
        if new:
            known.update(zip(new, evaluate(new), strict=True))

    run(np.linspace(0.0, 1.0, COARSE_POINTS))
    step = 0.5 * tolerance
    offsets = step * (np.arange(FINE_POINTS) - (FINE_POINTS - 1) // 2)
    centre = _vertex(known)
    for _ in range(max_rounds):
        run(centre + offsets)
        points = sorted(known)
        j = min(range(len(points)), key=lambda index: known[points[index]])
        x = points[j]
        close = step * (1.0 + 1e-9)
        left = x == 0.0 or (j > 0 and x - points[j - 1] <= close)
        right = x == 1.0 or (j + 1 < len(points) and points[j + 1] - x <= close)
        if left and right:
            return x
        centre = x
    return min(known, key=known.__getitem__)


def _vertex(known: dict[float, float]) -> float:
    """The vertex of the parabola through the best of the ``known`` points and its two
    neighbours, kept between them (the best point itself at an end of [0, 1])."""
    points = sorted(known)
    j = min(range(len(points)), key=lambda index: known[points[index]])
    if j == 0 or j == len(points) - 1:
        return points[j]
    (a, fa), (b, fb), (c, fc) = ((x, known[x]) for x in points[j - 1:j + 2])
    numerator = (b - a) ** 2 * (fb - fc) - (b - c) ** 2 * (fb - fa)
    denominator = (b - a) * (fb - fc) - (b - c) * (fb - fa)
    if not (denominator != 0.0 and math.isfinite(numerator / denominator)):
        return b
    return min(max(b - 0.5 * numerator / denominator, a), c)


def prepare_inlets(scenes: list[Scene], law: Law, solve_options: dict[str, Any],
                   fraction: float | str, *, objective: str = "e_a",
                   representation: str = "T") -> list[Scene]:
    """The run's scenes with the inlet fraction chosen as ``fraction`` says.

    Args:
        scenes: the run's scenes; those without a round-trip-lifted inlet are returned as
            they are.
        law: the law the run solves with (used by ``"fit"``).
        solve_options: keyword arguments of :func:`orientflow.solve`.
        fraction: ``"fit"`` (estimate f per scene for ``law``, :func:`estimate_fraction`),
            ``"keep"`` (the scene's own lift, e.g. the file's), or a number in [0, 1].
        objective, representation: of the estimate.

    Returns:
        The scenes, in order; estimated ones carry the estimate in
        ``provenance["inlet_lift"]`` and it is logged.
    """
    if fraction == "keep":
        return list(scenes)
    out = []
    for scene in scenes:
        if not has_lifted_inlet(scene):
            out.append(scene)
            continue
        if fraction == "fit":
            estimate = estimate_fraction(scene, law, solve_options, objective=objective,
                                         representation=representation)
            new = relift(scene, estimate.fraction)
            new.provenance["inlet_lift"].update(estimate.report())
            log.info("%s: inlet out-of-plane fraction f = %.3f estimated for %s (%s %.4g, "
                     "%d solves)", scene.name, estimate.fraction, law.name, objective,
                     estimate.value, estimate.n_solves)
            if estimate.fraction >= 1.0 - FRACTION_TOLERANCE:
                # f = 1 is the extreme (a minor in-plane eigenvalue of 0): the estimate
                # stopped at its bound, so the best fraction may lie beyond what a lift can be.
                log.warning("%s: the inlet fraction f was estimated at its upper bound 1 for "
                            "%s: the measured inlet and this law disagree (try another law, "
                            "or set inlet.fraction to a value you know)", scene.name,
                            law.name)
        else:
            try:
                value = float(fraction)
            except (TypeError, ValueError):
                raise ValueError(f"inlet.fraction must be 'fit', 'keep' or a number in [0, 1], "
                                 f"got {fraction!r}") from None
            new = relift(scene, value)
        out.append(new)
    return out


def lifted_fraction(scene: Scene) -> float:
    """The out-of-plane fraction f of ``scene``'s round-trip-lifted inlet (in [0, 1])."""
    lift = scene.provenance.get("inlet_lift") or {}
    if lift.get("method") != "round_trip" or "fraction" not in lift:
        raise ValueError(f"scene {scene.name!r} has no round-trip-lifted inlet with a fraction")
    return float(np.clip(float(lift["fraction"]), 0.0, 1.0))


def with_fractions(scenes: list[Scene], fractions: dict[str, float]) -> list[Scene]:
    """``scenes`` with the inlet of each scene named in ``fractions`` lifted again with its
    fraction (e.g. a fit's ``inlet_fractions``); the others as they are."""
    return [relift(scene, fractions[scene.name]) if scene.name in fractions else scene
            for scene in scenes]
