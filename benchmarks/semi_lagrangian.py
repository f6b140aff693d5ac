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
from orientflow.schemes import make_scheme

SCHEMES = {"semi_lagrangian": make_scheme("semi_lagrangian"),
           "crank_nicolson_linear/x4": make_scheme("crank_nicolson_linear", x_order=4)}
GRIDS = [4.0, 2.0, 1.0, 0.5]
NOISE = [0.005, 0.01, 0.02]


def _progress(message: str, started: float) -> None:
    print(f"[{time.perf_counter() - started:6.0f}s] {message}", file=sys.stderr, flush=True)


def _reference(sc, law_name, window):
    return reference_solution(sc, LAWS[law_name](), nodes=window, cache_dir=OUT / "reference")


def accuracy(scenes, laws, started, coarsening: float = 1.0) -> list[dict]:
    rows = []
    for grain, width in scenes:
        sc = scene(grain, width, coarsening)
        window = physical_window(sc)
        for law_name in laws:
            ref = _reference(sc, law_name, window)
            for label, name in SCHEMES.items():
                solution = of.solve(sc, LAWS[law_name](), name, on_failure="mask")
                error = solution_error(solution.A, solution.valid, ref, window)
                rows.append({"scene": f"{grain} {width:g} mm", "law": law_name,
                             "scheme": label, "mean_error": error.mean_frobenius,
                             "max_error": error.max_frobenius, "n_nodes": error.n_nodes,
                             "masked": solution.diagnostics.n_masked})
            _progress(f"accuracy {grain} {width:g} mm {law_name}", started)
    return rows


def speed(laws, repeats, started, coarsening: float = 1.0) -> list[dict]:
    sc = scene("rice", 10.0, coarsening)
    rows = []
    for law_name in laws:
        law = LAWS[law_name]()
        timings = interleaved({label: partial(of.solve, sc, law, name, on_failure="mask")
                               for label, name in SCHEMES.items()}, repeats)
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
            for label, name in SCHEMES.items():
                for exact in (False, True):
                    solution = of.solve(sc, law, name, exact_gradient=exact,
                                        on_failure="mask")
                    error = solution_error(solution.A, solution.valid, ref, window)
                    rows.append({"kind": "grid", "law": law_name, "scheme": label,
                                 "grid": grid, "exact_gradient": exact,
                                 "mean_error": error.mean_frobenius,
                                 "max_error": error.max_frobenius})
            _progress(f"grid x{grid:g} {law_name}", started)
        sc = scene("rice", 10.0, grids[-2] if len(grids) > 1 else grids[0])
        for label, name in SCHEMES.items():
            fine = of.solve(sc, law, name, substeps=64, on_failure="mask").A
            window = physical_window(sc)
            for k in substeps:
                A = of.solve(sc, law, name, substeps=k, on_failure="mask").A
                gap = np.linalg.norm(A - fine, axis=(-2, -1))[window]
                rows.append({"kind": "substeps", "law": law_name, "scheme": label,
                             "substeps": k, "mean_error": float(gap.mean()),
                             "max_error": float(gap.max())})
        _progress(f"substeps {law_name}", started)
    return rows


def noise(levels, started, coarsening: float = 1.0) -> list[dict]:
    rows = []
    clean = scene("rice", 10.0, coarsening)
    window = physical_window(clean)
    ref = _reference(clean, "nadler", window)
    for level in levels:
        sc = noisy(clean, additive=level)
        for (label, name), raw in itertools.product(SCHEMES.items(), (True, False)):
            # raw: plain differences of the noisy velocity, no below-noise stagnation; else
            # the defaults (gradient estimator "auto", stagnant below the noise level).
            extra = {"gradient": None, "stagnant_noise": 0.0} if raw else {}
            solution = of.solve(sc, of.Nadler(), name, on_failure="mask", **extra)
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


# One process's timing of the solves of one tree: the tree's orientflow first on the path.
_TIMING_PROGRAM = """
import json, sys, time
sys.path[:0] = [sys.argv[1], sys.argv[2]]
import orientflow as of
from orientflow.schemes import kernels
from _common import LAWS, scene
law, compiled, repeats = LAWS[sys.argv[3]](), sys.argv[4] == "1", int(sys.argv[5])
sc = scene("rice", 10.0)
times = []
with kernels.forced(compiled):
    of.solve(sc, law, "semi_lagrangian", on_failure="mask")  # warm-up (and kernel load)
    for _ in range(repeats):
        cpu, wall = time.process_time(), time.perf_counter()
        of.solve(sc, law, "semi_lagrangian", on_failure="mask")
        times.append((time.process_time() - cpu, time.perf_counter() - wall))
print(json.dumps({"file": of.__file__, "times": times}))
"""


