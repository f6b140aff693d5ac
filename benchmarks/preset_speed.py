"""The thesis preset, this checkout against an older one, in the same run.

    .venv/bin/python benchmarks/preset_speed.py --baseline /work/wt/speed-base [--repeats 3]
    .venv/bin/python benchmarks/preset_speed.py --quick   # smoke: budget 3, this checkout only
    .venv/bin/python benchmarks/preset_speed.py --seeds 0 1 2  # this preset per global-phase seed
    .venv/bin/python benchmarks/preset_speed.py --profile  # where this preset's CPU goes

Runs ``orientflow +experiment=thesis`` (each checkout's own preset, as a user runs
it) from this checkout and from ``--baseline`` (a git worktree of the older commit; its
package is put first on ``PYTHONPATH``, with this venv's interpreter; give it
``orientflow/conf`` as a link to its ``conf/``, or the editable install serves this
checkout's configs to it: ``ln -s ../conf BASELINE/orientflow/conf``), alternating, and
reports wall and CPU time (``RUSAGE_CHILDREN``: the process and its workers) medians and
their ratios.  Both run on the *same* scene files: the baseline's packaged thesis scenes are
copied to a temporary directory and given as ``scene=file`` (with the preset's label), so a
regenerated scene set cannot change the comparison.  Extra Hydra overrides for this
checkout's runs (e.g. a scheme not yet the default) go after ``--``.

``--seeds S ...``: this checkout's preset once per global-phase seed (``optimizer.seed=S``),
one after the other, and a table of what each found (stop, evaluations, mean Err, the
fitted law and inlet fractions, CPU), from each run's ``result.h5``: how much the preset's
answer rests on its seeded global phase (Latin hypercube or exploration).  ``--seeds`` and
``--profile`` run on this checkout's own packaged scenes, even with ``--baseline``.

``--profile``: this checkout's preset once, in one process (``fit.num_workers=1``) under
cProfile with a CPU clock (``time.process_time``), and the CPU of its phases (cumulative
time of the functions in ``PHASES``; cProfile's own overhead inflates Python-heavy phases).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
from pathlib import Path

from _common import OUT, header, markdown_table, quick_argument, run_child

ROOT = Path(__file__).resolve().parents[1]
THESIS_SCENES = ("rice_10mm", "rice_15mm", "lentil_10mm", "lentil_15mm")
# The preset's phases, as (label, file, function) of the function whose cumulative time is it.
PHASES = [
    ("whole run", "orientflow/app.py", "main"),
    ("thesis_comparison (scores, inlet estimates, fit)", "fitting/thesis.py",
     "thesis_comparison"),
    ("inlet estimates (Nadler, start law)", "fitting/inlet.py", "prepare_inlets"),
    ("fit (search and local uncertainty)", "fitting/driver.py", "fit"),
    ("global phase: the Latin hypercube's batch", "optimizers/base.py", "batch"),
    ("exploration (CMA-ES, optimizer.explore > 0)", "optimizers/least_squares.py",
     "_explore"),
    ("  of it: the CMA-ES constructor (imports nevergrad)", "optimizers/cma.py", "__init__"),
    ("local least squares", "optimizers/least_squares.py", "_local"),
    ("  of it: Jacobians", "optimizers/least_squares.py", "jacobian"),
    ("local uncertainty", "uncertainty/local.py", "local_uncertainty"),
    ("  of it: its solves", "fitting/objective.py", "residual_maps"),
    ("  of it: its statistics", "uncertainty/covariance.py", "statistics"),
    ("every batch of solves (march)", "schemes/march.py", "solve_batch"),
    ("every single solve", "schemes/march.py", "solve"),
    ("re-lifting inlets", "fitting/inlet.py", "relift"),
    ("scoring", "orientflow/scores.py", "score"),
]
# Runs orientflow's main under cProfile with a CPU clock; argv: the stats file, then the app's.
PROFILED = """import cProfile, runpy, sys, time
out = sys.argv.pop(1)
profile = cProfile.Profile(time.process_time)
try:
    profile.runcall(runpy.run_module, "orientflow", run_name="__main__", alter_sys=True)
