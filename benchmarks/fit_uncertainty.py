"""Do the local standard errors of a fit mean what they say?  A coverage check on twins.

Four twin scenes like thesis Table 4.2's (rice and lentil r_g, 10 and 15 mm outlets; coarse
16 x 24 analytic hoppers at 8.6 mm measured from a linear-zeta truth plus Gaussian noise of
sd 0.02 on Q11 and Q12, orientflow.fitting.uncertainty.twin_scenes) are fitted jointly (all five
parameters, mean Err, ``--optimizer`` from ``--start``: ``default``, the law's defaults =
thesis Table 4.1, as a user starts; or ``truth``).  Then a seeded parametric bootstrap of the
truth: ``--replicates`` replicates of the noise, each refitted from the same start with its
own local uncertainty, and the share of replicates whose ``estimate -+ z se`` interval holds
the truth, per parameter, at 68 % and 95 % (over all refits, as a user would see them, and
over those whose s.e. the local analysis did not flag NOT VALID), the largest
``|estimate - truth| / se``, and the spread of the refits against the median local s.e.

``--identical`` instead runs a small bootstrap with local processes and with a Dask local
cluster (and in this process) and says whether the numbers agree bit for bit.

    nice .venv/bin/python benchmarks/fit_uncertainty.py --replicates 50 --workers 1
    nice .venv/bin/python benchmarks/fit_uncertainty.py --optimizer least_squares --budget 200
    nice .venv/bin/python benchmarks/fit_uncertainty.py --identical
    .venv/bin/python benchmarks/fit_uncertainty.py --replicates 2 --budget 20   # smoke

The example on the packaged thesis scenes (docs/fitting.md) is the app's own command,
``orientflow +experiment=thesis 'checks.profile=[...]' checks.bootstrap=50``: it fits with
the preset's scheme, gradient and per-scene inlet fractions, which a script here would have
to copy.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import OUT, machine, stamp  # noqa: E402

from orientflow import figures  # noqa: E402
from orientflow.fitting import uncertainty  # noqa: E402
from orientflow.fitting.driver import fit  # noqa: E402
from orientflow.fitting.executors import DaskExecutor, ProcessExecutor, SerialExecutor  # noqa: E402
from orientflow.laws import LinearZeta  # noqa: E402
from orientflow.optimizers import OPTIMIZERS, NelderMead, Optimizer  # noqa: E402

TRUTH = LinearZeta(lam_a=0.6, lam_b=1.2, psi_a=-0.5, psi_b=-1.0, psi_c=1.1)
CASES = [("rice_10mm_twin", 0.634, 10.0), ("rice_15mm_twin", 0.634, 15.0),
         ("lentil_10mm_twin", -0.475, 10.0), ("lentil_15mm_twin", -0.475, 15.0)]
# The app's default scheme family without Newton iterations: the cheapest exact-twin set-up.
SOLVE = {"scheme": "crank_nicolson_linear"}


def make_optimizer(args: argparse.Namespace) -> Optimizer:
    """``args.optimizer`` with ``args.budget`` (and Nelder-Mead's ``args.initial_step``)."""
    options = {"initial_step": args.initial_step} if args.optimizer == "nelder_mead" else {}
    return OPTIMIZERS[args.optimizer](budget=args.budget, **options)


def coverage(args: argparse.Namespace) -> None:
    # The twins are made and fitted with one scheme (SOLVE unless --scheme says otherwise).
    solve = {"scheme": args.scheme} if args.scheme else SOLVE
    # --quick: one twin per grain (two shape ratios keep all five parameters in play).
    cases = CASES[::2] if args.quick else CASES
    scenes = uncertainty.twin_scenes(TRUTH, cases, noise=0.02, seed=1, solve_options=solve,
                                     nx=args.nx, ny=args.ny, spacing=args.spacing)
    start_law = TRUTH if args.start == "truth" else LinearZeta()
    start_name = "the truth" if args.start == "truth" else "the law's defaults (Table 4.1)"
    start = time.perf_counter()
    result = fit(scenes, start_law, make_optimizer(args), solve_options=solve,
                 progress_interval_s=None)
    fit_s = time.perf_counter() - start
    local = result.uncertainty
    print(f"{stamp()}; {machine()}\n")
    print(f"Twins: {args.nx} x {args.ny} nodes at {args.spacing} mm, scheme "
          f"{solve['scheme']}.  Joint fit "
          f"({args.optimizer}, budget {args.budget}) from {start_name}: "
          f"{result.n_evaluations} evaluations, {fit_s:.0f} s, stop: {result.stop_reason}, "
          f"objective {result.best_value:.4g}; local uncertainty {local.n_evaluations} "
          f"law evaluations, {local.wall_time_s:.1f} s.\n")
    print(local.table_markdown())
    print("\n".join(f"- {d}" for d in local.direction_names()) + "\n")
    print("\n".join(f"**{w}**" for w in local.warnings()) + "\n")
    executor = (ProcessExecutor(args.workers) if args.workers > 1 else SerialExecutor())
    with executor:
        boot = uncertainty.parametric_bootstrap(
            result, scenes, optimizer=make_optimizer(args), n_replicates=args.replicates,
            seed=args.seed, generating=TRUTH, start=start_law, executor=executor,
            fit_options={"solve_options": solve})
    se = boot.standard_errors
    known = np.isfinite(se).all(axis=1)  # refits whose local uncertainty was computed
    valid = known & ~boot.stalled
    with np.errstate(invalid="ignore", divide="ignore"):
        z_scores = np.abs(boot.estimates - boot.generating) / se
    print(f"Bootstrap of the truth, refits from {start_name}: {args.replicates} replicates "
          f"(seed {args.seed}), {boot.n_evaluations} evaluations, {boot.wall_time_s:.0f} s on "
          f"{boot.executor}; local uncertainty computed for {int(known.sum())} refits, of "
          f"which {int(boot.stalled.sum())} stopped short (s.e. flagged NOT VALID).\n")
    for k, message in enumerate(boot.uncertainty_messages):
        if message:
            print(f"- refit {k}: no local uncertainty: {message}")
    print(boot.table_markdown(local))
    print(f"Coverage over the {int(known.sum())} refits with a local uncertainty, and over "
          f"the {int(valid.sum())} of them whose s.e. are not flagged:\n")
    print("| parameter | coverage 68 % (nominal 0.68) | coverage 95 % (nominal 0.95) | "
          "coverage 95 %, unflagged s.e. only | largest abs(z) | bootstrap sd / median s.e. |")
    print("|---|---|---|---|---|---|")

    def share(rows: np.ndarray, z: float, j: int) -> float:
        return float(np.mean(z_scores[rows, j] <= z)) if rows.any() else float("nan")

    for j, name in enumerate(boot.parameter_names):
        ratio = boot.sd[j] / np.median(se[known, j]) if known.any() else float("nan")
        largest = np.max(z_scores[known, j]) if known.any() else float("nan")
        print(f"| {name} | {share(known, 1.0, j):.2f} | {share(known, 1.96, j):.2f} | "
              f"{share(valid, 1.96, j):.2f} | {largest:.1f} | {ratio:.2f} |")
    n = args.replicates
    print(f"\nWith {n} replicates a true coverage of 0.95 is seen as {0.95:.2f} +- "
          f"{np.sqrt(0.95 * 0.05 / n):.2f} (binomial sd), 0.68 as +- "
          f"{np.sqrt(0.68 * 0.32 / n):.2f}.")
    if local.ok:
        gauss_newton = np.sqrt(np.diag(local.covariance_gauss_newton))
        print("Gauss-Newton (least-squares) s.e. of the fit: " + ", ".join(
            f"{name} {s:.3g}" for name, s in zip(local.parameter_names, gauss_newton,
                                                 strict=True))
            + "; bootstrap sd: " + ", ".join(f"{s:.3g}" for s in boot.sd))
    if args.quick:
        # The 5 x 5 pairs plot was about 40 % of the quick run's CPU (cProfile); the function
        # is drawn by tests/test_run_figures.py and by the app's checks (tests/test_uncertainty.py).
        print("\nPairs plot: not drawn with --quick")
        return
    OUT.mkdir(exist_ok=True)
    figures.plot_bootstrap_pairs(boot, OUT / "coverage_pairs.png", local if local.ok else None,
                                 TRUTH.vector(),
                                 title=f"{n} refits of the four twins from {args.start} "
                                       "(truth +, local 95 % ellipse of the fit red)")
    print(f"\nPairs plot: {OUT / 'coverage_pairs.png'}")


def identical(args: argparse.Namespace) -> None:
    scenes = uncertainty.twin_scenes(TRUTH, CASES[:2], noise=0.02, seed=1, solve_options=SOLVE)
    base = fit(scenes, TRUTH, NelderMead(budget=30, initial_step=0.02), solve_options=SOLVE,
               free=["lam_a", "lam_b", "psi_c"], progress_interval_s=None)

    def run(executor):
        with executor:
            return uncertainty.parametric_bootstrap(
                base, scenes, optimizer=NelderMead(budget=args.budget, initial_step=0.02),
                n_replicates=args.replicates, seed=args.seed, executor=executor,
                fit_options={"solve_options": SOLVE})

    results = {"serial": run(SerialExecutor()), "processes (2)": run(ProcessExecutor(2))}
    try:
        results["dask local cluster (2)"] = run(DaskExecutor(num_workers=2))
    except ImportError as error:
        print(f"dask: {error}")
    reference = results["serial"]
    print(f"{stamp()}; {machine()}\n")
    print("| executor | wall s | estimates identical to serial | s.e. identical |")
    print("|---|---|---|---|")
    for name, boot in results.items():
        print(f"| {name} | {boot.wall_time_s:.1f} | "
              f"{np.array_equal(boot.estimates, reference.estimates)} | "
              f"{np.array_equal(boot.standard_errors, reference.standard_errors)} |")
    print(f"\nfirst replicate: {reference.estimates[0].tolist()}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--replicates", type=int, default=50)
    parser.add_argument("--budget", type=int, default=400,
                        help="optimizer evaluations per fit (default 400)")
    parser.add_argument("--optimizer", choices=sorted(OPTIMIZERS), default="nelder_mead",
                        help="optimizer of the fit and the refits (default nelder_mead)")
    parser.add_argument("--start", choices=("default", "truth"), default="default",
                        help="start of the fit and the refits: the law's defaults (Table "
                             "4.1, as a user starts; default) or the truth")
    parser.add_argument("--workers", type=int, default=1,
                        help="local processes for the refits (default 1)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--scheme", default=None,
                        help=f"scheme making and fitting the twins (default {SOLVE['scheme']})")
    parser.add_argument("--identical", action="store_true",
                        help="compare executors on a small bootstrap instead")
    parser.add_argument("--nx", type=int, default=16)
    parser.add_argument("--ny", type=int, default=24)
    parser.add_argument("--spacing", type=float, default=8.6, help="mm")
    parser.add_argument("--initial-step", type=float, default=0.02,
                        help="Nelder-Mead initial step of the refits (fraction of range)")
    parser.add_argument("--quick", action="store_true",
                        help="smoke run: 2 of the twins, 2 replicates of 10 evaluations, "
                             "no pairs plot (numbers mean nothing)")
    args = parser.parse_args()
    if args.quick:
        args.replicates, args.budget = 2, 10
    if args.identical:
        args.replicates = min(args.replicates, 6)
        args.budget = min(args.budget, 60)
        identical(args)
    else:
        coverage(args)


if __name__ == "__main__":
    main()