def step_cost(baseline: str, laws, rounds: int, repeats: int, started) -> list[dict]:
    """``semi_lagrangian`` on rice 10 mm, this tree against ``baseline`` (a directory holding
    another version's ``orientflow`` package, e.g. from ``git archive``): ``rounds`` rounds,
    each one process per tree in turn (interleaved) timing ``repeats`` solves after a
    warm-up; medians of the CPU and wall time per solve over all rounds."""
    import subprocess

    here = Path(__file__).resolve().parent
    trees = {"this tree": str(here.parent), "baseline": str(Path(baseline).resolve())}
    rows = []
    for law_name in laws:
        for compiled in (False, True):
            times: dict[str, list] = {label: [] for label in trees}
            for _ in range(rounds):
                for label, tree in trees.items():
                    output = subprocess.run(
                        [sys.executable, "-c", _TIMING_PROGRAM, tree, str(here), law_name,
                         "1" if compiled else "0", str(repeats)],
                        capture_output=True, text=True, check=True).stdout
                    record = json.loads(output.splitlines()[-1])
                    if not record["file"].startswith(tree):
                        raise RuntimeError(f"{label}: imported {record['file']}, not {tree}")
                    times[label] += record["times"]
            cpu = {label: float(np.median([t[0] for t in value]))
                   for label, value in times.items()}
            wall = {label: float(np.median([t[1] for t in value]))
                    for label, value in times.items()}
            rows.append({"law": law_name, "path": "compiled" if compiled else "numpy",
                         "solves": len(times["this tree"]),
                         "cpu_ms": {k: 1e3 * v for k, v in cpu.items()},
                         "wall_ms": {k: 1e3 * v for k, v in wall.items()},
                         "cpu_ratio": cpu["this tree"] / cpu["baseline"],
                         "wall_ratio": wall["this tree"] / wall["baseline"]})
            _progress(f"step cost {law_name} {rows[-1]['path']}: CPU ratio "
                      f"{rows[-1]['cpu_ratio']:.2f}", started)
    return rows


def edges(levels: int, started) -> list[dict]:
    """Max error per column on a window with inflow side edges, under refinement.

    The window: 78 columns at 1 mm (77 mm of the 130 mm hopper, outlet 12 mm, B 2.2 mm; u
    points into it at both sides), 60 rows, refined ``levels - 1`` times by 2.  Two truths:
    the window's own reference (only the nodes whose streamline stays in the window, which
    the window's inlet determines), and the reference of the same hopper 60 columns wider,
    compared on the window's edge columns (nodes fed through the side edges, which depend on
    inlet data outside the window).  And self-convergence on every column: the max over
    rows of ``|A_r - A_2r|`` between successive refinements (the edge columns included: it
    converges where the scheme's own continuum limit with its edge closure exists, whatever
    flows in from outside).  Errors are taken at the coarse grid's nodes, every 4th row;
    semi_lagrangian and crank_nicolson_linear, exact velocity gradients."""
    nx, ny, spacing, margin = 78, 60, 1.0, 30
    geometry = {"width": 130.0, "outlet_width": 12.0, "B": 2.2, "window": None}
    law = of.Nadler()
    window = of.kinematic_hopper(nx=nx, ny=ny, spacing=spacing, **geometry)
    wide = of.kinematic_hopper(nx=nx + 2 * margin, ny=ny, spacing=spacing, **geometry)
    rows_ = np.zeros(window.shape, bool)
    rows_[::4] = True
    own = reference_solution(window, law, nodes=rows_, cache_dir=OUT / "reference")
    edge_columns = np.array([0, 1, 2, nx - 3, nx - 2, nx - 1])
    wide_nodes = np.zeros(wide.shape, bool)
    wide_nodes[::4, margin + edge_columns] = True
    full = reference_solution(wide, law, nodes=wide_nodes, cache_dir=OUT / "reference")
    full_A = full.A[:, margin + edge_columns]
    full_ok = full.computed[:, margin + edge_columns]
    out = []
    for scheme in ("semi_lagrangian", "crank_nicolson_linear"):
        previous = None
        for k in range(levels):
            r = 2**k
            sc = of.kinematic_hopper(nx=(nx - 1) * r + 1, ny=(ny - 1) * r + 1,
                                     spacing=spacing / r, **geometry)
            solution = of.solve(sc, law, scheme, exact_gradient=True, on_failure="mask")
            A, valid = solution.A[::r, ::r], solution.valid[::r, ::r]
            trusted = own.computed & valid
            error = np.where(trusted, np.linalg.norm(A - own.A, axis=(-2, -1)), 0.0)
            columns = own.computed[1:].any(axis=0)
            edge_error = np.where(full_ok & valid[:, edge_columns],
                                  np.linalg.norm(A[:, edge_columns] - full_A, axis=(-2, -1)),
                                  0.0)
            coarse = (A[::4], valid[::4])
            change = None
            if previous is not None:
                both = coarse[1] & previous[1]
                change = np.where(both, np.linalg.norm(coarse[0] - previous[0],
                                                       axis=(-2, -1)), 0.0).max(axis=0)
            previous = coarse
            out.append({"scheme": scheme, "refinement": r,
                        "own_column_max": error.max(axis=0)[columns].tolist(),
                        "own_columns": np.flatnonzero(columns).tolist(),
                        "full_edge_max": edge_error.max(axis=0).tolist(),
                        "self_change_max": None if change is None else change.tolist()})
            _progress(f"edges {scheme} x{r}", started)
    return out


