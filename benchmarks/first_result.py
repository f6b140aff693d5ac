"""Time to a first result: wall and CPU time of whole ``orientflow`` runs, as a user starts them.

    .venv/bin/python benchmarks/first_result.py [--repeats 5] [--baseline /work/wt/speed-base]
    .venv/bin/python benchmarks/first_result.py --quick     # smoke: one minimal run
    .venv/bin/python benchmarks/first_result.py --estimates # the inlet estimate's two searches

Runs ``orientflow output=minimal`` (solve and score, scalars only), the same with
``inlet.fraction=keep`` (without the inlet-fraction estimate) and ``orientflow`` (the default
run: also the maps and the angle figure) in fresh processes, round-robin with the yardstick
(a process that only imports hydra, omegaconf, numpy and h5py), and reports the medians of
wall time and of CPU time (``RUSAGE_CHILDREN``: interpreter start, imports, solve, scoring,
figure, writing) and each run's CPU median over the yardstick's.  Pin it to one core
(``taskset -c 0``): the children inherit it.  ``--baseline`` adds the same runs of an older checkout
(its package first on ``PYTHONPATH``, this venv's interpreter, and its ``orientflow/conf``
linked to its ``conf/``, as for ``preset_speed.py``), and its phase table beside this
checkout's, the processes alternating.  Also lists which heavy
packages a minimal run imports, and times the default run's figure phase in its own
process (CPU and wall of the app's plotting, matplotlib's import included: the maps and the
angle figure of ``output.plots``).

``--estimates`` compares, instead, the inlet-fraction estimate's searches on every packaged
scene with the default run's law (Nadler) in this process: the batched one a default run
takes (the minimum of the solutions' Chebyshev interpolant in f, from one batched numpy
march; the grid search on batched marches where the interpolant is refused), the grid
search where it is refused (forced here everywhere; the 13 marched inlets then seed the
grid search, which before took 32 inlets in 2 marches), and
Brent's bounded search of one solve at a time (``fitting.inlet.bounded_search``): the
fractions, the objective, the CPU time of each, and the default run's scores (Err, E_A of
the whole scene) with each fraction, against Brent's; and the objective's minimiser by brute
force (the best of 121 inlets 5e-5 apart around the interpolant's estimate, marched).
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from _common import (
    CPU_TIMER,
    OUT,
    USER_ENVIRONMENT,
    header,
    markdown_table,
    quick_argument,
    run_child,
)

ROOT = Path(__file__).resolve().parents[1]
COLD = "orientflow output=minimal, compose cache empty"
RUNS = {"orientflow output=minimal": ["output=minimal"],
        "orientflow output=minimal inlet.fraction=keep": ["output=minimal",
                                                          "inlet.fraction=keep"],
        "orientflow (default run)": [],
        # Each run with a compose cache of its own, empty (the others share one, filled
        # before the first round): what a first run, or one after a config change, costs.
        COLD: ["output=minimal"]}
YARDSTICK = "import hydra, omegaconf, numpy, h5py"
HEAVY = ("matplotlib.pyplot", "nevergrad", "numba", "scipy", "scipy.sparse", "scipy.linalg",
         "scipy.ndimage", "scipy.special", "scipy.interpolate", "scipy.optimize", "h5py",
         "hydra")


def cache_environment(out: Path) -> dict[str, str]:
    """The environment that points a child's compose cache at this invocation's own."""
    return {"ORIENTFLOW_COMPOSE_CACHE": str(out.parent / "compose_cache")}


def run(checkout: Path, overrides: list[str], out: Path, cache: Path) -> tuple[float, float]:
    """``(wall s, CPU s)`` of one ``python -m orientflow`` run of ``checkout``, with its
    composed configs cached in ``cache`` (``orientflow.experiment.compose_cache``)."""
    command = [sys.executable, "-m", "orientflow", *overrides, f"hydra.run.dir={out}"]
    wall, cpu, _ = run_child(command, cwd=out.parent, check=True, capture_output=True,
                             env={**USER_ENVIRONMENT, "PYTHONPATH": str(checkout),
                                  "ORIENTFLOW_COMPOSE_CACHE": str(cache)})
    return wall, cpu


def yardstick(out: Path) -> tuple[float, float]:
    """``(wall s, CPU s)`` of a process that imports only what any run of the app needs."""
    wall, cpu, _ = run_child([sys.executable, "-c", YARDSTICK], cwd=out, check=True)
    return wall, cpu


def imported_by_minimal_run(out: Path) -> list[str]:
    """Which of ``HEAVY`` a minimal run imports (run in-process through the app's API)."""
    script = (
        "import sys\n"
        "from orientflow.app import compose_config, run\n"
        "cfg, choices = compose_config(['output=minimal'])\n"
        f"run(cfg, {str(out)!r}, choices)\n"
        f"print(' '.join(m for m in {HEAVY!r} if m in sys.modules))\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          check=True, cwd=out.parent, env={**USER_ENVIRONMENT,
                                                           "PYTHONPATH": str(ROOT),
                                                           **cache_environment(out)})
    return done.stdout.split()


