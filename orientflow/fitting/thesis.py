"""The thesis's Chapter 4 as one call: score Nadler, fit linear-zeta jointly on the four
cases, score the fitted law per case, and tabulate like Tables 4.1-4.3
(:func:`thesis_comparison`, :class:`ThesisComparison`)."""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from orientflow.fitting.driver import fit
from orientflow.fitting.inlet import prepare_inlets, with_fractions
from orientflow.fitting.results import FitResult, markdown_row, parameter_cells
from orientflow.laws.base import Law
from orientflow.laws.linear_zeta import LinearZeta
from orientflow.laws.nadler import Nadler
from orientflow.optimizers.base import Optimizer
from orientflow.scenes.io import load_scene
from orientflow.scenes.scene import Scene
from orientflow.schemes.march import solve
from orientflow.schemes.options import solve_arguments
from orientflow.scores import Scores, score

THESIS_SCENES = ("rice_10mm", "rice_15mm", "lentil_10mm", "lentil_15mm")

log = logging.getLogger(__name__)


@dataclass
class ThesisComparison:
    """Nadler vs the fitted linear-zeta law per scene, shaped like thesis Tables 4.1-4.3.

    Attributes:
        scene_names: the cases, table column order.
        synthetic: True when every scene says so in its provenance.
        nadler, start, fitted: per-scene ``Scores`` of the Nadler law, the start law (Table
            4.1's values by default) and the fitted law.
        start_law: the fit's start point.
        fit: the joint :class:`~orientflow.fitting.results.FitResult`.
        r_g: shape ratio per scene.
        truths: each scene's ``provenance["truth"]`` (None where absent).
    """

    scene_names: list[str]
    synthetic: bool
    nadler: list[Scores]
    start: list[Scores]
    fitted: list[Scores]
    start_law: Law
    fit: FitResult
    r_g: list[float]
    truths: list[dict[str, Any] | None] = field(default_factory=list)
    # Fits before the last when the inlets' f and the fit were alternated (inlet_rounds).
    earlier_rounds: list[FitResult] = field(default_factory=list)
    # The scenes the last round fitted, with the inlets it fitted with (the global checks
    # of the fit refit on these).
    fit_scenes: list[Scene] = field(default_factory=list)

    @property
    def improvement_percent(self) -> np.ndarray:
        """Table 4.3: ``100 (E_A Nadler - E_A fitted) / E_A Nadler`` per scene."""
        nadler = np.array([s.e_a for s in self.nadler])
        return 100.0 * (nadler - np.array([s.e_a for s in self.fitted])) / nadler

    def eq320(self) -> dict[str, float]:
        """Largest eq. 3.20 violation of the start and fitted laws on these scenes."""
        return {"start": self.start_law.eq320_violation(self.r_g),
                "fitted": self.fit.best_law.eq320_violation(self.r_g)}

    def scalars(self) -> dict[str, float]:
        """``e_a_nadler/<scene>``, ``e_a_fitted/<scene>``, ``improvement_percent/<scene>``,
        their means and the eq. 3.20 violations, for the run's scalars."""
        out: dict[str, float] = {}
        for k, name in enumerate(self.scene_names):
            out[f"e_a_nadler/{name}"] = self.nadler[k].e_a
            out[f"e_a_start/{name}"] = self.start[k].e_a
            out[f"e_a_fitted/{name}"] = self.fitted[k].e_a
            out[f"improvement_percent/{name}"] = float(self.improvement_percent[k])
        out["improvement_percent_mean"] = float(self.improvement_percent.mean())
        out.update({f"eq320_violation_{k}": v for k, v in self.eq320().items()})
        return out

    def truth(self) -> dict[str, float] | None:
        """The generating parameters when every scene was made by the same truth law of the
        fitted law's class (``provenance["truth"]``), else None."""
        truths = self.truths
        if not truths or any(t != truths[0] for t in truths):
            return None
        truth = truths[0] or {}
        if truth.get("law") != self.fit.best_law.name:
            return None
        return dict(truth.get("parameters", {})) or None

    def _truth_row(self, names: list[str]) -> list[str]:
        truth = self.truth()
        if truth is None or set(truth) != set(names):
            return []
        return ["| generating truth (scene provenance) | "
                + " | ".join(f"{truth[n]:.5g}" for n in names) + " | |"]

    def markdown(self) -> str:
        """The tables as Markdown, labelled SYNTHETIC when the scenes are."""
        label = "SYNTHETIC scenes" if self.synthetic else "scenes"
        fit = self.fit
        head = "| | " + " | ".join(self.scene_names) + " |"
        rule = "|---" * (len(self.scene_names) + 1) + "|"

        names = fit.parameter_names
        violation = self.eq320()
        lines = [
            f"**Fitted parameters on {label}** (like thesis Table 4.1; one parameter set for "
            f"all cases, {fit.reduce} {fit.objective} over {len(self.scene_names)} scenes, "
            f"{fit.optimizer_name}, "
            + (f"{len(self.earlier_rounds) + 1} rounds with the inlets' f re-estimated "
               f"before each, {sum(r.n_evaluations for r in self.earlier_rounds)} + "
               if self.earlier_rounds else "")
            + f"{fit.n_evaluations - sum(r.n_evaluations for r in self.earlier_rounds)} "
            f"evaluations, {fit.n_failures} "
            f"penalised, stopped by {fit.stop_reason or 'budget'}, "
            f"{fit.wall_time_s + sum(r.wall_time_s for r in self.earlier_rounds):.0f} s)",
            "",
            "| | " + " | ".join(names) + " | eq. 3.20 violation |",
            "|---" * (len(names) + 2) + "|",
            markdown_row("start (thesis Table 4.1)", [
                *parameter_cells(self.start_law.values, names), f"{violation['start']:.3g}"]),
            markdown_row(f"fitted ({label})", [
                *parameter_cells(fit.best_law.values, names), f"{violation['fitted']:.3g}"]),
            *self._truth_row(names),
            *(["", "Inlet fractions f fitted with the law: "
               + ", ".join(f"{name} {f:.3f}" for name, f in fit.inlet_fractions.items())]
              if fit.inlet_fractions else []),
            "",
            f"**E_A per case on {label}** (like thesis Table 4.2; eq. 4.5 over the analysis "
            f"window, representation {self.fitted[0].representation}: "
            f"{'2D trace-1 T' if self.fitted[0].representation == 'T' else '2D traceless Q'}"
            "; each law with its own inlet out-of-plane fraction)",
            "",
            head, rule,
            markdown_row("E_A Nadler", [f"{100 * s.e_a:.2f} %" for s in self.nadler]),
            markdown_row("E_A linear-zeta, Table 4.1",
                         [f"{100 * s.e_a:.2f} %" for s in self.start]),
            markdown_row("E_A linear-zeta, fitted",
                         [f"{100 * s.e_a:.2f} %" for s in self.fitted]),
            markdown_row("Err Nadler", [f"{s.err:.1f}" for s in self.nadler]),
            markdown_row("Err linear-zeta, fitted", [f"{s.err:.1f}" for s in self.fitted]),
            "",
            f"**Improvement of the fitted law over Nadler on {label}** (like thesis Table "
            "4.3: (E_A Nadler - E_A fitted) / E_A Nadler)",
            "",
            head, rule,
            markdown_row("improvement", [f"{v:.2f} %" for v in self.improvement_percent]),
            "",
            f"Mean improvement {self.improvement_percent.mean():.2f} %."
            + (" These scenes are synthetic: their measurement was generated by a declared "
               "truth law (see each scene's provenance), so the numbers test the pipeline and "
               "say nothing about real rice or lentils." if self.synthetic else ""),
        ]
        return "\n".join(lines) + "\n"


