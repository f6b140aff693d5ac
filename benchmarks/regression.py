"""Regression guard: the core schemes' numpy paths, this checkout against a named older commit.

    taskset -c 0 nice .venv/bin/python benchmarks/regression.py --commit 3800a1c [--rounds 6]
    .venv/bin/python benchmarks/regression.py --quick     # smoke: this checkout, tiny grid

Checks the older commit out into a temporary git worktree (``git worktree add --detach``,
removed afterwards), then alternates fresh processes of the two checkouts (this, older,
this, older, ...; each process imports its own package first on ``sys.path``, with this
venv's interpreter and ``ORIENTFLOW_DISABLE_NUMBA=1``, so every scheme runs its numpy step).
Each process solves ``kinematic_hopper()`` (the thesis grid, planar, ``on_failure='mask'``)
with every core scheme and both shipped laws, one solve of each per round after a warm-up,
and reports the median CPU time (``process_time``) per case; the table gives the median over
processes and the ratio this / older.  A ratio above ``--limit`` (default 1.10) is flagged
and makes the exit status 1, so the guard can run before a release.  Pin it to one core
(``taskset -c 0``): the children inherit it.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from _common import header, markdown_table, quick_argument

ROOT = Path(__file__).resolve().parents[1]
SCHEMES = ("explicit", "heun", "implicit", "crank_nicolson", "implicit_linear",
           "crank_nicolson_linear", "semi_lagrangian")
LAWS = ("Nadler", "LinearZeta")

# Run by each process with its checkout first on sys.path; uses only the API that every
# commit since the kernels (issue 14) has: orientflow.solve(scene, law, name, on_failure=).
CHILD = """
import json, statistics, sys, time
import orientflow as of
quick, repeats = {quick!r}, {repeats!r}
scene = of.kinematic_hopper(nx=20, ny=25, spacing=6.9) if quick else of.kinematic_hopper()
cases = [(law, name) for law in {laws!r} for name in {schemes!r}
         if name in of.SCHEMES]
times = {{f"{{law}} {{name}}": [] for law, name in cases}}
for round_ in range(repeats + 1):  # round 0 warms up (first-call costs, caches)
    for law, name in cases:
        start = time.process_time()
        of.solve(scene, getattr(of, law)(), name, on_failure="mask")
        if round_:
            times[f"{{law}} {{name}}"].append(time.process_time() - start)
print(json.dumps({{"file": of.__file__,
                  "cpu": {{k: statistics.median(v) for k, v in times.items()}}}}))
"""


def measure(checkout: Path, quick: bool, repeats: int, laws: tuple[str, ...],
            schemes: tuple[str, ...]) -> dict[str, float]:
    """Median CPU seconds per ``"law scheme"`` of one fresh process of ``checkout``."""
    script = CHILD.format(quick=quick, repeats=repeats, laws=laws, schemes=schemes)
    environment = {**os.environ, "PYTHONPATH": str(checkout), "ORIENTFLOW_DISABLE_NUMBA": "1"}
    # cwd: a directory holding no orientflow package, so PYTHONPATH decides which one runs.
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          env=environment, cwd=tempfile.gettempdir())
    if done.returncode != 0:
        raise RuntimeError(f"{checkout}: the timing process failed:\n{done.stderr[-3000:]}")
    out = json.loads(done.stdout.strip().splitlines()[-1])
    if not Path(out["file"]).resolve().is_relative_to(checkout.resolve()):
        raise RuntimeError(f"{checkout}: the process imported {out['file']} instead")
    return out["cpu"]


def worktree(commit: str, directory: Path) -> Path:
    """A detached git worktree of ``commit`` in ``directory`` (its configs linked where the
    package looks for them, as the editable install does)."""
    path = directory / "baseline"
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "--quiet",
                    str(path), commit], check=True)
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--commit", help="the older commit (hash, tag or branch)")
    parser.add_argument("--rounds", type=int, default=6, help="processes per checkout")
    parser.add_argument("--repeats", type=int, default=5, help="solves per case and process")
    parser.add_argument("--limit", type=float, default=1.10,
                        help="flag a case whose ratio this / older exceeds this")
    parser.add_argument("--schemes", nargs="*", default=list(SCHEMES))
    quick_argument(parser)
    args = parser.parse_args()
    rounds, repeats = (1, 1) if args.quick else (args.rounds, args.repeats)
    # --quick: one process, one law, two schemes on a tiny grid (the smoke test's budget).
    laws, schemes = (LAWS[:1], ("implicit", "semi_lagrangian")) if args.quick else (
        LAWS, tuple(args.schemes))
    with tempfile.TemporaryDirectory(prefix="regression_") as directory:
        checkouts = {"this checkout": ROOT}
        if args.commit and not args.quick:
            checkouts["older"] = worktree(args.commit, Path(directory))
        try:
            results: dict[str, list[dict[str, float]]] = {name: [] for name in checkouts}
            for round_ in range(rounds):
                for name, checkout in checkouts.items():
                    results[name].append(measure(checkout, args.quick, repeats, laws,
                                                 schemes))
                print(f"round {round_ + 1}/{rounds} done", file=sys.stderr, flush=True)
        finally:
            if "older" in checkouts:
                subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force",
                                str(checkouts["older"])], check=False)
    medians = {name: {case: statistics.median(r[case] for r in runs if case in r)
                      for case in runs[0]} for name, runs in results.items()}
    this = medians["this checkout"]
    older = medians.get("older", {})
    rows, flagged = [], []
    for case, seconds in this.items():
        row = [case, f"{1e3 * seconds:.1f}"]
        if case in older:
            ratio = seconds / older[case]
            row += [f"{1e3 * older[case]:.1f}", f"{ratio:.3f}"]
            if ratio > args.limit:
                flagged.append(f"{case} ({ratio:.2f})")
        rows.append(row)
    affinity = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    pinning = f"taskset -c {affinity[0]} " if len(affinity) == 1 else ""
    command = f"{pinning}.venv/bin/python benchmarks/regression.py {' '.join(sys.argv[1:])}"
    print("\n".join(header(command, f"; older commit {args.commit}" if older else "")))
    columns = ["case (numpy path)", "this CPU median ms"]
    if older:
        columns += [f"{args.commit} CPU median ms", "this / older"]
    print(markdown_table(columns, rows))
    print(f"\n{rounds} alternating processes per checkout, {repeats} solves per case and "
          "process (medians of medians).")
    if flagged:
        print(f"\nSlower than {args.commit} by more than {args.limit:.2f}x: "
              + ", ".join(flagged))
        raise SystemExit(1)


if __name__ == "__main__":
    main()