except SystemExit:
    pass
profile.dump_stats(out)
"""


def run_preset(checkout: Path, scenes: list[Path], out: Path, overrides: list[str],
               profile: Path | None = None) -> tuple[float, float, str]:
    """``(wall s, CPU s, tables)`` of one preset run of ``checkout`` into ``out`` (under
    cProfile into ``profile`` if given)."""
    names = "[" + ",".join(str(p) for p in scenes) + "]"
    start = ["-m", "orientflow"] if profile is None else ["-c", PROFILED, str(profile)]
    command = [sys.executable, *start, "+experiment=thesis", "scene=file",
               f"scene.names={names}", "+scene.label=thesis", f"hydra.run.dir={out}",
               *overrides]
    wall, cpu, done = run_child(command, cwd=out.parent, capture_output=True, text=True,
                                env={**os.environ, "PYTHONPATH": str(checkout)})
    if done.returncode != 0:
        raise RuntimeError(f"{checkout}: preset failed:\n{done.stderr[-3000:]}")
    tables = (out / "thesis_tables.md").read_text()
    return wall, cpu, tables


def fitted(out: Path) -> dict:
    """What the preset run in ``out`` found, from its ``result.h5``."""
    import h5py

    with h5py.File(out / "result.h5", "r") as result:
        attributes = result["fit"].attrs
        return {"stop": str(attributes["stop_reason"]),
                "evaluations": int(attributes["n_evaluations"]),
                "err": float(attributes["best_value"]),
                "law": {name: float(value)
                        for name, value in result["fit/best_parameters"].attrs.items()},
                "fractions": json.loads(attributes["inlet_fractions"]),
                "termination": json.loads(attributes["optimizer_report"]).get("termination")}


def seed_table(seeds: list[int], scenes: list[Path], root: Path, overrides: list[str]
               ) -> str:
    """This checkout's preset once per global-phase seed: a Markdown table of the results."""
    rows = []
    for seed in seeds:
        out = root / f"seed_{seed}"
        wall, cpu, _ = run_preset(ROOT, scenes, out, [f"optimizer.seed={seed}", *overrides])
        found = fitted(out)
        print(f"seed {seed}: wall {wall:.1f} s, CPU {cpu:.1f} s, {found}", file=sys.stderr,
              flush=True)
        law = ", ".join(f"{value:.4g}" for value in found["law"].values())
        fractions = ", ".join(f"{value:.3f}" for value in found["fractions"].values())
        rows.append([seed, f"{found['stop']} ({found['termination']})",
                     found["evaluations"], f"{found['err']:.3f}", law, fractions,
                     f"{cpu:.1f}"])
    names = ", ".join(found["law"])
    return markdown_table(["seed", "stop", "evaluations", "mean Err", names, "inlet f",
                           "CPU s"], rows)


