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
from orientflow.schemes.characteristics import departure_points, midpoint_guess

SCHEMES = {"semi_lagrangian": make_scheme("semi_lagrangian"),
           "crank_nicolson_linear/x4": make_scheme("crank_nicolson_linear", x_order=4)}
GRIDS = [4.0, 2.0, 1.0, 0.5]
SCHEMES_EDGES = ("semi_lagrangian", "crank_nicolson_linear")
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
sc = scene("rice", 10.0, float(sys.argv[6]))
times = []
with kernels.forced(compiled):
    of.solve(sc, law, "semi_lagrangian", on_failure="mask")  # warm-up (and kernel load)
    for _ in range(repeats):
        cpu, wall = time.process_time(), time.perf_counter()
        of.solve(sc, law, "semi_lagrangian", on_failure="mask")
        times.append((time.process_time() - cpu, time.perf_counter() - wall))
print(json.dumps({"file": of.__file__, "times": times}))
"""


def step_cost(baseline: str, laws, rounds: int, repeats: int, started, coarsening: float = 1.0
              ) -> list[dict]:
    """``semi_lagrangian`` on rice 10 mm (the thesis grid coarsened by ``coarsening``; 0.25
    refines it 4 times, where the step's cost outweighs the solve's set-up), this tree
    against ``baseline`` (a directory holding another version's ``orientflow`` package,
    e.g. from ``git archive``): ``rounds`` rounds, each one process per tree in turn
    (interleaved) timing ``repeats`` solves after a warm-up; medians of the CPU and wall
    time per solve over all rounds."""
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
                         "1" if compiled else "0", str(repeats), str(coarsening)],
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


def stagnant_fed(scene, stagnant: np.ndarray) -> np.ndarray:
    """``(ny, nx)``: the stagnant nodes and every node whose value the march takes, in
    part, from one: marked downstream along the scheme's own feet (midpoint rule, ``u/v``
    0 at stagnant nodes, as the march has it), a node being marked when either node of the
    row interval holding its foot is (the linear bracket; beyond an end of the row, the two
    end nodes, which the extrapolation reads).  A stagnant node holds the value above it
    instead of solving the model, so what flows out of a stagnant zone is the march's rule,
    not the model's solution."""
    courant = scene.dy / scene.dx
    u_v = np.where(stagnant, 0.0, scene.u / np.where(stagnant, 1.0, scene.v))
    fed = stagnant.copy()
    nx = scene.shape[1]
    for i in range(1, scene.shape[0]):
        foot = departure_points(u_v[i - 1], u_v[i], midpoint_guess(u_v[i], courant), courant)
        left = np.minimum(foot.astype(np.intp), nx - 2)
        fed[i] |= fed[i - 1, left] | fed[i - 1, left + 1]
    return fed


def corner_characteristic(scene) -> np.ndarray:
    """``(ny,)``: the column (fractional index) of the characteristic through the left
    corner where the inlet row meets the side edge, traced down the rows by the midpoint
    rule on ``u/v`` interpolated linearly along each row."""
    u_v = scene.u / scene.v
    columns = np.arange(scene.shape[1])
    courant = scene.dy / scene.dx
    position = np.zeros(scene.shape[0])
    for i in range(1, scene.shape[0]):
        slope = np.interp(position[i - 1], columns, u_v[i - 1])
        middle = position[i - 1] + 0.5 * courant * slope
        position[i] = position[i - 1] + 0.5 * courant * (
            np.interp(middle, columns, u_v[i - 1]) + np.interp(middle, columns, u_v[i]))
    return position


def _column_changes(previous, current, band: np.ndarray) -> dict:
    """Per-column max and mean of ``|A_r - A_2r|_F`` over the coarse nodes valid on both
    grids, over all of them and over those fed by no stagnant node on either grid;
    ``previous``, ``current`` are ``(A, valid, fed)`` on the coarse grid; and the max over
    the rows above every stagnant-fed node (where the slow flow beside the outlet does not
    dominate) inside and outside ``band`` (the corner characteristics' neighbourhood)."""
    change = np.linalg.norm(current[0] - previous[0], axis=(-2, -1))
    both = current[1] & previous[1]
    clean = both & ~current[2] & ~previous[2]
    counted = np.maximum(clean.sum(axis=0), 1)
    upper = clean & ~(current[2] | previous[2]).any(axis=1)[:, None]
    return {"band_change_max": float(np.where(upper & band, change, 0.0).max()),
            "off_band_change_max": float(np.where(upper & ~band, change, 0.0).max()),
            "self_change_max": np.where(both, change, 0.0).max(axis=0).tolist(),
            "self_change_row": np.where(both, change, 0.0).argmax(axis=0).tolist(),
            "clean_change_max": np.where(clean, change, 0.0).max(axis=0).tolist(),
            "clean_change_row": np.where(clean, change, 0.0).argmax(axis=0).tolist(),
            "clean_change_mean": (np.where(clean, change, 0.0).sum(axis=0)
                                  / counted).tolist(),
            "clean_nodes": clean.sum(axis=0).tolist()}


