"""Core speed (issue 2): wall time of one solve on the 78 x 119 thesis grid, planar.

Regenerates the table of docs/benchmarks.md, section "Core speed (issue 2)":

    taskset -c 0 .venv/bin/python benchmarks/core_speed.py [--repeats 30] [--fsolve-repeats 2]

Each figure is the median (and minimum) over repeats of ``orientflow.solve`` on
``orientflow.kinematic_hopper()`` with its defaults (check=True included, so the realisability
check is timed too).  ``implicit_fsolve`` is timed in the same run, fewer times (it is slow),
so the ratio to ``implicit`` compares like with like.  Targets: explicit < 15 ms median,
implicit <= 1/100 of implicit_fsolve (Nadler); the default scheme <= 30 ms (Nadler) and
<= 60 ms (linear-zeta).
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import statistics
import time

import numpy as np

import orientflow as of

FAST_SCHEMES = ("explicit", "heun", "implicit", "crank_nicolson")


def time_solve(scene, law, scheme: str, repeats: int, warm_up: bool = True
               ) -> tuple[list[float], list[float], of.Solution]:
    """Wall and process CPU times (s) of ``repeats`` solves (after one warm-up solve), and
    the last solution.  CPU time is less sensitive than wall time to other processes."""
    solution = of.solve(scene, law, scheme) if warm_up else None
    wall, cpu = [], []
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        solution = of.solve(scene, law, scheme)
        wall.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    return wall, cpu, solution


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as cpuinfo:
            for line in cpuinfo:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30, help="timed solves per fast scheme")
    parser.add_argument("--fsolve-repeats", type=int, default=2, help="timed fsolve solves")
    args = parser.parse_args()

    scene = of.kinematic_hopper()
    ny, nx = scene.shape
    rows = []
    ratios = {}
    for law in (of.Nadler(), of.LinearZeta()):
        medians, cpu_medians = {}, {}
        for scheme in (*FAST_SCHEMES, "implicit_fsolve"):
            repeats = args.fsolve_repeats if scheme == "implicit_fsolve" else args.repeats
            times, cpu, solution = time_solve(scene, law, scheme, repeats,
                                              warm_up=scheme != "implicit_fsolve")
            medians[scheme] = statistics.median(times)
            cpu_medians[scheme] = statistics.median(cpu)
            d = solution.diagnostics
            per_row = d.newton_iterations / (ny - 1) if d.newton_iterations else 0.0
            rows.append((law.name, scheme, 1e3 * medians[scheme], 1e3 * min(times),
                         1e3 * statistics.median(cpu), repeats, per_row, d.n_invalid,
                         d.realisability.n_failing))
        ratios[law.name] = (medians["implicit_fsolve"] / medians["implicit"],
                            cpu_medians["implicit_fsolve"] / cpu_medians["implicit"])

    affinity = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    print("## Core speed (issue 2)\n")
    print(f"Machine: {os.cpu_count()} CPUs ({cpu_model()}), process pinned to CPUs {affinity}; "
          f"numpy {np.__version__}, Python {platform.python_version()}; "
          f"{datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC.\n")
    pinning = f"taskset -c {','.join(map(str, affinity))} " if len(affinity) == 1 else ""
    print(f"Command: `{pinning}.venv/bin/python benchmarks/core_speed.py "
          f"--repeats {args.repeats} --fsolve-repeats {args.fsolve_repeats}`\n")
    print(f"One `orientflow.solve` on `kinematic_hopper()` ({nx} x {ny} nodes, planar, "
          "check=True), wall time in ms. Iterations: Newton (fsolve: function evaluations) "
          "per grid row.\n")
    print("| law | scheme | median ms | min ms | CPU median ms | repeats | iterations/row "
          "| invalid nodes | non-realisable |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
    for law, scheme, median, best, cpu, repeats, per_row, invalid, failing in rows:
        print(f"| {law} | {scheme} | {median:.2f} | {best:.2f} | {cpu:.2f} | {repeats} "
              f"| {per_row:.2f} | {invalid} | {failing} |")
    print()
    for law, (wall, cpu) in ratios.items():
        target = " (target >= 100)" if law == "Nadler" else ""
        print(f"- {law}: implicit_fsolve / implicit = {wall:.0f} by wall-time median, "
              f"{cpu:.0f} by CPU-time median{target}.")


if __name__ == "__main__":
    main()
