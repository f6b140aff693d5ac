"""Fit recovery: do the optimizers find known truths?

Twins of known laws (a linear-zeta law far from thesis Table 4.1, a FlowType law, a Spline
law, and Nadler, fitted by the linear-zeta law), rice and lentil jointly, as a user brings
them: :func:`orientflow.synthetic.generate.analytic_twin` on a coarse kinematic hopper (no 3D
inlet, finite-difference gradients, the inlet lifted from row 0 with its fraction f estimated
for the start law as the app does), noise-free and with the packaged scenes' noise (Gaussian,
sigma 0.02 on Q11 and Q12).  Every fit runs with the default settings (scheme, objective mean
Err, inlet fractions fitted) from three starts: the law's default start and two seeded
points between it and the truth's neighbourhood.  Per optimizer (Nelder-Mead, CMA, least
squares): the largest parameter error against the truth, the fit's Err against the truth's
(the truth law with its inlets' f estimated for it, as the app scores a law), evaluations
and CPU (this process, pinned to one core).

    .venv/bin/python benchmarks/fit_recovery.py            # the table and fit_recovery.png
    .venv/bin/python benchmarks/fit_recovery.py --reduced  # linear-zeta and Nadler, 1 start
    .venv/bin/python benchmarks/fit_recovery.py --budget 150 --truths Spline Nadler  # a part
    .venv/bin/python benchmarks/fit_recovery.py --combine A/fit_recovery.md B/fit_recovery.md
    .venv/bin/python benchmarks/fit_recovery.py --quick    # smoke run (numbers mean nothing)
    .venv/bin/python benchmarks/fit_recovery.py --write-twins DIR   # DIR/rice.npz, lentil.npz

``--write-twins`` writes the noise-free linear-zeta twins on the thesis grid (78 x 119 nodes,
its analysis window; no 3D inlet) that docs/fitting.md fits through the app.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import OUT, header, markdown_table, one_core, publish, quick_argument

from orientflow.fitting.driver import fit
from orientflow.fitting.inlet import prepare_inlets
from orientflow.laws import FlowType, LinearZeta, Nadler, Spline
from orientflow.laws.base import Law
from orientflow.optimizers import CMA, LeastSquares, NelderMead
from orientflow.scenes.hopper import RICE_R_G
from orientflow.scenes.io import load_scene
from orientflow.synthetic.generate import analytic_twin

LENTIL_R_G = (1.6 - 4.5) / (1.6 + 4.5)
NOISE_SIGMA = 0.02  # the packaged scenes' (orientflow.synthetic.generate.NOISE_SIGMA)
# A coarse hopper (about a third of the thesis grid's resolution over its width), all scored.
HOPPER = {"nx": 27, "ny": 40, "spacing": 5.0, "window": None}
# (name, truth, the law class fitted): Nadler has no parameters; linear-zeta is fitted to it.
TRUTHS: list[tuple[str, Law, type[Law]]] = [
    ("linear-zeta", LinearZeta(lam_a=0.9, lam_b=0.5, psi_a=0.4, psi_b=0.8, psi_c=0.3),
     LinearZeta),
    ("FlowType", FlowType(lam_a=1.2, lam_b=0.3, lam_f=0.2, psi_a=0.5, psi_r=3.0, psi_f=0.2),
     FlowType),
    ("Spline", Spline(lam0=0.8, lam1=0.9, lam2=1.0, lam3=1.1, psi0=0.3, psi1=0.4, psi2=0.5,
                      psi3=0.6), Spline),
    ("Nadler", Nadler(), LinearZeta),
]

def optimizers_with(budget: int) -> dict:
    """The three optimizers, Nelder-Mead and CMA with ``budget`` evaluations (least squares
    stops by tolerance, capped at 400)."""
    return {"nelder_mead": lambda: NelderMead(budget=budget),
            "cma": lambda: CMA(budget=budget, seed=0),
            "least_squares": lambda: LeastSquares(budget=400)}


def twins(truth: Law, noise: float, directory: Path, seed: int = 0) -> list:
    """Rice and lentil twins of ``truth`` written as plain .npz and loaded as a user would."""
    rng = np.random.default_rng(seed)
    scenes = []
    for name, r_g in (("rice", RICE_R_G), ("lentil", LENTIL_R_G)):
        arrays = analytic_twin(truth, r_g, **HOPPER)
        arrays.pop("A_truth")
        if noise:
            q11, q12 = (noise * rng.standard_normal(arrays["Q11"].shape) for _ in range(2))
            arrays["Q11"], arrays["Q12"] = arrays["Q11"] + q11, arrays["Q12"] + q12
        path = directory / f"{name}.npz"
        np.savez(path, **arrays)
        scenes.append(load_scene(path))
    return scenes


def starts(law_class: type[Law], truth: Law, n: int, seed: int = 1) -> list[Law]:
    """The default start, then points drawn uniformly in the box spanned by the default and
    the truth widened by 0.25 each way (clipped to the bounds), seeded."""
    default = law_class()
    out = [default]
    if n == 1:
        return out
    rng = np.random.default_rng(seed)
    lower, upper = default.bounds()
    target = truth.vector() if type(truth) is law_class else default.vector()
    low = np.maximum(np.minimum(default.vector(), target) - 0.25, lower)
    high = np.minimum(np.maximum(default.vector(), target) + 0.25, upper)
    for _ in range(n - 1):
        out.append(default.with_vector(rng.uniform(low, high)))
    return out


def run_fit(scenes, start: Law, optimizer, options) -> tuple[object, float]:
    """``(FitResult, CPU s)``: inlets estimated for the start law (as the app), then the fit."""
    cpu = time.process_time()
    lifted = prepare_inlets(scenes, start, options, "fit")
    result = fit(lifted, start, optimizer, solve_options=options, progress_interval_s=None,
                 uncertainty=False)
    return result, time.process_time() - cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    quick_argument(parser)
    parser.add_argument("--reduced", action="store_true",
                        help="linear-zeta and Nadler truths, one start")
    parser.add_argument("--starts", type=int, default=3)
    parser.add_argument("--budget", type=int, default=300,
                        help="evaluations of Nelder-Mead and CMA (default 300)")
    parser.add_argument("--truths", nargs="+", choices=[t[0] for t in TRUTHS],
                        help="only these truths (e.g. to split the table over processes)")
    parser.add_argument("--combine", type=Path, nargs="+", metavar="TABLE",
                        help="draw the figure and one table from the fit_recovery.md tables "
                             "of runs of parts (--truths), and stop")
    parser.add_argument("--write-twins", type=Path, metavar="DIR",
                        help="write the thesis-grid linear-zeta twins to DIR and stop")
    args = parser.parse_args()
    if args.combine:
        combine(args.combine)
        return
    if args.write_twins is not None:
        args.write_twins.mkdir(parents=True, exist_ok=True)
        for name, r_g in (("rice", RICE_R_G), ("lentil", LENTIL_R_G)):
            arrays = analytic_twin(TRUTHS[0][1], r_g)
            arrays.pop("A_truth")
            np.savez(args.write_twins / f"{name}.npz", **arrays)
            print(f"wrote {args.write_twins / name}.npz")
        return
    truths, n_starts, noises = TRUTHS, args.starts, (0.0, NOISE_SIGMA)
    optimizers = optimizers_with(args.budget)
    if args.truths:
        truths = [t for t in TRUTHS if t[0] in args.truths]
    if args.reduced:
        truths = [TRUTHS[0], TRUTHS[3]]
        n_starts = 1
    if args.quick:
        truths, n_starts, noises = TRUTHS[:1], 1, (0.0,)
        optimizers = {"nelder_mead": lambda: NelderMead(budget=3),
                      "least_squares": lambda: LeastSquares(budget=3)}
        HOPPER.update(nx=9, ny=12, spacing=15.0)
    options: dict = {}
    rows, points = [], []
    cases = [(label, truth, law_class, noise) for label, truth, law_class in truths
             for noise in noises]
    with tempfile.TemporaryDirectory() as directory, one_core():
        for done, (label, truth, law_class, noise) in enumerate(cases, start=1):
            case = Path(directory) / f"{label}_{noise}"
            case.mkdir()
            scenes = twins(truth, noise, case)
            # The truth's own Err, its inlets' f estimated for it as the app does (the first
            # evaluation of a fit from the truth is the truth).
            if law_class is type(truth):
                reference, _ = run_fit(scenes, truth, NelderMead(budget=1), options)
                truth_err = reference.best_value
            else:
                truth_err = float("nan")
            for k, start in enumerate(starts(law_class, truth, n_starts)):
                for name, make in optimizers.items():
                    if name == "cma" and len(start.parameters) < 2:
                        continue
                    result, cpu = run_fit(scenes, start, make(), options)
                    error = (float(np.max(np.abs(result.best_law.vector() - truth.vector())))
                             if law_class is type(truth) else float("nan"))
                    rows.append([label, f"{noise:g}", k, name, f"{error:.3g}",
                                 f"{result.best_value:.4g}", f"{truth_err:.4g}",
                                 result.n_evaluations, result.stop_reason, f"{cpu:.1f}"])
                    points.append((label, noise, name, error, result.best_value,
                                   truth_err, cpu))
                    print(" | ".join(str(c) for c in rows[-1]), file=sys.stderr,
                          flush=True)
            # Published after every case, so that a run stopped early keeps what it did
            # (and says so).
            write_outputs(rows, points, done, len(cases))


def write_outputs(rows: list, points: list, done: int, total: int) -> None:
    """The table (fit_recovery.md, marked partial until every case ran) and the figure."""
    command = "benchmarks/fit_recovery.py" + "".join(f" {a}" for a in sys.argv[1:])
    partial = ([] if done == total else
               [f"**Partial: {done} of {total} cases (truth x noise) ran.**", ""])
    text = "\n".join([
        *header(f".venv/bin/python {command}"), *partial,
        f"Twins: analytic, {HOPPER['nx']} x {HOPPER['ny']} nodes at {HOPPER['spacing']} mm, "
        "rice and lentil jointly; default scheme and settings; CPU of this process on one "
        "core, the inlet estimate for the start law included.",
        "",
        markdown_table(["truth", "noise sigma", "start", "optimizer", "max |parameter error|",
                        "fit mean Err", "truth mean Err", "evaluations", "stop", "CPU s"],
                       rows), ""])
    publish(text, "fit_recovery.md")
    figure(points, OUT / "fit_recovery.png")


def combine(tables: list[Path]) -> None:
    """One table (fit_recovery_combined.md, each part's header kept) and the figure from
    the tables of runs of parts."""
    rows, headers = [], []
    for table in tables:
        for line in table.read_text().splitlines():
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if len(cells) == 10 and cells[0] not in ("truth", "---"):
                rows.append(cells)
            elif line and not line.startswith("|"):
                headers.append(line)
    points = [(r[0], float(r[1]), r[3], float(r[4]), float(r[5]), float(r[6]), float(r[9]))
              for r in rows]
    text = "\n".join([*headers, "", markdown_table(
        ["truth", "noise sigma", "start", "optimizer", "max |parameter error|", "fit mean Err",
         "truth mean Err", "evaluations", "stop", "CPU s"], rows), ""])
    publish(text, "fit_recovery_combined.md")
    figure(points, OUT / "fit_recovery.png")


def figure(points, path: Path) -> None:
    """Parameter error against CPU per optimizer (truths with parameters), and the fit's Err
    over the truth's."""
    from orientflow.figures import pyplot

    plt = pyplot()
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4))
    markers = {"nelder_mead": "o", "cma": "s", "least_squares": "^"}
    for name, marker in markers.items():
        mine = [p for p in points if p[2] == name]
        with_truth = [p for p in mine if np.isfinite(p[3])]
        if with_truth:
            left.scatter([p[6] for p in with_truth], [max(p[3], 1e-8) for p in with_truth],
                         marker=marker, label=name)
        ratios = [p for p in mine if np.isfinite(p[5]) and p[5] > 0]
        if ratios:
            right.scatter([p[6] for p in ratios], [p[4] / p[5] for p in ratios],
                          marker=marker, label=name)
    for axis in (left, right):
        axis.set_xscale("log")
        axis.set_yscale("log")
        axis.set_xlabel("CPU s per fit")
        axis.legend()
    left.set_ylabel("max |parameter - truth|")
    right.set_ylabel("fit Err / truth's Err")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    print(f"wrote {path}", file=sys.stderr)


if __name__ == "__main__":
    main()