def figure_phase(out: Path, checkout: Path = ROOT) -> tuple[float, float]:
    """``(wall s, CPU s)`` of the default run's figure phase (the app's ``_write_plots``, with
    matplotlib's import), in a fresh process that runs the default config of ``checkout``
    (its package first on ``PYTHONPATH``, as for ``--baseline``)."""
    script = (
        "import time\n"
        "from orientflow import app\n"
        "spent = [0.0, 0.0]\n"
        "draw = app._write_plots\n"
        "def timed(*args, **kwargs):\n"
        "    wall, cpu = time.perf_counter(), time.process_time()\n"
        "    try:\n"
        "        return draw(*args, **kwargs)\n"
        "    finally:\n"
        "        spent[0] += time.perf_counter() - wall\n"
        "        spent[1] += time.process_time() - cpu\n"
        "app._write_plots = timed\n"
        "cfg, choices = app.compose_config([])\n"
        f"app.run(cfg, {str(out)!r}, choices)\n"
        "print(spent[0], spent[1])\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          check=True, cwd=out.parent, env={**USER_ENVIRONMENT,
                                                           "PYTHONPATH": str(checkout),
                                                           **cache_environment(out)})
    wall, cpu = (float(word) for word in done.stdout.split()[-2:])
    return wall, cpu


