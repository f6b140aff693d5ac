"""Where the error of the march comes from at the thesis grid (issue 6).

Rice 10 mm, Nadler law, error against the streamline reference over the physical thesis
window: Crank-Nicolson with 1, 2 and 4 substeps (the y step), with finite-difference and with
exact velocity gradients (the kinematics), and ``crank_nicolson_linear`` with the second- and
fourth-order ``dA/dx`` (the advection stencil), on the thesis grid and refined x0.5 and
x0.25 (the x spacing).

Usage:

    taskset -c 0 .venv/bin/python benchmarks/error_budget.py

Prints a markdown table (also written to benchmarks/out/error_budget.md).  References are
cached under benchmarks/out/reference (the x0.25 one takes about half a minute).
"""

from __future__ import annotations

import argparse

import numpy as np
from _common import (
    OUT,
    header,
    markdown_table,
    physical_window,
    publish,
    quick_argument,
    scene,
)

import orientflow as of
from orientflow.reference import reference_solution, solution_error

RUNS = [
    ("crank_nicolson", 1, {}), ("crank_nicolson", 2, {}), ("crank_nicolson", 4, {}),
    ("crank_nicolson", 2, {"exact_gradient": True}),
    ("crank_nicolson_linear", 1, {}), ("crank_nicolson_linear", 1, {"x_order": 4}),
    ("crank_nicolson_linear", 1, {"x_order": 4, "exact_gradient": True}),
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    quick_argument(parser)
    args = parser.parse_args()
    law = of.Nadler()
    rows = []
    # --quick: the x4 grid and two runs; nothing written.
    for grid in (4.0,) if args.quick else (1.0, 0.5, 0.25):
        sc = scene("rice", 10.0, grid)
        window = physical_window(sc)
        reference = reference_solution(sc, law, nodes=window, cache_dir=OUT / "reference")
        for name, substeps, options in RUNS[:2] if args.quick else RUNS:
            settings = {k: v for k, v in options.items() if k == "x_order"}  # the scheme's
            solution = of.solve(sc, law, of.schemes.make_scheme(name, **settings),
                                substeps=substeps, exact_gradient=options.get("exact_gradient",
                                                                              False))
            error = solution_error(solution.A, solution.valid, reference, window)
            frobenius = np.linalg.norm(solution.A - reference.A, axis=(-2, -1))
            trusted = reference.computed & solution.valid & window
            i, j = np.unravel_index(np.argmax(np.where(trusted, frobenius, -1.0)),
                                    frobenius.shape)
            height = sc.provenance["height_above_outlet_mm"] + sc.y[-1] - sc.y[i]
            rows.append([f"x{grid:g}", name, substeps,
                         ", ".join(f"{k}={v}" for k, v in options.items()) or "-",
                         f"{error.mean_frobenius:.2e}", f"{error.max_frobenius:.2e}",
                         f"{height:.1f} mm, X {sc.x[j] - sc.x.mean():+.1f} mm"])
    table = markdown_table(["grid", "scheme", "substeps", "options", "mean err", "max err",
                            "max err at (height above outlet, X)"], rows)
    text = "\n".join([*header("taskset -c 0 .venv/bin/python benchmarks/error_budget.py"),
                      table]) + "\n"
    publish(text, None if args.quick else "error_budget.md")


if __name__ == "__main__":
    main()
