"""The default scheme `semi_lagrangian` against the previous default (issue 9, item 1).

Four measurements, each against ``crank_nicolson_linear`` with ``x_order=4`` in the same run:

1. accuracy on the clean analytic scenes of the thesis grid (rice and lentil, 10 and 15 mm,
   Nadler and linear-zeta): mean and max ``|A - A_ref|_F`` over the flowing nodes of the
   thesis window against the streamline reference (:mod:`orientflow.reference`);
2. speed on rice 10 mm: interleaved repeats (one solve of each scheme in turn), medians of
   the CPU time (``time.process_time``) and the wall time of ``orientflow.solve``;
3. convergence order: under grid refinement (x4, x2, x1, x0.5 of the thesis spacing, one
   substep; with finite-difference and with exact velocity gradients) against the
   reference, and in y alone (substeps 1, 2, 4, 8 on the thesis grid) against the same
   scheme at 64 substeps;
4. realisability on noisy velocity (additive Gaussian noise of 0.5, 1, 2 % of max |v| on u
   and v, v clipped at the noise-level upward flow a scene accepts): non-realisable nodes
   (masked by the driver) and the mean error against the clean field's reference.

Usage (one core, as in docs/benchmarks.md):

    taskset -c 1 .venv/bin/python benchmarks/semi_lagrangian.py [--repeats 21] [--quick]

``--quick`` is the smoke mode (rice 10 mm, Nadler, coarse grids, 3 repeats).  Writes
``benchmarks/out/semi_lagrangian/{results.json, summary.md}`` and prints the summary;
progress on stderr.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from functools import partial
from pathlib import Path

import numpy as np
from _common import (
    LAWS,
    OUT,
    SCENES,
    interleaved,
    machine,
    markdown_table,
    physical_window,
    quick_argument,
    scene,
    stamp,
)
from stress_matrix import noisy

import orientflow as of
from orientflow.reference import reference_solution, solution_error

SCHEMES = {"semi_lagrangian": ("semi_lagrangian", {}),
           "crank_nicolson_linear/x4": ("crank_nicolson_linear", {"x_order": 4})}
GRIDS = [4.0, 2.0, 1.0, 0.5]
NOISE = [0.005, 0.01, 0.02]


def _progress(message: str, started: float) -> None:
    print(f"[{time.perf_counter() - started:6.0f}s] {message}", file=sys.stderr, flush=True)


def _reference(sc, law_name, window):
    return reference_solution(sc, LAWS[law_name](), nodes=window, cache_dir=OUT / "reference")


def accuracy(scenes, laws, started) -> list[dict]:
    rows = []
    for grain, width in scenes:
        sc = scene(grain, width)
        window = physical_window(sc)
        for law_name in laws:
            ref = _reference(sc, law_name, window)
            for label, (name, options) in SCHEMES.items():
                solution = of.solve(sc, LAWS[law_name](), name, on_failure="mask", **options)
                error = solution_error(solution.A, solution.valid, ref, window)
                rows.append({"scene": f"{grain} {width:g} mm", "law": law_name,
                             "scheme": label, "mean_error": error.mean_frobenius,
                             "max_error": error.max_frobenius, "n_nodes": error.n_nodes,
                             "masked": solution.diagnostics.n_masked})
            _progress(f"accuracy {grain} {width:g} mm {law_name}", started)
    return rows


def speed(laws, repeats, started) -> list[dict]:
    sc = scene("rice", 10.0)
    rows = []
    for law_name in laws:
        law = LAWS[law_name]()
        timings = interleaved({label: partial(of.solve, sc, law, name, on_failure="mask",
                                              **options)
                               for label, (name, options) in SCHEMES.items()}, repeats)
        for label, timing in timings.items():
            rows.append({"law": law_name, "scheme": label, "repeats": timing.repeats,
                         "wall_median_ms": 1e3 * timing.wall_median,
                         "cpu_median_ms": 1e3 * timing.cpu_median,
                         "cpu_min_ms": 1e3 * timing.cpu_min})
        _progress(f"speed {law_name}", started)
    return rows


def convergence(laws, grids, substeps, started) -> list[dict]:
    rows = []
    for law_name in laws:
        law = LAWS[law_name]()
        for grid in grids:
            sc = scene("rice", 10.0, grid)
            window = physical_window(sc)
            ref = _reference(sc, law_name, window)
            for label, (name, options) in SCHEMES.items():
                for exact in (False, True):
                    solution = of.solve(sc, law, name, exact_gradient=exact,
                                        on_failure="mask", **options)
                    error = solution_error(solution.A, solution.valid, ref, window)
                    rows.append({"kind": "grid", "law": law_name, "scheme": label,
                                 "grid": grid, "exact_gradient": exact,
                                 "mean_error": error.mean_frobenius,
                                 "max_error": error.max_frobenius})
            _progress(f"grid x{grid:g} {law_name}", started)
        sc = scene("rice", 10.0, grids[-2] if len(grids) > 1 else grids[0])
        for label, (name, options) in SCHEMES.items():
            fine = of.solve(sc, law, name, substeps=64, on_failure="mask", **options).A
            window = physical_window(sc)
            for k in substeps:
                A = of.solve(sc, law, name, substeps=k, on_failure="mask", **options).A
                gap = np.linalg.norm(A - fine, axis=(-2, -1))[window]
                rows.append({"kind": "substeps", "law": law_name, "scheme": label,
                             "substeps": k, "mean_error": float(gap.mean()),
                             "max_error": float(gap.max())})
        _progress(f"substeps {law_name}", started)
    return rows


def noise(levels, started) -> list[dict]:
    rows = []
    clean = scene("rice", 10.0)
    window = physical_window(clean)
    ref = _reference(clean, "nadler", window)
    for level in levels:
        sc = noisy(clean, additive=level)
        for (label, (name, options)), raw in itertools.product(SCHEMES.items(), (True, False)):
            # raw: plain differences of the noisy velocity, no below-noise stagnation; else
            # the defaults (gradient estimator "auto", stagnant below the noise level).
            extra = {"gradient": None, "stagnant_noise": 0.0} if raw else {}
            solution = of.solve(sc, of.Nadler(), name, on_failure="mask", **options, **extra)
            d = solution.diagnostics
            error = solution_error(solution.A, solution.valid, ref, window)
            rows.append({"noise": level, "scheme": label, "velocity": "raw" if raw else "auto",
                         "non_realisable": d.non_realisable_nodes,
                         "dependent": d.dependent_nodes, "masked": d.n_masked,
                         "window_valid": float((solution.valid & window).sum() / window.sum()),
                         "mean_error": error.mean_frobenius, "max_courant": d.max_courant})
        _progress(f"noise {level:.1%}", started)
    return rows


def orders(errors: list[float]) -> str:
    e = np.asarray(errors)
    return ", ".join(f"{o:.2f}" for o in np.log2(e[:-1] / e[1:]))


def ladder_table(rows: list[dict], step: str, by_gradient: bool) -> list[list[str]]:
    """Table rows ``[law, scheme, (velocity gradient,) errors along the ladder, orders]`` of
    the convergence ``rows``, coarsest ``step`` first (grid: largest coarsening factor;
    substeps: fewest), one row per law, scheme and (``by_gradient``) gradient kind."""
    coarsest_first = -1 if step == "grid" else 1
    table = []
    for law_name in dict.fromkeys(r["law"] for r in rows):
        for label in SCHEMES:
            for exact in (False, True) if by_gradient else (None,):
                chosen = sorted((r for r in rows if r["law"] == law_name and r["scheme"] == label
                                 and (exact is None or r["exact_gradient"] == exact)),
                                key=lambda r: coarsest_first * r[step])
                errors = [r["mean_error"] for r in chosen]
                gradient = [] if exact is None else ["exact" if exact else "differences"]
                table.append([law_name, label, *gradient,
                              " / ".join(f"{e:.2e}" for e in errors), orders(errors)])
    return table


def summarise(results: dict, args) -> str:
    options = "".join([" --quick" if args.quick else "", f" --repeats {args.repeats}"])
    lines = [f"Command: `taskset -c 1 .venv/bin/python benchmarks/semi_lagrangian.py{options}`  ",
             f"Machine: {results['machine']}  ", f"Date: {results['date']}", ""]
    lines += ["Clean analytic scenes, thesis grid (78 x 119), mean / max |A - A_ref|_F over the "
              "flowing nodes of the thesis window:", ""]
    table = []
    for row in results["accuracy"]:
        table.append([row["scene"], row["law"], row["scheme"], f"{row['mean_error']:.2e}",
                      f"{row['max_error']:.2e}", row["n_nodes"], row["masked"]])
    lines.append(markdown_table(["scene", "law", "scheme", "mean err", "max err",
                                 "window nodes scored", "masked nodes"], table))
    lines += ["", "Speed, rice 10 mm, thesis grid (interleaved repeats; ms):", ""]
    table, by = [], {(r["law"], r["scheme"]): r for r in results["speed"]}
    for (law_name, label), row in by.items():
        base = by[law_name, "crank_nicolson_linear/x4"]
        table.append([law_name, label, row["repeats"], f"{row['cpu_median_ms']:.1f}",
                      f"{row['cpu_min_ms']:.1f}", f"{row['wall_median_ms']:.1f}",
                      f"{row['cpu_median_ms'] / base['cpu_median_ms']:.2f}",
                      f"{row['wall_median_ms'] / base['wall_median_ms']:.2f}"])
    lines.append(markdown_table(["law", "scheme", "repeats", "CPU median", "CPU min",
                                 "wall median", "CPU / CN-linear x4", "wall / CN-linear x4"],
                                table))
    lines += ["", "Convergence under grid refinement (rice 10 mm, one substep; mean error "
              "against the reference; observed orders between successive grids):", ""]
    grid_rows = [r for r in results["convergence"] if r["kind"] == "grid"]
    table = ladder_table(grid_rows, "grid", True)
    grids = sorted({r["grid"] for r in grid_rows}, reverse=True)
    lines.append(markdown_table(["law", "scheme", "velocity gradient",
                                 "mean err at x" + " / x".join(f"{g:g}" for g in grids),
                                 "orders"], table))
    lines += ["", "Convergence in y alone (substeps; mean gap to the same scheme at 64 "
              "substeps over the window):", ""]
    sub_rows = [r for r in results["convergence"] if r["kind"] == "substeps"]
    table = ladder_table(sub_rows, "substeps", False)
    substeps = sorted({r["substeps"] for r in sub_rows})
    lines.append(markdown_table(["law", "scheme", "gap at substeps "
                                 + " / ".join(map(str, substeps)), "orders"], table))
    lines += ["", "Noisy velocity (rice 10 mm, Nadler, additive Gaussian noise on u and v; "
              "velocity `raw`: finite differences of the noisy field, no below-noise "
              "stagnation; `auto`: the defaults, gradient estimator auto and stagnant below "
              "the noise level; error against the clean field's reference over the valid "
              "window nodes):", ""]
    table = [[f"{r['noise']:.1%}", r["scheme"], r["velocity"], r["non_realisable"],
              r["dependent"],
              f"{r['window_valid']:.3f}", f"{r['mean_error']:.2e}", f"{r['max_courant']:.3g}"]
             for r in results["noise"]]
    lines.append(markdown_table(["noise", "scheme", "velocity", "non-realisable (masked)",
                                 "dependent (masked)", "window valid", "mean err",
                                 "max Courant"], table))
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=21)
    quick_argument(parser)
    parser.add_argument("--out", default=str(OUT / "semi_lagrangian"))
    args = parser.parse_args()
    if args.quick:
        args.repeats = 3
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    laws = ["nadler"] if args.quick else list(LAWS)
    results = {"machine": machine(), "date": stamp()}
    results["speed"] = speed(laws, args.repeats, started)
    results["accuracy"] = accuracy(SCENES[:1] if args.quick else SCENES, laws, started)
    results["convergence"] = convergence(laws, [4.0, 2.0] if args.quick else GRIDS,
                                         [1, 2] if args.quick else [1, 2, 4, 8], started)
    results["noise"] = noise(NOISE[:1] if args.quick else NOISE, started)
    (out / "results.json").write_text(json.dumps(results, indent=1, default=float))
    summary = summarise(results, args)
    (out / "summary.md").write_text(summary)
    print(summary)


if __name__ == "__main__":
    main()