def phase_table(profile: Path) -> str:
    """CPU s of each of ``PHASES`` in the cProfile stats ``profile``."""
    import pstats

    stats = pstats.Stats(str(profile)).stats  # type: ignore[attr-defined]
    rows = []
    for label, path, function in PHASES:
        seconds = sum(entry[3] for (file, _, name), entry in stats.items()
                      if name == function and file.endswith(path))
        rows.append([label, f"{seconds:.1f}"])
    return markdown_table(["phase", "CPU s (profiled)"], rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", type=Path, help="checkout of the older commit")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seeds", type=int, nargs="+",
                        help="run this checkout's preset once per global-phase seed instead")
    parser.add_argument("--profile", action="store_true",
                        help="profile this checkout's preset in one process instead")
    quick_argument(parser)
    parser.add_argument("overrides", nargs="*", help="Hydra overrides for this checkout")
    args = parser.parse_args()
    checkouts = {"this checkout": (ROOT, list(args.overrides))}
    if args.baseline is not None and not (args.baseline / "orientflow" / "conf").exists():
        parser.error(f"{args.baseline}/orientflow/conf is missing: link it to its conf/ "
                     "(ln -s ../conf orientflow/conf) so the baseline runs its own configs")
    if args.baseline is not None and not args.quick:
        checkouts["baseline"] = (args.baseline.resolve(), [])
    # --seeds and --profile measure this checkout alone: on its own packaged scenes (a preset
    # tuned on the baseline's scene files fell into another minimum on these).
    alone = bool(args.seeds or args.profile)
    scene_source = (ROOT if alone else args.baseline or ROOT).resolve() / "orientflow" / "data"
    # --quick: the smallest preset run that still fits (as tests/test_fitting_thesis.py).
    extra = (["optimizer.budget=3", "fit.num_workers=1", "inlet.rounds=1",
              "inlet.fraction=keep", "fit.uncertainty=false"] if args.quick else [])
    repeats = 1 if args.quick else args.repeats
    timings: dict[str, list[tuple[float, float]]] = {name: [] for name in checkouts}
    tables = {}
    # Under benchmarks/out (git-ignored), not /tmp: a long run must not lose its directory.
    OUT.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=OUT, prefix="preset_speed_") as directory:
        root = Path(directory)
        scenes = []
        for name in THESIS_SCENES:
            scenes.append(root / f"{name}.h5")
            shutil.copy(scene_source / f"{name}.h5", scenes[-1])
        if args.profile:
            out, stats = root / "profiled", root / "preset.prof"
            wall, cpu, _ = run_preset(ROOT, scenes, out, ["fit.num_workers=1",
                                                          *args.overrides, *extra], stats)
            command = " ".join(sys.argv[1:])
            print("\n".join(header(f".venv/bin/python benchmarks/preset_speed.py {command}")))
            print(f"one process, profiled: wall {wall:.1f} s, CPU {cpu:.1f} s; "
                  f"{fitted(out)}\n")
            print(phase_table(stats))
            return
        if args.seeds:
            command = " ".join(sys.argv[1:])
            print("\n".join(header(f".venv/bin/python benchmarks/preset_speed.py {command}")))
            print(seed_table(args.seeds[:1] if args.quick else args.seeds, scenes, root,
                             [*args.overrides, *extra]))
            return
        for round_ in range(repeats):
            for name, (checkout, overrides) in checkouts.items():
                out = root / f"{name.replace(' ', '_')}_{round_}"
                wall, cpu, tables[name] = run_preset(checkout, scenes, out,
                                                     [*overrides, *extra])
                timings[name].append((wall, cpu))
                print(f"{name} round {round_}: wall {wall:.1f} s, CPU {cpu:.1f} s",
                      file=sys.stderr, flush=True)
    medians = {name: (statistics.median(w for w, _ in values),
                      statistics.median(c for _, c in values))
               for name, values in timings.items()}
    command = " ".join(sys.argv[1:])
    print("\n".join(header(f".venv/bin/python benchmarks/preset_speed.py {command}",
                           f"; scenes: the thesis scenes of {scene_source}")))
    rows = [[name, f"{wall:.1f}", f"{cpu:.1f}", len(timings[name]),
             " ".join(f"{w:.1f}/{c:.1f}" for w, c in timings[name])]
            for name, (wall, cpu) in medians.items()]
    print(markdown_table(["code", "wall median s", "CPU median s", "runs",
                          "each run wall/CPU s"], rows))
    if "baseline" in medians:
        wall = medians["baseline"][0] / medians["this checkout"][0]
        cpu = medians["baseline"][1] / medians["this checkout"][1]
        print(f"\nbaseline / this checkout: {wall:.2f} (wall), {cpu:.2f} (CPU, process and "
              "workers)")
    for name, text in tables.items():
        print(f"\n{name}: first table lines\n")
        print("\n".join(text.splitlines()[:8]))


if __name__ == "__main__":
    main()