def estimates(quick: bool) -> None:
    """The table of ``--estimates`` (see the module docstring)."""
    import time

    import orientflow as of
    from orientflow.fitting import inlet, inlet_polynomial
    from orientflow.scenes.io import ALL_PACKAGED_SCENES

    law = of.Nadler()
    names = [name for name in ALL_PACKAGED_SCENES
             if inlet.has_lifted_inlet(of.load_scene(name))][:1 if quick else None]
    batched, accepted = inlet._batch, inlet_polynomial.ACCEPTED_SHARE
    searches = ("interpolant", "grid", "brent")
    rows, worst = [], {search: [0.0, 0.0, 0.0, 0.0] for search in searches[:2]}
    for index, name in enumerate(names):
        scene = of.load_scene(name)
        found = {}
        # Rotating which search goes first, so that none always finds warm caches.
        for search in searches[index % 3:] + searches[:index % 3]:
            # Brent's search is the estimate's path wherever the batch does not apply; the
            # grid search, wherever the interpolant is refused.
            inlet._batch = batched if search != "brent" else (lambda *args: None)
            inlet_polynomial.ACCEPTED_SHARE = accepted if search == "interpolant" else -1.0
            cpu = time.process_time()
            estimate = inlet.estimate_fraction(scene, law, {})
            cpu = time.process_time() - cpu
            scores = of.score(of.solve(inlet.relift(scene, estimate.fraction), law), scene)
            found[search] = (estimate, cpu, scores)
        inlet._batch, inlet_polynomial.ACCEPTED_SHARE = batched, accepted
        brent, brent_cpu, brent_scores = found["brent"]
        closest = marched_minimiser(scene, law, found["interpolant"][0].fraction)
        row = [name, f"{closest:.5f}", f"{found['interpolant'][0].fraction - closest:.1e}",
               f"{brent.fraction:.5f}", brent.n_solves, f"{brent_cpu:.2f}"]
        for search in searches[:2]:
            estimate, cpu, scores = found[search]
            changes = [abs(estimate.fraction - brent.fraction),
                       (estimate.value - brent.value) / brent.value,
                       abs(scores.err - brent_scores.err) / brent_scores.err,
                       (scores.e_a - brent_scores.e_a) / brent_scores.e_a]
            worst[search] = [max(w, abs(c)) for w, c in zip(worst[search], changes,
                                                            strict=True)]
            row += [f"{estimate.fraction:.5f}", estimate.n_solves, f"{cpu:.2f}",
                    f"{changes[0]:.1e}", f"{changes[1]:.1e}", f"{changes[2]:.1e}",
                    f"{changes[3]:.1e}"]
        rows.append(row)
    command = f".venv/bin/python benchmarks/first_result.py {' '.join(sys.argv[1:])}"
    print("\n".join(header(command)))
    columns = ["f", "inlets", "CPU s", "|df|", "objective rel.", "run's Err rel.",
               "run's E_A rel."]
    print(markdown_table(["scene", "marched minimiser", "interpolant f - it", "Brent f",
                          "solves", "CPU s",
                          *(f"interpolant {c}" for c in columns),
                          *(f"grid {c}" for c in columns)], rows))
    print("\n(Marched minimiser: the best of 121 inlets 5e-5 apart around the interpolant's f, "
          "marched together and scored. Relative changes against Brent's: signed for the "
          "objective and E_A, negative where the estimate found a lower one.)")
    for search, (df, value, err, e_a) in worst.items():
        print(f"\n{search}: largest |df| {df:.1e} (tolerance {inlet.FRACTION_TOLERANCE:g}); "
              f"objective {value:.1e}, the run's Err {err:.1e} and E_A {e_a:.1e} relative "
              "(largest absolute).")
    convergence = [interpolation_errors(of.load_scene(name), law, 11 if quick else 101)
                   for name in (names[:1] if quick else ["rice_10mm", "silo_rice_15mm"])]
    print("\nThe largest error at any node valid for every f of A(f)'s interpolant through the "
          f"Lobatto points of [0, 1], by degree (against {11 if quick else 101} inlets over "
          "[0, 1], marched; 'affine': the line through f = 0 and 1):\n")
    print(markdown_table(["scene", "affine", *(f"degree {d}" for d in INTERPOLATION_DEGREES)],
                         convergence))
    print(f"\nk inlets of {names[0]}'s estimate (its window's rows) marched as one numpy march "
          "(`InletBatch`, prepared once per march) against k numpy solves, CPU s:\n")
    print(markdown_table(["k", "one march", "k solves", "ratio"],
                         batch_costs(of.load_scene(names[0]), law, (1, 3) if quick
                                     else (1, 13, 21, 41))))


INTERPOLATION_DEGREES = (2, 4, 6, 8, 10, 12)


def interpolation_errors(scene, law, dense: int = 101) -> list:
    """A row of ``--estimates``'s convergence table: the scene's name, then the largest
    error in A at the nodes valid for every f of the line through f = 0 and 1 and of the
    Chebyshev interpolant through the Lobatto points of each of ``INTERPOLATION_DEGREES``,
    against ``dense`` inlets over [0, 1], on the rows the estimate marches."""
    import numpy as np

    from orientflow.fitting import inlet, inlet_polynomial
    from orientflow.fitting.window import fitting_scene
    from orientflow.schemes.options import SolveOptions

    cut, options = fitting_scene(scene, SolveOptions(on_failure="mask"))
    batch = inlet._batch(cut, law, None, options)

    def marched(points):
        solutions = batch.march(inlet._lifted_inlets(cut, [float(f) for f in points]))
        return (np.stack([solution.A for solution in solutions]),
                np.logical_and.reduce([solution.valid for solution in solutions]))

    fractions = np.linspace(0.0, 1.0, dense)
    truth, valid = marched(fractions)
    line = truth[0] + fractions[:, None, None, None, None] * (truth[-1] - truth[0])
    row = [scene.name, f"{np.abs(line - truth)[:, valid].max():.1e}"]
    for degree in INTERPOLATION_DEGREES:
        A, valid_here = marched(inlet_polynomial.lobatto_points(degree))
        coefficients = inlet_polynomial.chebyshev_coefficients(A)
        basis = inlet_polynomial.chebyshev_basis(fractions, degree)
        interpolated = np.tensordot(basis, coefficients, axes=(1, 0))
        row.append(f"{np.abs(interpolated - truth)[:, valid & valid_here].max():.1e}")
    return row


