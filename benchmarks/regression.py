"""Regression guard: the core schemes' numpy paths, this checkout against a named older commit.

    taskset -c 0 nice .venv/bin/python benchmarks/regression.py --commit 3800a1c [--rounds 6]
    taskset -c 0 nice .venv/bin/python benchmarks/regression.py --baseline /tmp/reg_3800a1c
    .venv/bin/python benchmarks/regression.py --quick     # smoke: tiny grid, one round

Before a release: ``bash tasks.sh regression <commit>`` (the first command, docs/speed.md).

``--commit`` exports the older commit with ``git archive`` into a temporary directory
(removed afterwards; the repository is not touched); ``--baseline`` names a checkout that is
already there (an export or a worktree).  Then fresh processes of the two checkouts alternate,
the order swapped every round (this, older; older, this; ...), so that a slow phase of the
machine hits both alike.  Each process imports its own package first on ``sys.path``, with
this venv's interpreter and ``ORIENTFLOW_DISABLE_NUMBA=1``, so every scheme runs its numpy
step; it solves ``kinematic_hopper()`` (the thesis grid, planar, ``on_failure='mask'``) with
every core scheme and both shipped laws, ``--repeats`` solves of each after a warm-up, and
reports each case's median CPU (``process_time``) and wall time.

The table gives, per case, the medians over processes, the ratio this / older of the CPU
medians, and its spread: half the range of the per-round ratios (round ``r``'s process of
this checkout against round ``r``'s of the older one).  A case is flagged when its ratio is
above 1 by more than its spread *and* above ``--limit`` (default 1.05); a flagged case makes
the exit status 1 (not with ``--quick``, whose one round measures nothing).  Pin it to one
core (``taskset -c 0``): the children inherit it.  With ``--quick`` the older checkout is this
one again (one process each), so the comparison runs.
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
DEFAULT_LIMIT = 1.05

# Run by each process with its checkout first on sys.path; uses only the API that every
# commit since the kernels (issue 14) has: orientflow.solve(scene, law, name, on_failure=).
CHILD = """
import json, statistics, sys, time
import orientflow as of
quick, repeats = {quick!r}, {repeats!r}
scene = of.kinematic_hopper(nx=20, ny=25, spacing=6.9) if quick else of.kinematic_hopper()
cases = [(law, name) for law in {laws!r} for name in {schemes!r}
         if name in of.SCHEMES]
cpu = {{f"{{law}} {{name}}": [] for law, name in cases}}
wall = {{key: [] for key in cpu}}
for round_ in range(repeats + 1):  # round 0 warms up (first-call costs, caches)
    for law, name in cases:
        start_cpu, start = time.process_time(), time.perf_counter()
        of.solve(scene, getattr(of, law)(), name, on_failure="mask")
        if round_:
            wall[f"{{law}} {{name}}"].append(time.perf_counter() - start)
            cpu[f"{{law}} {{name}}"].append(time.process_time() - start_cpu)
print(json.dumps({{"file": of.__file__,
                  "cpu": {{k: statistics.median(v) for k, v in cpu.items()}},
                  "wall": {{k: statistics.median(v) for k, v in wall.items()}}}}))
