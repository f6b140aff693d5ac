"""Where the CPU of a whole ``orientflow output=minimal`` command goes outside the numerics:
Hydra's compose, its job set-up, the app's own work around the workflow.

    .venv/bin/python benchmarks/hydra_phases.py [--repeats 5] [--baseline /tmp/base]
    .venv/bin/python benchmarks/hydra_phases.py --quick    # smoke: one process each

Each process runs the real command (``orientflow.app.main``, as ``python -m orientflow``
does) with the phases timed by ``time.process_time`` around the functions that exist in
every checkout since the fourth session (Hydra's ``compose_config`` and ``run_job``, the
app's callback, task function and ``run_workflow``).  Processes are interleaved: this
checkout with its compose cache filled (what a later run with the same group choices
costs), with an empty cache of its own (a first run, or one after a config change), and
``--baseline`` (an older checkout, its package first on ``PYTHONPATH`` with
``orientflow/conf`` linked to its ``conf/``).  Pin it to one core (``taskset -c 0``).
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from _common import CPU_TIMER, OUT, USER_ENVIRONMENT, header, markdown_table, quick_argument

ROOT = Path(__file__).resolve().parents[1]
OVERRIDES = ["output=minimal"]
PHASES = (
    "interpreter and the yardstick's imports (hydra, omegaconf, numpy, h5py)",
    "import orientflow.app",
    "Hydra's compose (once)",
    "the app's callback (validate, claim the run directory)",
    "Hydra's job set-up (config copies, logging, .hydra/*.yaml)",
    "the app's run around the workflow (the job's YAML, objects built, result.h5, the "
    "return value)",
    "the workflow (scenes, inlet estimate, solve, scores)",
    "the rest (override checks, Hydra's arguments and plugins, run mode, exit)",
)
# Printed by the child: the CPU s of each of PHASES.  The task function is the app's run
# (``_run`` where it exists, ``run`` in older checkouts, whose task read result.h5 back).
SCRIPT = """
import sys, time
start = time.process_time()
import hydra, omegaconf, numpy, h5py
yardstick = time.process_time()
from orientflow import app
imported = time.process_time()
import hydra._internal.hydra as hydra_core
spent = dict.fromkeys(("compose", "run_job", "callback", "workflow", "task", "read"), 0.0)
""" + CPU_TIMER + """
timed(hydra_core.Hydra, "compose_config", "compose")
timed(hydra_core, "run_job", "run_job")
timed(app.OutputDirectoryCheck, "on_run_start", "callback")
timed(app, "run_workflow", "workflow")
timed(app, "_run" if hasattr(app, "_run") else "run", "task")
timed(app.artifacts, "read_summary", "read")
sys.argv = ["orientflow", *sys.argv[1:]]
try:
    app.main()
except SystemExit:
    pass
done = time.process_time()
own = spent["task"] + spent["read"]
named = [yardstick, imported - yardstick, spent["compose"], spent["callback"],
         spent["run_job"] - own, own - spent["workflow"], spent["workflow"]]
print(*named, done - sum(named))
"""


def one_process(checkout: Path, out: Path, cache: Path) -> list[float]:
    """CPU seconds of each of :data:`PHASES` in one fresh process of ``checkout``."""
    done = subprocess.run([sys.executable, "-c", SCRIPT, *OVERRIDES, f"hydra.run.dir={out}"],
                          capture_output=True, text=True, check=True, cwd=out.parent,
                          env={**USER_ENVIRONMENT, "PYTHONPATH": str(checkout),
                               "ORIENTFLOW_COMPOSE_CACHE": str(cache)})
    return [float(word) for word in done.stdout.split()[-len(PHASES):]]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--baseline", type=Path, help="checkout of an older commit")
    quick_argument(parser)
    args = parser.parse_args()
    repeats = 1 if args.quick else args.repeats
    OUT.mkdir(parents=True, exist_ok=True)
    out = Path(tempfile.mkdtemp(prefix="hydra_phases_", dir=OUT))
    cache = out / "compose_cache"
    runs = {"compose cache filled": ROOT, "compose cache empty": ROOT}
    if args.baseline is not None and not args.quick:
        runs["baseline"] = args.baseline.resolve()
    one_process(ROOT, out / "fill", cache)  # fills the shared cache; not counted
    found: dict[str, list[list[float]]] = {label: [] for label in runs}
    for round_ in range(repeats):
        for index, (label, checkout) in enumerate(runs.items()):
            directory = out / f"run_{index}_{round_}"
            own = directory.with_name(f"{directory.name}_cache")
            found[label].append(one_process(checkout, directory,
                                            own if label == "compose cache empty" else cache))
    command = f".venv/bin/python benchmarks/hydra_phases.py {' '.join(sys.argv[1:])}"
    print("\n".join(header(command)))
    print(f"\nCPU s of `orientflow {' '.join(OVERRIDES)}` by phase, medians of {repeats} "
          "processes (the total: the median of the processes' sums):\n")
    rows = [[phase, *(f"{statistics.median(p[k] for p in found[label]):.3f}"
                      for label in runs)] for k, phase in enumerate(PHASES)]
    rows.append(["total", *(f"{statistics.median(sum(p) for p in found[label]):.3f}"
                            for label in runs)])
    print(markdown_table(["phase", *runs], rows))


if __name__ == "__main__":
    main()