def marched_minimiser(scene, law, centre: float, half_width: float = 3e-3,
                      points: int = 121) -> float:
    """The best of ``points`` inlet fractions over ``centre +- half_width`` (in [0, 1]),
    marched together on the rows the estimate marches and scored like its objective (E_A):
    the objective's minimiser to ``2 half_width / (points - 1)``, by brute force."""
    import numpy as np

    from orientflow.fitting import inlet
    from orientflow.fitting.window import fitting_scene
    from orientflow.schemes.options import SolveOptions
    from orientflow.scores import score

    cut, options = fitting_scene(scene, SolveOptions(on_failure="mask"))
    batch = inlet._batch(cut, law, None, options)
    fractions = np.clip(np.linspace(centre - half_width, centre + half_width, points), 0, 1)
    solutions = batch.march(inlet._lifted_inlets(cut, [float(f) for f in fractions]))
    values = [score(solution, cut).e_a for solution in solutions]
    return float(fractions[int(np.argmin(values))])


def batch_costs(scene, law, sizes: tuple[int, ...]) -> list[list]:
    """Rows of ``--estimates``'s second table: the CPU of one batched march of k inlets
    against k separate numpy solves, on the cut scene the estimate marches."""
    import time

    import numpy as np

    from orientflow.fitting.inlet import relift
    from orientflow.fitting.window import fitting_scene
    from orientflow.schemes.inlet_batch import InletBatch
    from orientflow.schemes.numpy_march import march_numpy, set_up
    from orientflow.schemes.options import SolveOptions
    from orientflow.schemes.registry import make_scheme

    cut, options = fitting_scene(scene, SolveOptions(on_failure="mask"))
    stepper = make_scheme("semi_lagrangian")
    march_numpy(set_up(relift(cut, 0.5), law, stepper, options))  # first use, not timed
    rows = []
    for k in sizes:
        trials = [relift(cut, fraction) for fraction in np.linspace(0.0, 1.0, k)]
        cpu = time.process_time()
        InletBatch(set_up(trials[0], law, stepper, options)).march(
            np.stack([trial.A_inlet for trial in trials]))
        batched = time.process_time() - cpu
        cpu = time.process_time()
        for trial in trials:
            march_numpy(set_up(trial, law, stepper, options))
        alone = time.process_time() - cpu
        rows.append([k, f"{batched:.3f}", f"{alone:.3f}", f"{alone / batched:.1f}"])
    return rows


PHASES = ("imports of the yardstick", "import orientflow.app", "compose (once)", "load scenes",
          "kinematics", "inlet estimate", "final solve and scores", "rest of the run")
PHASE_SCRIPT = """
import time
start = time.process_time()
import hydra, omegaconf, numpy, h5py
yardstick = time.process_time()
from orientflow import app
from orientflow.experiment.workflows import solve_and_score as workflow
imported = time.process_time()
spent = dict.fromkeys(("load_scenes", "with_kinematics", "prepare_from_config",
                       "solve_scenes"), 0.0)
""" + CPU_TIMER + """
for name in spent:
    timed(workflow, name, name)
cfg, choices = app.compose_config(["output=minimal"])
composed = time.process_time()
app.run(cfg, OUT, choices)
done = time.process_time()
inner = sum(spent.values())
print(start, yardstick - start, imported - yardstick, composed - imported,
      *spent.values(), done - composed - inner)
"""


