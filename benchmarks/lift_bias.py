"""Twin experiments on the inlet lift: the bias each lift puts into scores and fitted laws.

Part A (analytic twins, noise-free): the exact 3D field of a known law (Nadler; linear-zeta
at lam_a 1.2, lam_b 0.9, psi_a 0.05, psi_b 0.6, psi_c 0.08) on the thesis-grid kinematic
hopper, solved on a twice finer grid with the exact gradient, projected to 2D and imported as
a plain .npz would be (no 3D inlet, finite-difference gradients).  The true law's E_A with
each lift is its bias: the thesis lift (eq. 3.16), the fixed share (A33 = 1/3, in-plane part
scaled), the round-trip lift at f = 0, 1/3 (the uniaxial rule, the files' default) and 1, and
the round-trip lift with f estimated per scene for the law (the app's default).

Part B (packaged scenes, with their noise): the joint fit of the truth law's identifiable
parameters (lam_0, lam_1, psi_0, psi_1 of orientflow.synthetic.truth.SceneTruth, psi_q and
psi_r held) to the four thesis scenes, from a start away from the truth, once per lift; for
the round-trip lift with f estimated, f and the law are alternated (f for the start law,
fit, f for the fitted law, fit again from there).  Reports the recovered parameters, the
mean E_A of the fitted law and of the truth (the noise floor) under that lift.

    nice .venv/bin/python benchmarks/lift_bias.py            # both parts (~10 min, 2 cores)
    .venv/bin/python benchmarks/lift_bias.py --quick          # seconds: tiny grids, budgets
Progress goes to stderr, Markdown tables to stdout (docs/lifts.md).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from _common import quick_argument

import orientflow as of
from orientflow.fitting.driver import fit
from orientflow.fitting.inlet import estimate_fraction, prepare_inlets, relift
from orientflow.laws import LinearZeta, Nadler
from orientflow.optimizers import NelderMead
from orientflow.projections import to_symmetry_axis
from orientflow.scenes.importers import from_arrays
from orientflow.synthetic.generate import analytic_twin
from orientflow.synthetic.truth import SceneTruth

LINEAR_ZETA_TRUTH = {"lam_a": 1.2, "lam_b": 0.9, "psi_a": 0.05, "psi_b": 0.6, "psi_c": 0.08}
LIFTS = (("thesis (eq. 3.16)", "thesis", {}),
         ("fixed share A33 = 1/3", "fixed_share", {"out_of_plane": 1 / 3}),
         ("round trip, f = 0", "round_trip", {"fraction": 0.0}),
         ("round trip, f = 1/3 (rule)", "round_trip", {"fraction": 1 / 3}),
         ("round trip, f = 1", "round_trip", {"fraction": 1.0}),
         ("round trip, f estimated (default)", "round_trip", "estimate"))
FREE = ["lam_0", "lam_1", "psi_0", "psi_1"]
START = {"lam_0": 2.0, "lam_1": 1.0, "psi_0": 0.2, "psi_1": 0.5}


def curve_deviation(law, truth) -> tuple[float, float]:
    """Largest |d lam| and |d psi| between two laws on uniaxial tensors of ordering zeta in
    [0.3, 0.8] (the range the scenes hold), over rice and lentils."""
    zetas = np.linspace(0.3, 0.8, 11)
    A = np.array([np.diag([1 / 3 + 2 * t / 3, 1 / 3 - t / 3, 1 / 3 - t / 3]) for t in zetas])
    worst = np.zeros(2)
    for r_g in (0.634, -0.475):
        worst = np.maximum(worst, np.abs(np.array(law(r_g, A)) - np.array(truth(r_g, A)))
                           .max(axis=1))
    return float(worst[0]), float(worst[1])


def progress(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def with_lift(scene: of.Scene, method: str, options: dict) -> of.Scene:
    """``scene`` with its inlet lifted again from its measured first row by ``method``."""
    import dataclasses

    from orientflow.projections import lift

    Q0 = to_symmetry_axis(scene.measurement[0], scene.r_g, scene.measurement_convention)
    lifted = lift(Q0, method, **options)
    return dataclasses.replace(scene, A_inlet=lifted.A, provenance={
        **scene.provenance, "inlet_lift": lifted.report()})


def part_a(solve_options: dict, smoke: bool) -> str:
    grid = {"nx": 27, "ny": 40, "spacing": 1.712 * 77 / 26} if smoke else {}
    rows = []
    for grain, r_g in (("rice", 0.634), ("lentil", -0.475)):
        for law in (Nadler(), LinearZeta(**LINEAR_ZETA_TRUTH)):
            arrays = analytic_twin(law, r_g, **grid)
            arrays.pop("A_truth")
            window = tuple(int(k) for k in arrays.pop("window")) if "window" in arrays else None
            base = from_arrays(arrays["x"], arrays["y"], arrays["u"], arrays["v"],
                               arrays["Q11"], arrays["Q12"], r_g, convention="symmetry_axis",
                               window=window, name=f"twin_{grain}_{law.name}")
            values = []
            for _, method, options in LIFTS:
                start = time.perf_counter()
                if options == "estimate":
                    estimate = estimate_fraction(base, law, solve_options)
                    scene = relift(base, estimate.fraction)
                else:
                    try:
                        scene = with_lift(base, method, options)
                    except of.SceneError:
                        values.append("refused (non-realisable inlet)")
                        continue
                solution = of.solve(scene, law, **{**solve_options, "on_failure": "mask"})
                scores = of.score(solution, scene)
                note = "" if solution.diagnostics.realisability.ok else " (non-realisable)"
                values.append(f"{100 * scores.e_a:.2f} %{note}")
                progress(f"A {grain} {law.name} {method} {options}: E_A {100 * scores.e_a:.3f} "
                         f"% ({time.perf_counter() - start:.1f} s)")
            rows.append(f"| {grain} | {law.name} | " + " | ".join(values) + " |")
    head = ("| twin | true law | " + " | ".join(label for label, _, _ in LIFTS) + " |\n"
            + "|---" * (len(LIFTS) + 2) + "|\n")
    return ("**Part A: E_A of the true law on noise-free analytic twins, per inlet lift**\n\n"
            + head + "\n".join(rows) + "\n")


def part_b(solve_options: dict, smoke: bool, budget: int, workers: int) -> str:
    names = ("rice_10mm", "rice_15mm", "lentil_10mm", "lentil_15mm")
    if smoke:  # one scene per grain, every third node
        names = names[::2]
    scenes = [of.load_scene(name) for name in names]
    if smoke:
        scenes = [scene.subgrid(slice(0, None, 3), slice(0, None, 3)) for scene in scenes]
    truth = SceneTruth()
    start_law = SceneTruth(**{**truth.values, **START})
    # No local uncertainty after the fits: the tables report the estimates only.
    fit_options = {"solve_options": solve_options, "free": FREE, "num_workers": workers,
                   "objective": "err", "progress_interval_s": 30.0, "uncertainty": False}
    rows = []
    for label, method, options in LIFTS:
        if method == "round_trip" and options not in ("estimate",) and options["fraction"] in (
                0.0, 1.0):
            continue  # the extremes are shown in part A
        began = time.perf_counter()
        if options == "estimate":
            fitted = prepare_inlets(scenes, start_law, solve_options, "fit")
            result = fit(fitted, start_law, NelderMead(budget=budget), **fit_options)
            fitted = prepare_inlets(scenes, result.best_law, solve_options, "fit")
            result = fit(fitted, result.best_law, NelderMead(budget=budget), **fit_options)
            truth_scenes = prepare_inlets(scenes, truth, solve_options, "fit")
            final = prepare_inlets(scenes, result.best_law, solve_options, "fit")
        else:
            try:
                fitted = [with_lift(scene, method, options) for scene in scenes]
            except of.SceneError as error:
                # Scenes with a non-realisable inlet are refused on construction.
                rows.append(f"| {label} | refused: {str(error)[:120]} |" + " |" * (len(FREE) + 4))
                progress(f"B {label}: refused ({error})")
                continue
            result = fit(fitted, start_law, NelderMead(budget=budget), **fit_options)
            truth_scenes = final = fitted
        masked = {**solve_options, "on_failure": "mask"}
        mean_e_a = np.mean([of.score(of.solve(s, result.best_law, **masked), s).e_a
                            for s in final])
        floor = np.mean([of.score(of.solve(s, truth, **masked), s).e_a for s in truth_scenes])
        law = result.best_law.values
        d_lam, d_psi = curve_deviation(result.best_law, truth)
        rows.append(f"| {label} | " + " | ".join(f"{law[k]:.3f}" for k in FREE)
                    + f" | {d_lam:.3f} | {d_psi:.3f} | "
                    f"{100 * mean_e_a:.2f} % | {100 * floor:.2f} % | {result.n_evaluations} |")
        progress(f"B {label}: {result.best_law!r}, mean E_A {100 * mean_e_a:.2f} %, truth "
                 f"{100 * floor:.2f} % ({time.perf_counter() - began:.0f} s)")
    head = ("| lift | " + " | ".join(FREE) + " | max d lam | max d psi | mean E_A fitted | "
            "mean E_A truth (floor) | evaluations |\n" + "|---" * (len(FREE) + 6) + "|\n")
    truth_row = ("| truth | " + " | ".join(f"{truth.values[k]:.3f}" for k in FREE)
                 + " | | | | | |\n")
    start_row = ("| start | " + " | ".join(f"{START[k]:.3f}" for k in FREE)
                 + " | | | | | |\n")
    return ("**Part B: joint fit of SceneTruth's identifiable parameters to the four noisy "
            "thesis scenes, per inlet lift**\n\n" + head + truth_row + start_row
            + "\n".join(rows) + "\n")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    quick_argument(parser)  # tiny grids and budgets
    parser.add_argument("--part", choices=("a", "b", "both"), default="both")
    parser.add_argument("--scheme", default=None,
                        help="scheme name (default: the app's default scheme)")
    parser.add_argument("--budget", type=int, default=None)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    from orientflow.app import compose_config
    from orientflow.experiment.build import build_scheme, solve_options

    cfg, choices = compose_config([])
    options = solve_options(cfg, build_scheme(cfg.scheme))
    options.pop("on_failure", None)
    if args.scheme:
        options["scheme"] = of.schemes.make_scheme(args.scheme)
        choices["scheme"] = args.scheme
    progress(f"scheme {choices.get('scheme')}, gradient {cfg.get('gradient', {})}")
    budget = args.budget or (3 if args.quick else 160)
    out = [f"Scheme: `{choices.get('scheme')}` (the app's default unless --scheme).\n"]
    if args.part in ("a", "both"):
        out.append(part_a(options, args.quick))
    if args.part in ("b", "both"):
        out.append(part_b(options, args.quick, budget, 1 if args.quick else args.workers))
    print("\n".join(out))


if __name__ == "__main__":
    main()