def joined_history(rounds: Sequence[FitResult]) -> dict[str, np.ndarray]:
    """The histories of fits in a row as one, in evaluation order, with ``"round"``
    ``(n_eval,)`` saying which fit (0, 1, ...) made each row and ``"best_objective"``
    the running minimum over all of them."""
    keys = [key for key in rounds[0].history if key != "best_objective"]
    history = {key: np.concatenate([r.history[key] for r in rounds]) for key in keys}
    history["round"] = np.concatenate([np.full(r.n_evaluations, k)
                                       for k, r in enumerate(rounds)])
    history["best_objective"] = np.minimum.accumulate(history["objective"])
    return history


def _score_all(scenes: Sequence[Scene], law: Law, solve_options: dict[str, Any],
               representation: str = "T", inlet_fraction: float | str = "keep"
               ) -> list[Scores]:
    """Scores of ``law`` on every scene, the inlets chosen for ``law`` first
    (:func:`orientflow.fitting.inlet.prepare_inlets` with ``inlet_fraction``)."""
    scenes = prepare_inlets(list(scenes), law, solve_options, inlet_fraction,
                            representation=representation)
    # The same (compiled where available, thesis_comparison's default) path as the fit's
    # evaluations, so a scene's score here is exactly the one the fit saw.
    scheme, options = solve_arguments(solve_options)
    out = []
    for scene in scenes:
        scores = score(solve(scene, law, scheme, options), scene, representation)
        if scores is None:
            raise ValueError(f"scene {scene.name!r} has no measurement to score against")
        out.append(scores)
    return out


def above_nadler(fitted: Sequence[Any], nadler: Sequence[Any], objective: str, reduce: str
                 ) -> str | None:
    """A warning when the fitted law's objective over the scenes (``fitted``, ``nadler``:
    per-scene :class:`~orientflow.scores.Scores`, or anything with the objective's
    attribute) is above Nadler's, a law with no parameters; else None."""
    combine = np.mean if reduce == "mean" else np.sum
    value = float(combine([getattr(scores, objective) for scores in fitted]))
    reference = float(combine([getattr(scores, objective) for scores in nadler]))
    if not value > reference:
        return None
    return (f"the fitted law's {reduce} {objective} ({value:.4g}) is above Nadler's "
            f"({reference:.4g}), a law with no parameters: the fit most likely ended in a "
            "local minimum; search more widely (optimizer.explore, optimizer.starts with "
            "optimizer.refine, another optimizer.seed) and compare the minima")


