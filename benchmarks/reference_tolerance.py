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

import time

import numpy as np
from _common import OUT, machine, markdown_table, physical_window, scene, stamp

import orientflow as of
from orientflow.reference import reference_solution

TOLERANCES = [1e-4, 1e-6, 1e-8, 1e-10, 1e-12]
FINEST = 1e-13


def main() -> None:
    rows = []
    for grain in ("rice", "lentil"):
        sc = scene(grain, 10.0)
        window = physical_window(sc)
        for law in (of.Nadler(), of.LinearZeta()):
            finest = reference_solution(sc, law, nodes=window, rtol=FINEST, atol=FINEST * 1e-2,
                                        cache_dir=False)
            for rtol in TOLERANCES:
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
    header = ["scene", "law", "rtol", "max gap to rtol 1e-13", "mean gap", "landing error (mm)",
              "time (s)", "nodes computed"]
    text = "\n".join([
        "Command: `taskset -c 0 .venv/bin/python benchmarks/reference_tolerance.py`  ",
        f"Machine: {machine()}  ", f"Date: {stamp()}", "",
        markdown_table(header, rows)]) + "\n"
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "reference_tolerance.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