"""


def measure(checkout: Path, quick: bool, repeats: int, laws: tuple[str, ...],
            schemes: tuple[str, ...]) -> dict[str, dict[str, float]]:
    """``{"cpu": {case: s}, "wall": {case: s}}``: the medians per ``"law scheme"`` of one
    fresh process of ``checkout``."""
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
    return {"cpu": out["cpu"], "wall": out["wall"]}


def export(commit: str, directory: Path) -> Path:
    """The tree of ``commit`` (``git archive``) unpacked into ``directory / "baseline"``."""
    path = directory / "baseline"
    path.mkdir()
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", commit],
                             capture_output=True, check=False)
    if archive.returncode != 0:
        raise SystemExit(f"--commit {commit}: git archive failed: "
                         f"{archive.stderr.decode(errors='replace').strip()}")
    subprocess.run(["tar", "-x", "-C", str(path)], input=archive.stdout, check=True)
    return path


def compare(this: list[dict[str, dict[str, float]]], older: list[dict[str, dict[str, float]]],
            limit: float) -> tuple[list[list[str]], list[str]]:
    """The table's rows and the flagged cases, from the processes of both checkouts (round
    ``r`` of one paired with round ``r`` of the other)."""
    rows, flagged = [], []
    for case in this[0]["cpu"]:
        def median(runs, kind, key=case):
            return statistics.median(run[kind][key] for run in runs)
        row = [case, f"{1e3 * median(this, 'cpu'):.1f}", f"{1e3 * median(this, 'wall'):.1f}"]
        if older and case in older[0]["cpu"]:
            ratio = median(this, "cpu") / median(older, "cpu")
            pairs = [a["cpu"][case] / b["cpu"][case] for a, b in zip(this, older, strict=True)]
            spread = (max(pairs) - min(pairs)) / 2
            slower = ratio - 1 > spread and ratio > limit
            row += [f"{1e3 * median(older, 'cpu'):.1f}", f"{1e3 * median(older, 'wall'):.1f}",
                    f"{ratio:.3f}", f"{spread:.3f}",
                    f"{median(this, 'wall') / median(older, 'wall'):.3f}",
                    "**slower**" if slower else ""]
            if slower:
                flagged.append(f"{case} ({ratio:.2f} +- {spread:.2f})")
        rows.append(row)
    return rows, flagged


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    older_source = parser.add_mutually_exclusive_group()
    older_source.add_argument("--commit", help="the older commit (hash, tag or branch), "
                              "exported with git archive")
    older_source.add_argument("--baseline", type=Path,
                              help="a checkout of the older commit that exists already")
    parser.add_argument("--rounds", type=int, default=6, help="processes per checkout")
    parser.add_argument("--repeats", type=int, default=5, help="solves per case and process")
    parser.add_argument("--limit", type=float, default=DEFAULT_LIMIT,
                        help="flag a case whose ratio this / older exceeds this and its spread")
    parser.add_argument("--schemes", nargs="*", default=list(SCHEMES))
    parser.add_argument("--laws", nargs="*", default=list(LAWS), choices=LAWS)
    quick_argument(parser)
    args = parser.parse_args()
    if args.baseline is not None and not (args.baseline / "orientflow").is_dir():
        parser.error(f"--baseline {args.baseline}: no orientflow package in it")
    rounds, repeats = (1, 1) if args.quick else (args.rounds, args.repeats)
    # --quick: one process each, one law, two schemes on a tiny grid (the smoke test's budget).
    laws, schemes = (LAWS[:1], ("implicit", "semi_lagrangian")) if args.quick else (
        tuple(args.laws), tuple(args.schemes))
    name = "this checkout (again)" if args.quick else args.commit or str(args.baseline)
    with tempfile.TemporaryDirectory(prefix="regression_") as directory:
        checkouts = {"this": ROOT}
        if args.quick:
            checkouts["older"] = ROOT
        elif args.commit:
            checkouts["older"] = export(args.commit, Path(directory))
        elif args.baseline is not None:
            checkouts["older"] = args.baseline.resolve()
        results: dict[str, list[dict[str, dict[str, float]]]] = {key: [] for key in checkouts}
        for round_ in range(rounds):
            order = list(checkouts) if round_ % 2 == 0 else list(reversed(checkouts))
            for key in order:
                results[key].append(measure(checkouts[key], args.quick, repeats, laws,
                                            schemes))
            print(f"round {round_ + 1}/{rounds} done", file=sys.stderr, flush=True)
    rows, flagged = compare(results["this"], results.get("older", []), args.limit)
    affinity = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    pinning = f"taskset -c {affinity[0]} " if len(affinity) == 1 else ""
    command = f"{pinning}.venv/bin/python benchmarks/regression.py {' '.join(sys.argv[1:])}"
    older = "older" in results
    print("\n".join(header(command, f"; older: {name}" if older else "")))
    columns = ["case (numpy path)", "this CPU ms", "this wall ms"]
    if older:
        columns += ["older CPU ms", "older wall ms", "this / older (CPU)", "spread",
                    "this / older (wall)", ""]
    print(markdown_table(columns, rows))
    print(f"\n{rounds} alternating processes per checkout, {repeats} solves per case and "
          "process (medians of medians); spread: half the range of the per-round CPU ratios.")
    if flagged:
        print(f"\nSlower than {name} by more than the spread and {args.limit:.2f}x: "
              + ", ".join(flagged))
        # One tiny round against itself has no spread, so --quick flags noise on a loaded
        # machine; it checks that the comparison runs, and only a real comparison fails.
        if not args.quick:
            raise SystemExit(1)


if __name__ == "__main__":
    main()