def thesis_comparison(
    scenes: Sequence[Scene] | None = None,
    start: Law | None = None,
    optimizer: Optimizer | str = "nelder_mead",
    *,
    solve_options: dict[str, Any] | None = None,
    inlet: float | str = "fit",
    inlet_rounds: int = 1,
    **fit_options: Any,
) -> ThesisComparison:
    """Thesis Chapter 4 in one call: score Nadler, fit the linear-zeta law jointly to all
    scenes, score the fitted law per scene.

    Args:
        scenes: the cases (default: the packaged ``THESIS_SCENES``, which are SYNTHETIC).
        start: the law to fit, at its start values (default ``LinearZeta()``: Table 4.1).
        optimizer: see :func:`~orientflow.fitting.driver.fit`.
        solve_options: keyword arguments of :func:`orientflow.solve` for scoring and fit.
        inlet: the out-of-plane fraction of round-trip-lifted inlets
            (:func:`orientflow.fitting.inlet.prepare_inlets`): ``"fit"`` (default: estimated per
            scene for each law scored, and for the start law before the fit), ``"keep"`` or
            a number.
        inlet_rounds: fits in a row, each from the previous best law with the inlets' f
            re-estimated for it (1: one fit; with ``inlet_fraction="fit"``, the default of
            the fit, the fractions are fitted with the law and one round is enough).  The
            returned fit is the last round's, its history that of every round in order
            (:func:`joined_history`, ``"round"`` says which).
        **fit_options: passed to :func:`~orientflow.fitting.driver.fit` (objective, reduce,
            num_workers, representation, ...).

    Returns:
        The :class:`ThesisComparison`; ``.markdown()`` gives the tables.
    """
    scenes = [load_scene(name) for name in THESIS_SCENES] if scenes is None else list(scenes)
    start = LinearZeta() if start is None else start
    options = dict(solve_options or {})
    # The workflow's single solves (the inlets' estimates for Nadler and the start law, about
    # 90 solves, and the scores) use the compiled kernels the fit loads anyway: a linear-zeta
    # solve of a thesis scene costs about a third of numpy's (docs/fitting.md).
    if options.get("compiled") is None:
        options["compiled"] = True
    representation = fit_options.get("representation", "T")
    nadler = _score_all(scenes, Nadler(), options, representation, inlet)
    fit_scenes = prepare_inlets(scenes, start, options, inlet,
                                representation=representation)
    # The start law is scored with the inlets chosen for it, the fit's start.
    start_scores = _score_all(fit_scenes, start, options, representation, "keep")
    rounds = [fit(fit_scenes, start, optimizer, solve_options=options, **fit_options)]
    for _ in range(int(inlet_rounds) - 1):
        # Alternate: the inlets' f for the law found so far, then fit again from it.
        fit_scenes = prepare_inlets(scenes, rounds[-1].best_law, options, inlet,
                                    representation=representation)
        rounds.append(fit(fit_scenes, rounds[-1].best_law, optimizer, solve_options=options,
                          **fit_options))
    result = rounds[-1]
    if len(rounds) > 1:
        result = dataclasses.replace(result, history=joined_history(rounds),
                                     n_evaluations=sum(r.n_evaluations for r in rounds))
    earlier = rounds[:-1]
    if result.inlet_fractions:
        # The fit's own inlet fractions, not a new estimate, score the fitted law.
        fit_scenes = with_fractions(fit_scenes, result.inlet_fractions)
        fitted = _score_all(with_fractions(scenes, result.inlet_fractions), result.best_law,
                            options, representation, "keep")
    else:
        fitted = _score_all(scenes, result.best_law, options, representation, inlet)
    # A seeded global phase can miss the basin (docs/fitting.md, "The thesis preset": the
    # fourth session's CMA-ES exploration with seed 1 ended at 2.5 times Nadler's mean
    # Err): say so beside the tables.
    warning = above_nadler(fitted, nadler, result.objective, result.reduce)
    if warning is not None:
        log.warning("thesis: %s", warning)
        result = dataclasses.replace(result, warnings=[*result.warnings, warning])
    return ThesisComparison(
        scene_names=[scene.name for scene in scenes],
        synthetic=all(bool(scene.provenance.get("synthetic")) for scene in scenes),
        nadler=nadler, start=start_scores, fitted=fitted, start_law=start, fit=result,
        r_g=[scene.r_g for scene in scenes],
        truths=[scene.provenance.get("truth") for scene in scenes], earlier_rounds=earlier,
        fit_scenes=list(fit_scenes),
    )