def phases(out: Path, checkout: Path = ROOT) -> list[float]:
    """CPU seconds of each of ``PHASES`` of one ``output=minimal`` run of ``checkout`` through
    the app's API (``compose_config`` and ``run``, as the tests call it) in a fresh process;
    the first value also holds the interpreter's start (``process_time`` at the script's
    first line).
    """
    script = PHASE_SCRIPT.replace("OUT", repr(str(out)))
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          check=True, cwd=out.parent, env={**USER_ENVIRONMENT,
                                                           "PYTHONPATH": str(checkout),
                                                           **cache_environment(out)})
    values = [float(word) for word in done.stdout.split()[-9:]]
    return [values[0] + values[1], *values[2:]]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--baseline", type=Path, help="checkout of an older commit")
    parser.add_argument("--estimates", action="store_true",
                        help="compare the inlet estimate's searches (interpolant, grids, Brent)")
    quick_argument(parser)
    args = parser.parse_args()
    if args.estimates:
        estimates(args.quick)
        return
    repeats = 1 if args.quick else args.repeats
    checkouts = {"this checkout": ROOT}
    if args.baseline is not None and not args.quick:
        checkouts["baseline"] = args.baseline.resolve()
    OUT.mkdir(parents=True, exist_ok=True)
    # A fresh directory per invocation: the app will not write into an existing run.
    out = Path(tempfile.mkdtemp(prefix="first_result_", dir=OUT))
    # --quick: the minimal run only; the default run differs by its figure, which the app's
    # tests make, and a whole `orientflow` process with matplotlib is most of a quick run.
    runs = dict(list(RUNS.items())[:1]) if args.quick else RUNS
    timings: dict[tuple[str, str], list[tuple[float, float]]] = {}
    cache = out / "compose_cache"
    for checkout in checkouts.values() if not args.quick else ():  # the rounds' compositions
        for overrides in {tuple(o) for o in runs.values()}:
            subprocess.run([sys.executable, "-m", "orientflow", "--cfg", "job", *overrides],
                           cwd=out, check=True, capture_output=True,
                           env={**USER_ENVIRONMENT, "PYTHONPATH": str(checkout),
                                "ORIENTFLOW_COMPOSE_CACHE": str(cache)})
    for round_ in range(repeats):
        timings.setdefault(("yardstick", YARDSTICK), []).append(yardstick(out))
        for code, checkout in checkouts.items():
            for index, (label, overrides) in enumerate(runs.items()):
                directory = out / f"{code.replace(' ', '_')}_{index}_{round_}"
                own = directory.with_name(f"{directory.name}_cache")
                timings.setdefault((code, label), []).append(
                    run(checkout, overrides, directory, own if label == COLD else cache))
    reference = statistics.median(c for _, c in timings[("yardstick", YARDSTICK)])
    rows = [[code, label, f"{statistics.median(w for w, _ in values):.2f}",
             f"{statistics.median(c for _, c in values):.2f}",
             f"{statistics.median(c for _, c in values) / reference:.2f}", len(values)]
            for (code, label), values in timings.items()]
    heavy = imported_by_minimal_run(out / "imports")
    figures = ([] if args.quick else
               [figure_phase(out / f"figures_{round_}") for round_ in range(repeats)])
    # Each checkout's phases, alternating: round by round, one process of each.
    phase_runs: dict[str, list[list[float]]] = {code: [] for code in checkouts}
    for round_ in range(0 if args.quick else repeats):
        for code, checkout in checkouts.items():
            phase_runs[code].append(phases(out / f"phases_{code.replace(' ', '_')}_{round_}",
                                           checkout))
    command = f".venv/bin/python benchmarks/first_result.py {' '.join(sys.argv[1:])}"
    print("\n".join(header(command)))
    print(markdown_table(["code", "run", "wall median s", "CPU median s",
                          "CPU / yardstick", "runs"], rows))
    print(f"\nHeavy packages a minimal run imports: {', '.join(heavy) or 'none'} "
          f"(of {', '.join(HEAVY)}).")
    if not args.quick:
        medians = {code: [statistics.median(run[k] for run in runs_) for k in range(len(PHASES))]
                   for code, runs_ in phase_runs.items()}
        print(f"\nPhases of `output=minimal` through the app's API (compose_config + run, no "
              f"Hydra job set-up), CPU s, medians of {repeats} processes per checkout "
              "(alternating):\n")
        print(markdown_table(["phase", *(f"{code} CPU s" for code in medians)],
                             [[name, *(f"{values[k]:.2f}" for values in medians.values())]
                              for k, name in enumerate(PHASES)]
                             + [["total", *(f"{sum(values):.2f}"
                                            for values in medians.values())]]))
    if figures:
        print(f"\nThe default run's figure phase (matplotlib's import included), median of "
              f"{len(figures)} processes: {statistics.median(c for _, c in figures):.2f} s CPU, "
              f"{statistics.median(w for w, _ in figures):.2f} s wall.")


if __name__ == "__main__":
    main()
