"""Fitting speed: seconds per objective evaluation and the wall time of the thesis preset.

Measures, on the packaged (SYNTHETIC) thesis scenes with the app's default scheme
(read from ``conf/``; ``DEFAULT_SCHEME`` below) and
the linear-zeta law from its Table 4.1 values:

* seconds per evaluation on one scene (rice_10mm) and on the four-scene joint objective,
  in-process and pinned to one core (the first ``--evaluations`` of a Nelder-Mead fit, so
  the points are the ones a real fit visits);
* the same four-scene objective with 2 worker processes, for Nelder-Mead (4 solves per
  evaluation in parallel) and CMA (a generation of 8 candidates x 4 scenes per batch);
* the wall time of ``orientflow +experiment=thesis`` (the preset, as a user runs it).

Prints the Markdown for the "Fitting (issue 5)" section of docs/benchmarks.md.

    .venv/bin/python benchmarks/fit_speed.py               # everything (a few minutes)
    .venv/bin/python benchmarks/fit_speed.py --no-preset   # evaluation timings only
    .venv/bin/python benchmarks/fit_speed.py --quick       # smoke run (2 scenes, 2 evaluations)

Beside the wall time, the in-process rows give the CPU time (``process_time``) per
evaluation, which other processes on the machine disturb less.  The preset against the code
of an older commit is ``benchmarks/preset_speed.py``.
"""

from __future__ import annotations

import argparse
import datetime
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import Timing, default_scheme, machine, measure, one_core, quick_argument

import orientflow
from orientflow.fitting.driver import fit
from orientflow.fitting.thesis import THESIS_SCENES
from orientflow.laws import LinearZeta
from orientflow.optimizers import CMA, NelderMead

ROOT = Path(__file__).resolve().parents[1]
# The app's default scheme, as conf/ sets it.
DEFAULT_LABEL, DEFAULT_SCHEME = default_scheme()


def per_evaluation(scenes, make_optimizer, n: int, num_workers: int, uncertainty: bool = True
                   ) -> tuple[float, float, float, int, int]:
    """``(marginal s per evaluation, fixed s, marginal CPU s per evaluation, evaluations,
    failures)`` of a fit (the CPU time is this process's: meaningful for one worker).

    The marginal cost is ``(wall(n) - wall(1)) / (n - 1)`` of two fits with budgets n and 1
    (same start), so one-time costs (pool start-up, imports, first evaluation's set-up) are
    reported apart as ``fixed = wall(1) - marginal``.
    """
    walls, timing = [], Timing()
    for budget in (1, n):
        measure(lambda budget=budget: fit(
            scenes, LinearZeta(), make_optimizer(budget), num_workers=num_workers,
            solve_options=DEFAULT_SCHEME, progress_interval_s=None,
            uncertainty=uncertainty), timing)
        walls.append(timing.result.wall_time_s)
    marginal = (walls[1] - walls[0]) / (n - 1)
    return (marginal, walls[0] - marginal, (timing.cpu[1] - timing.cpu[0]) / (n - 1),
            timing.result.n_evaluations, timing.result.n_failures)


def preset_wall_time() -> tuple[float, str]:
    """Wall time of ``orientflow +experiment=thesis`` and the tables it wrote."""
    with tempfile.TemporaryDirectory() as directory:
        command = [sys.executable, "-m", "orientflow", "+experiment=thesis",
                   f"hydra.run.dir={directory}/run"]
        start = time.perf_counter()
        subprocess.run(command, check=True, cwd=directory, stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL)
        elapsed = time.perf_counter() - start
        tables = (Path(directory) / "run" / "thesis_tables.md").read_text()
    return elapsed, tables


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--evaluations", type=int, default=24,
                        help="evaluations per timing (default 24)")
    parser.add_argument("--no-preset", action="store_true",
                        help="skip the wall time of the thesis preset")
    quick_argument(parser)
    args = parser.parse_args()
    if args.quick:
        args.evaluations, args.no_preset = 2, True

    if not args.quick:  # --quick has no CMA row: nevergrad's import was 2 s of its CPU
        import nevergrad  # noqa: F401  (imported once here, not inside a timing)

    # --quick: two of the scenes (one per grain), enough to run every row.
    names = THESIS_SCENES[::2] if args.quick else THESIS_SCENES
    scenes = [orientflow.load_scene(name) for name in names]
    n = args.evaluations
    # --quick: no local uncertainty after each fit (its finite differences cost more solves
    # than a quick fit's two evaluations; benchmarks/fit_uncertainty.py runs that path).
    uncertainty = not args.quick
    rows = []
    # Pin the in-process timings to one core (Linux); the pool rows use the machine.
    pin = hasattr(os, "sched_setaffinity")
    with one_core():
        for label, subset in (("1 scene (rice_10mm)", scenes[:1]),
                              (f"{len(scenes)} scenes (joint)", scenes)):
            timing = per_evaluation(subset, lambda budget: NelderMead(budget=budget), n, 1,
                                    uncertainty)
            rows.append((label, "nelder_mead", "1 (one core)" if pin else "1", *timing))
            print(f"{label}: {timing[0]:.3f} s per evaluation", file=sys.stderr)
    pooled = {"nelder_mead": lambda budget: NelderMead(budget=budget),
              "cma": lambda budget: CMA(budget=budget, seed=0)}
    if args.quick:  # one pool row: starting worker processes is most of a quick run
        pooled.pop("cma")
    for name, make in pooled.items():
        timing = per_evaluation(scenes, make, n, 2, uncertainty)
        rows.append((f"{len(scenes)} scenes (joint)", name, "2 processes", *timing))
        print(f"{len(scenes)} scenes, {name}, 2 workers: {timing[0]:.3f} s", file=sys.stderr)

    preset = None
    if not args.no_preset:
        print("running orientflow +experiment=thesis ...", file=sys.stderr)
        preset = preset_wall_time()

    print(f"Measured {datetime.date.today()} on {machine()} with "
          f"`.venv/bin/python benchmarks/fit_speed.py --evaluations {n}"
          + (" --no-preset" if args.no_preset else "") + (" --quick" if args.quick else "")
          + f"`; default scheme ({DEFAULT_LABEL}), "
          "linear-zeta law from Table 4.1, packaged SYNTHETIC thesis scenes (78 x 119).  "
          "s / evaluation is the marginal fit wall time per evaluation (optimiser, solves, "
          "scores, pool traffic); fixed is the one-time cost (imports, pool start-up).\n")
    print("| objective | optimizer | workers | s / evaluation | CPU s / evaluation (in-process) "
          "| fixed s | evaluations | penalised |")
    print("|---|---|---|---|---|---|---|---|")
    for label, name, workers, seconds, fixed, cpu, count, failures in rows:
        cpu_text = f"{cpu:.3f}" if workers.startswith("1") else ""
        print(f"| {label} | {name} | {workers} | {seconds:.3f} | {cpu_text} | {fixed:.2f} | "
              f"{count} | {failures} |")
    if preset is not None:
        elapsed, tables = preset
        print(f"\nWall time of `orientflow +experiment=thesis` (Nelder-Mead, budget 300, 2 "
              f"worker processes): {elapsed:.0f} s.  Its tables:\n")
        print(tables)


if __name__ == "__main__":
    main()