def edges_summary(rows: list[dict]) -> str:
    lines = ["| scheme | refinement | window's truth: max error, column 1 / 2 / worst column "
             "| order (worst over columns) | hopper's truth: max error, edge column 0 / 1 "
             "| self-convergence: max change, column 0 / last / worst column | its order "
             "(column 0 / last / worst over columns) |",
             "|---|---|---|---|---|---|---|"]
    previous: dict[str, np.ndarray] = {}
    previous_change: dict[str, np.ndarray] = {}
    for row in rows:
        own = np.array(row["own_column_max"])
        order = ""
        if row["scheme"] in previous:
            order = f"{np.log2(previous[row['scheme']] / own).min():.2f}"
        previous[row["scheme"]] = own
        change_cell, change_order = "", ""
        if row.get("self_change_max") is not None:
            change = np.array(row["self_change_max"])
            change_cell = f"{change[0]:.2e} / {change[-1]:.2e} / {change.max():.2e}"
            if row["scheme"] in previous_change:
                with np.errstate(divide="ignore", invalid="ignore"):
                    rates = np.log2(previous_change[row["scheme"]] / change)
                rates = rates[np.isfinite(rates)]
                change_order = (f"{np.log2(previous_change[row['scheme']][0] / change[0]):.2f}"
                                f" / {np.log2(previous_change[row['scheme']][-1] / change[-1]):.2f}"
                                f" / {rates.min():.2f}")
            previous_change[row["scheme"]] = change
        lines.append(f"| {row['scheme']} | x{row['refinement']} | {own[0]:.2e} / {own[1]:.2e} "
                     f"/ {own.max():.2e} | {order} | {row['full_edge_max'][0]:.2e} / "
                     f"{row['full_edge_max'][1]:.2e} | {change_cell} | {change_order} |")
    return "\n".join(lines)