def edges(levels: int, started, v_min: float | None = None) -> list[dict]:
    """Max error per column on a window with inflow side edges, under refinement.

    The window: 78 columns at 1 mm (77 mm of the 130 mm hopper, outlet 12 mm, B 2.2 mm; u
    points into it at both sides), 60 rows, refined ``levels - 1`` times by 2.  Two truths:
    the window's own reference (only the nodes whose streamline stays in the window, which
    the window's inlet determines), and the reference of the same hopper 60 columns wider,
    compared on the window's edge columns (nodes fed through the side edges, which depend on
    inlet data outside the window); both at every 4th row of the coarse grid.  And
    self-convergence on every column, at every node of the coarse grid: the max and the
    mean over rows of ``|A_r - A_2r|`` between successive refinements (the edge columns
    included: it converges where the scheme's own continuum limit with its edge closure
    exists, whatever flows in from outside), over all valid nodes of each pair of grids, over
    the nodes valid on every grid (the valid set narrows under refinement towards the dead
    zones' characteristics, so only these compare like with like) and over the nodes that
    no stagnant node feeds (:func:`stagnant_fed`).  semi_lagrangian and
    crank_nicolson_linear, exact velocity gradients; ``v_min`` (None: the default) sets
    the stagnation threshold."""
    nx, ny, spacing, margin = 78, 60, 1.0, 30
    geometry = {"width": 130.0, "outlet_width": 12.0, "B": 2.2, "window": None}
    options = {} if v_min is None else {"v_min": v_min}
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
    full_A = full.A[::4, margin + edge_columns]
    full_ok = full.computed[::4, margin + edge_columns]
    own_A, own_ok = own.A[::4], own.computed[::4]
    columns = own_ok[1:].any(axis=0)
    # Coarse nodes within 2 columns of a corner's characteristic (both corners: the window
    # is symmetric), where a kink from the corner would show, and more than 3 columns from
    # the side edges (whose closure error is first order anyway).
    corner = corner_characteristic(window)
    offset = np.arange(nx)[None, :]
    band = (((np.abs(offset - corner[:, None]) <= 2.0)
             | (np.abs(offset - (nx - 1 - corner[:, None])) <= 2.0))
            & (offset > 3) & (offset < nx - 4))
    out = []
    for scheme in SCHEMES_EDGES:
        previous = None
        grids: list[tuple[np.ndarray, np.ndarray]] = []  # coarse-grid (A, valid) per level
        for k in range(levels):
            r = 2**k
            sc = of.kinematic_hopper(nx=(nx - 1) * r + 1, ny=(ny - 1) * r + 1,
                                     spacing=spacing / r, **geometry)
            solution = of.solve(sc, law, scheme, exact_gradient=True, on_failure="mask",
                                **options)
            fed = stagnant_fed(sc, solution.stagnant)
            current = (solution.A[::r, ::r], solution.valid[::r, ::r], fed[::r, ::r])
            A, valid = current[0][::4], current[1][::4]
            error = np.where(own_ok & valid, np.linalg.norm(A - own_A, axis=(-2, -1)), 0.0)
            edge_error = np.where(full_ok & valid[:, edge_columns],
                                  np.linalg.norm(A[:, edge_columns] - full_A, axis=(-2, -1)),
                                  0.0)
            row = {"scheme": scheme, "refinement": r, "v_min": v_min,
                   "own_column_max": error.max(axis=0)[columns].tolist(),
                   "own_columns": np.flatnonzero(columns).tolist(),
                   "full_edge_max": edge_error.max(axis=0).tolist(),
                   "stagnant_fed": int(current[2].sum()),
                   "stagnant": int(solution.stagnant[::r, ::r].sum()),
                   "dependent_nodes": solution.diagnostics.dependent_nodes,
                   "first_fed_row": int(np.flatnonzero(current[2].any(axis=1))[0])
                   if current[2].any() else None}
            row.update(_column_changes(previous, current, band) if previous is not None else
                       {"self_change_max": None})
            previous = current
            grids.append(current[:2])
            out.append(row)
            _progress(f"edges {scheme} x{r}", started)
        # The same nodes on every grid: those valid on all of them (the valid set shrinks
        # under refinement towards the dead zones' characteristics; a node valid on one
        # pair of grids only would compare different node sets from pair to pair).
        common = np.logical_and.reduce([valid for _, valid in grids])
        for row, coarse, fine in zip(out[-levels + 1:], grids[:-1], grids[1:], strict=True):
            change = np.where(common, np.linalg.norm(fine[0] - coarse[0], axis=(-2, -1)),
                              0.0)
            row["common_change_max"] = change.max(axis=0).tolist()
            row["common_nodes"] = int(common.sum())
    return out


