"""Tolerance study of the streamline reference (issue 6): it converges as rtol tightens.

On the thesis grid and window of the rice and lentil 10 mm scenes, for both laws, the
reference is computed at rtol 1e-4 .. 1e-12 (atol = rtol / 100) and compared with the one at
rtol 1e-13: max and mean of |A - A_finest|_F over the window, and the compute time.

Usage:

    taskset -c 0 .venv/bin/python benchmarks/reference_tolerance.py

Prints the markdown table (also written to benchmarks/out/reference_tolerance.md).  Nothing
is cached: every reference is computed afresh.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _common import header, markdown_table, physical_window, publish, quick_argument, scene

import orientflow as of
from orientflow.reference import reference_solution

TOLERANCES = [1e-4, 1e-6, 1e-8, 1e-10, 1e-12]
FINEST = 1e-13


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    quick_argument(parser)
    args = parser.parse_args()
    # --quick: rice, Nadler, the x4 grid and two tolerances; nothing written.
    grains, laws = (("rice",), (of.Nadler(),)) if args.quick else (("rice", "lentil"), (
        of.Nadler(), of.LinearZeta()))
    finest_rtol, tolerances = (1e-8, TOLERANCES[:1]) if args.quick else (FINEST, TOLERANCES)
    rows = []
    for grain in grains:
        sc = scene(grain, 10.0, 4.0 if args.quick else 1.0)
        window = physical_window(sc)
        for law in laws:
            finest = reference_solution(sc, law, nodes=window, rtol=finest_rtol,
                                        atol=finest_rtol * 1e-2, cache_dir=False)
            for rtol in tolerances:
                start = time.perf_counter()
                ref = reference_solution(sc, law, nodes=window, rtol=rtol, atol=rtol * 1e-2,
                                         cache_dir=False)
                seconds = time.perf_counter() - start
                both = ref.computed & finest.computed
                gap = np.linalg.norm(ref.A[both] - finest.A[both], axis=(-2, -1))
                rows.append([f"{grain} 10 mm", law.name, f"{rtol:.0e}", f"{gap.max():.2e}",
                             f"{gap.mean():.2e}", f"{ref.info['max_landing_error_mm']:.1e}",
                             f"{seconds:.2f}", f"{int(ref.computed.sum())}/"
                             f"{int(ref.requested.sum())}"])
            print(f"{grain} {law.name}: {finest.summary()}", flush=True)
    table = markdown_table(["scene", "law", "rtol", "max gap to rtol 1e-13", "mean gap",
                            "landing error (mm)", "time (s)", "nodes computed"], rows)
    text = "\n".join([*header("taskset -c 0 .venv/bin/python benchmarks/reference_tolerance.py"),
                      table]) + "\n"
    publish(text, None if args.quick else "reference_tolerance.md")


if __name__ == "__main__":
    main()