def splitting(grids, substeps, started) -> list[dict]:
    """Strang splitting (the scheme) against Lie splitting (advect, then one full reaction
    step with the new row's coefficients): mean and max error against the reference on the
    thesis window, rice and lentil 10 mm, Nadler, numpy path."""
    from orientflow.schemes import kernels
    from orientflow.schemes import semi_lagrangian as sl

    class Lie(sl.SemiLagrangian):
        name = "semi_lagrangian/lie"

        def step(self, problem, s_old, old, new, h, state):
            planar = isinstance(problem.space, sl.PlanarSpace)
            xi = sl.departure_points(old.data.u_v, new.data.u_v, new.data.midpoint,
                                     h / problem.dx, clamp=False)
            s = sl.interpolate_limited(np.ascontiguousarray(s_old.T), xi, planar)
            propagator = new.data.propagator  # exp(t K) over half the step: square it
            s = sl.react(s, np.einsum("ijn,jkn->ikn", propagator, propagator), planar, True)
            return sl.StepResult(np.ascontiguousarray(s.T)), None

    rows = []
    law = LAWS["nadler"]()
    for grain in ("rice", "lentil"):
        for grid in grids:
            sc = scene(grain, 10.0, grid)
            window = physical_window(sc)
            ref = _reference(sc, "nadler", window)
            for scheme in (sl.SemiLagrangian(), Lie()):
                for k in substeps:
                    with kernels.forced(False):
                        solution = of.solve(sc, law, scheme, substeps=k, on_failure="mask")
                    error = solution_error(solution.A, solution.valid, ref, window)
                    rows.append({"scene": f"{grain} 10 mm", "grid": grid,
                                 "scheme": scheme.name, "substeps": k,
                                 "mean_error": error.mean_frobenius,
                                 "max_error": error.max_frobenius})
            _progress(f"splitting {grain} x{grid:g}", started)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=21)
    quick_argument(parser)
    parser.add_argument("--out", default=str(OUT / "semi_lagrangian"))
    parser.add_argument("--baseline", default=None,
                        help="only time this tree's step against the orientflow package in "
                             "this directory (e.g. `git archive <commit> orientflow | tar -x "
                             "-C DIR`), interleaved processes")
    parser.add_argument("--rounds", type=int, default=7,
                        help="with --baseline: interleaved rounds of processes")
    parser.add_argument("--splitting", action="store_true",
                        help="only Strang against Lie splitting of the step")
    parser.add_argument("--edges", action="store_true",
                        help="only the inflow-edge convergence study")
    args = parser.parse_args()
    if args.quick:
        args.repeats = 3
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.splitting:
        rows = splitting([4.0] if args.quick else [1.0, 0.5], [1] if args.quick else [1, 2, 4],
                         time.perf_counter())
        (out / "splitting.json").write_text(json.dumps(rows, indent=1))
        print(markdown_table(["scene", "grid", "scheme", "substeps", "mean err", "max err"],
                             [[r["scene"], f"x{r['grid']:g}", r["scheme"], r["substeps"],
                               f"{r['mean_error']:.2e}", f"{r['max_error']:.2e}"]
                              for r in rows]))
        return
    if args.edges:
        rows = edges(2 if args.quick else 4, time.perf_counter())
        (out / "edges.json").write_text(json.dumps(rows, indent=1))
        print(edges_summary(rows))
        return
    if args.baseline:
        started = time.perf_counter()
        laws = ["nadler"] if args.quick else list(LAWS)
        rows = step_cost(args.baseline, laws, 2 if args.quick else args.rounds,
                         args.repeats, started)
        (out / "step_cost.json").write_text(json.dumps({"machine": machine(), "date": stamp(),
                                                        "rows": rows}, indent=1))
        print(markdown_table(
            ["law", "path", "solves per tree", "CPU ms (this / baseline)",
             "wall ms (this / baseline)", "CPU ratio", "wall ratio"],
            [[r["law"], r["path"], r["solves"],
              f"{r['cpu_ms']['this tree']:.1f} / {r['cpu_ms']['baseline']:.1f}",
              f"{r['wall_ms']['this tree']:.1f} / {r['wall_ms']['baseline']:.1f}",
              f"{r['cpu_ratio']:.2f}", f"{r['wall_ratio']:.2f}"] for r in rows]))
        return
    started = time.perf_counter()
    laws = ["nadler"] if args.quick else list(LAWS)
    results = {"machine": machine(), "date": stamp()}
    # --quick: the x2 grid, whose reference the convergence ladder needs too (one build).
    grid = 2.0 if args.quick else 1.0
    results["speed"] = speed(laws, args.repeats, started, grid)
    results["accuracy"] = accuracy(SCENES[:1] if args.quick else SCENES, laws, started, grid)
    results["convergence"] = convergence(laws, [4.0, 2.0] if args.quick else GRIDS,
                                         [1, 2] if args.quick else [1, 2, 4, 8], started)
    results["noise"] = noise(NOISE[:1] if args.quick else NOISE, started, grid)
    (out / "results.json").write_text(json.dumps(results, indent=1, default=float))
    summary = summarise(results, args)
    (out / "summary.md").write_text(summary)
    print(summary)


if __name__ == "__main__":
    main()