def _orders(before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """log2 of successive changes per column, NaN where a change is 0."""
    with np.errstate(divide="ignore", invalid="ignore"):
        rates = np.log2(before / after)
    return np.where(np.isfinite(rates), rates, np.nan)


def edges_summary(rows: list[dict]) -> str:
    lines = ["Against the references (every 4th coarse row):", "",
             "| scheme | refinement | window's truth: max error, column 1 / 2 / worst column "
             "| order (worst over columns) | hopper's truth: max error, edge column 0 / 1 |",
             "|---|---|---|---|---|"]
    previous: dict[str, np.ndarray] = {}
    for row in rows:
        own = np.array(row["own_column_max"])
        order = ""
        if row["scheme"] in previous:
            order = f"{np.log2(previous[row['scheme']] / own).min():.2f}"
        previous[row["scheme"]] = own
        lines.append(f"| {row['scheme']} | x{row['refinement']} | {own[0]:.2e} / {own[1]:.2e} "
                     f"/ {own.max():.2e} | {order} | {row['full_edge_max'][0]:.2e} / "
                     f"{row['full_edge_max'][1]:.2e} |")
    lines += ["", "Self-convergence, every coarse node: max over rows of |A_r - A_2r| per "
              "column (column 0 / last / worst column) and its order (column 0 / last / "
              "worst over columns); all valid nodes, the nodes valid on every grid, and the "
              "nodes no stagnant node feeds (max and mean per column):", "",
              "| scheme | refinement | all: max change | its order | valid on every grid: max "
              "change | its order | not stagnant-fed: max "
              "change | its order | mean change, worst column | its order (worst) | "
              "flowing stagnant-fed nodes (first row) | dependent nodes (fine grid) | above "
              "that row: max change within 2 columns of a corner's characteristic (4 or more "
              "from an edge) / elsewhere | its order |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    before: dict[tuple[str, str], np.ndarray] = {}
    for row in rows:
        if row.get("self_change_max") is None:
            continue
        cells = []
        for key in ("self_change_max", "common_change_max", "clean_change_max",
                    "clean_change_mean"):
            change = np.array(row[key])
            worst = f"{change.max():.2e}"
            cells.append(worst if key == "clean_change_mean" else
                         f"{change[0]:.2e} / {change[-1]:.2e} / {worst}")
            if (row["scheme"], key) in before:
                rates = _orders(before[row["scheme"], key], change)
                cells.append(f"{np.nanmin(rates):.2f}" if key == "clean_change_mean" else
                             f"{rates[0]:.2f} / {rates[-1]:.2f} / {np.nanmin(rates):.2f}")
            else:
                cells.append("")
            before[row["scheme"], key] = change
        band = np.array([row["band_change_max"], row["off_band_change_max"]])
        band_order = ""
        if (row["scheme"], "band") in before:
            band_order = " / ".join(f"{o:.2f}" for o in _orders(before[row["scheme"], "band"],
                                                                   band))
        before[row["scheme"], "band"] = band
        lines.append(f"| {row['scheme']} | x{row['refinement'] // 2}:x{row['refinement']} | "
                     + " | ".join(cells) + f" | {row['stagnant_fed'] - row['stagnant']} "
                     f"({row['first_fed_row']}) | {row['dependent_nodes']} | {band[0]:.2e} / "
                     f"{band[1]:.2e} | "
                     f"{band_order} |")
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
    parser.add_argument("--coarsening", type=float, default=1.0,
                        help="with --baseline: the thesis grid coarsened by this (0.25: "
                             "refined 4 times)")
    parser.add_argument("--splitting", action="store_true",
                        help="only Strang against Lie splitting of the step")
    parser.add_argument("--edges", action="store_true",
                        help="only the inflow-edge convergence study")
    parser.add_argument("--levels", type=int, default=4,
                        help="with --edges: grids (the first one and its refinements by 2)")
    parser.add_argument("--v-min", type=float, default=None,
                        help="with --edges: the stagnation threshold's v_min (default: "
                             "the solver's)")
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
        rows = edges(2 if args.quick else args.levels, time.perf_counter(), args.v_min)
        (out / "edges.json").write_text(json.dumps(rows, indent=1))
        print(edges_summary(rows))
        return
    if args.baseline:
        started = time.perf_counter()
        laws = ["nadler"] if args.quick else list(LAWS)
        rows = step_cost(args.baseline, laws, 2 if args.quick else args.rounds,
                         args.repeats, started, args.coarsening)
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
