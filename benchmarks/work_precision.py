"""Work-precision benchmark of every marching scheme against the streamline reference (issue 6).

For each analytic scene (rice and lentil, 10 and 15 mm outlets), law (Nadler, linear-zeta),
scheme of ``orientflow.SCHEMES`` (plus ``crank_nicolson_linear`` with the fourth-order x
stencil), grid (the thesis grid coarsened x4, x2, x1 and refined x0.5) and substeps (1, 2, 4):
the median solve CPU time over repeats and the error against
:func:`orientflow.reference.reference_solution` over the flowing nodes of the (physical)
thesis analysis window.  ``implicit_fsolve`` runs on the coarse rungs and, once, on the
thesis grid (it is the thesis baseline the speed-up is measured against).

Usage (single-core timings, as in docs/benchmarks.md):

    taskset -c 0 .venv/bin/python benchmarks/work_precision.py [--quick] [--repeats 5]

Within each (scene, law, grid) every scheme variant and substep count is timed round-robin
(``_common.interleaved``: one call of each per round, so machine noise hits all alike);
times are CPU-time (``process_time``) medians, with the wall-time median and fastest repeat
beside them.  ``implicit_fsolve`` gets ``--fsolve-repeats`` rounds.  The app's default scheme
(read from ``conf/``) is always among the variants and in the targets.  ``--quick`` is a smoke
run (one scene, the x4 grid, substeps 1; the numbers mean nothing).

Writes ``benchmarks/out/work_precision/{results.json, results.csv, summary.md,
work_precision.png}`` and prints the markdown summary.  References are cached under
``benchmarks/out/reference``.
"""

from __future__ import annotations

import argparse
import csv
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
    default_scheme,
    interleaved,
    machine,
    markdown_table,
    physical_window,
    scene,
    stamp,
)

import orientflow as of
from orientflow.reference import reference_solution, solution_error

GRIDS = [4.0, 2.0, 1.0, 0.5]
SUBSTEPS = [1, 2, 4]
FSOLVE_GRIDS = [4.0, 2.0]  # plus one thesis-grid run with substeps=1


def default_variant() -> tuple[str, str, dict]:
    """``(label, scheme name, options)`` of the app's default scheme, as ``conf/`` sets it."""
    label, options = default_scheme()
    options = dict(options)
    return label, options.pop("scheme"), options


def variants() -> list[tuple[str, str, dict]]:
    """``(label, scheme name, options)`` of every line of the figure, the default included."""
    out = [(name, name, {}) for name in of.SCHEMES]
    if "crank_nicolson_linear" in of.SCHEMES:
        out.append(("crank_nicolson_linear/x4", "crank_nicolson_linear", {"x_order": 4}))
    label, name, options = default_variant()
    if not any((n, o) == (name, options) for _, n, o in out):
        out.append((label, name, options))
    return out


def default_label() -> str:
    """The label :func:`variants` gives the app's default scheme."""
    _, name, options = default_variant()
    return next(label for label, n, o in variants() if (n, o) == (name, options))


# Compared with the targets: the thesis's backward Euler, and the app's default scheme.
DEFAULTS = [("implicit", 1), (default_label(), 1)]


def runs(quick: bool, grids: list[float] | None = None, substeps: list[int] | None = None,
         schemes: list[str] | None = None) -> list[tuple]:
    grids = grids or ([4.0] if quick else GRIDS)
    substeps = substeps or ([1] if quick else SUBSTEPS)
    scenes = SCENES[:1] if quick else SCENES
    plan = []
    for grain, width in scenes:
        for law in LAWS:
            for grid in grids:
                for label, name, options in variants():
                    if schemes and label not in schemes:
                        continue
                    for sub in substeps:
                        if name == "implicit_fsolve" and not (
                                grid in FSOLVE_GRIDS or (grid == 1.0 and sub == 1)):
                            continue
                        plan.append((grain, width, law, grid, label, name, options, sub))
    return plan


def pareto(points: list[tuple[float, float, str]]) -> list[str]:
    """Labels of the points not dominated in (time, error), fastest first."""
    front, best = [], np.inf
    for _, e, label in sorted(points):
        if e < best:
            front.append(label)
            best = e
    return front


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true",
                        help="smoke run: rice 10 mm, x4 grid, substeps 1")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--fsolve-repeats", type=int, default=3)
    parser.add_argument("--out", default=str(OUT / "work_precision"))
    parser.add_argument("--grids", type=float, nargs="+",
                        help=f"coarsening factors of the thesis grid (default {GRIDS})")
    parser.add_argument("--substeps", type=int, nargs="+",
                        help=f"substeps per row (default {SUBSTEPS})")
    parser.add_argument("--schemes", nargs="+",
                        help="only these scheme labels (default: every variant)")
    parser.add_argument("--from-results", action="store_true",
                        help="redraw the figure and summary from OUT/results.json")
    args = parser.parse_args()
    if args.quick:  # one timed solve per variant (after the warm-up call)
        args.repeats, args.fsolve_repeats = 1, 1
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.from_results:
        results = json.loads((out / "results.json").read_text())
        meta = json.loads((out / "meta.json").read_text())
        figure(results, out / "work_precision.png")
        summary = summarise(results, args, meta)
        (out / "summary.md").write_text(summary)
        print(summary)
        return

    plan = runs(args.quick, args.grids, args.substeps, args.schemes)
    groups: dict[tuple, list[tuple]] = {}
    for entry in plan:
        groups.setdefault(entry[:4], []).append(entry)
    references, results = {}, []
    started, done_runs = time.perf_counter(), 0
    for (grain, width, law_name, grid), entries in groups.items():
        sc = scene(grain, width, grid)
        law = LAWS[law_name]()
        window = physical_window(sc)
        if (grain, width, grid, law_name) not in references:
            references[grain, width, grid, law_name] = reference_solution(
                sc, law, nodes=window, cache_dir=OUT / "reference", progress=True)
        ref = references[grain, width, grid, law_name]
        functions, rows = {}, {}
        for _, _, _, _, label, name, options, sub in entries:
            row = {"scene": f"{grain} {width:g} mm", "law": law_name, "grid": grid,
                   "nx": sc.shape[1], "ny": sc.shape[0], "scheme": label, "substeps": sub}
            rows[label, sub] = row
            run = partial(of.solve, sc, law, of.schemes.make_scheme(name, **options),
                          substeps=sub, on_failure="raise")
            try:  # the warm-up call; a scheme that stops is reported, not timed
                run()
            except of.SolverError as error:
                row.update(status="failed", message=str(error))
                continue
            functions[label, sub] = run
        repeats = {key: args.fsolve_repeats if rows[key]["scheme"] == "implicit_fsolve"
                   else args.repeats for key in functions}
        timings = interleaved(functions, repeats, warm_up=False) if functions else {}
        for key, row in rows.items():
            if key in timings:
                timing = timings[key]
                solution = timing.result
                error = solution_error(solution.A, solution.valid, ref, window)
                d = solution.diagnostics
                row.update(status="ok", seconds=timing.cpu_median,
                           wall_seconds=timing.wall_median, min_seconds=timing.wall_min,
                           repeats=timing.repeats, mean_error=error.mean_frobenius,
                           max_error=error.max_frobenius, mean_theta=error.mean_theta,
                           max_theta=error.max_theta, mean_zeta=error.mean_zeta,
                           max_zeta=error.max_zeta, n_nodes=error.n_nodes,
                           newton_iterations=d.newton_iterations, max_courant=d.max_courant,
                           min_eigenvalue=d.realisability.min_eigenvalue)
            results.append(row)
            done_runs += 1
            done = (f"{row['seconds'] * 1e3:8.1f} ms  err {row['mean_error']:.2e}"
                    if row["status"] == "ok" else "FAILED")
            print(f"[{done_runs:4d}/{len(plan)} {time.perf_counter() - started:6.0f}s] "
                  f"{row['scene']:14s} {law_name:11s} x{grid:<4g} {row['scheme']:26s} "
                  f"sub {row['substeps']}: {done}", file=sys.stderr, flush=True)

    meta = {"machine": machine(), "date": stamp()}
    (out / "results.json").write_text(json.dumps(results, indent=1))
    (out / "meta.json").write_text(json.dumps(meta))
    fields = sorted({k for r in results for k in r}, key=lambda f: list(results[0]).index(f)
                    if f in results[0] else 99)
    with open(out / "results.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=fields)
        writer.writeheader()
        writer.writerows(results)
    figure(results, out / "work_precision.png")
    summary = summarise(results, args, meta)
    (out / "summary.md").write_text(summary)
    print(summary)


def figure(results: list[dict], path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = sorted({(r["law"], r["scene"]) for r in results})
    laws = sorted({p[0] for p in panels})
    scenes_ = sorted({p[1] for p in panels})
    fig, axes = plt.subplots(len(laws), len(scenes_), figsize=(4.2 * len(scenes_),
                             3.8 * len(laws)), squeeze=False, sharex=True, sharey=True)
    labels = [v[0] for v in variants()]
    from orientflow.figures import LINE_COLOURS

    # Colour-blind-safe colours; past seven schemes the line style tells them apart.
    colours, styles = LINE_COLOURS, ("-", "--", ":")
    for a, law in enumerate(laws):
        for b, scene_name in enumerate(scenes_):
            ax = axes[a][b]
            for c, label in enumerate(labels):
                points = sorted((r["seconds"], r["mean_error"], r["grid"]) for r in results
                                if r["law"] == law and r["scene"] == scene_name
                                and r["scheme"] == label and r["status"] == "ok")
                if not points:
                    continue
                t, e, g = zip(*points, strict=True)
                # The line is the scheme's lower envelope: the least error it reached in at
                # most that time over all grids and substeps; dots are the single runs.
                envelope = np.minimum.accumulate(e)
                ax.step(t, envelope, where="post", color=colours[c % len(colours)], lw=1.4,
                        ls=styles[c // len(colours) % len(styles)], label=label)
                ax.scatter(t, e, s=[6 + 8 * (4 - min(gg, 4)) for gg in g],
                           color=colours[c % len(colours)], alpha=0.35, lw=0)
            ax.axhline(1e-3, color="grey", ls=":", lw=0.8)
            ax.axvline(0.1, color="grey", ls=":", lw=0.8)
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_title(f"{scene_name}, {law}", fontsize=9)
            if a == len(laws) - 1:
                ax.set_xlabel("median solve CPU time, s (one core)")
            if b == 0:
                ax.set_ylabel("mean |A - A_ref|_F, window")
    # One legend for all panels, right of them, so it covers no data.
    handles, names = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, names, fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 0.93),
               title="scheme", title_fontsize=7)
    fig.suptitle("Work-precision on the analytic scenes: lines = each scheme's best error "
                 "within a time budget over grids x4 .. x0.5 and substeps 1, 2, 4; dots = runs "
                 "(larger = finer grid)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def summarise(results: list[dict], args, meta: dict) -> str:
    ok = [r for r in results if r["status"] == "ok"]
    thesis = [r for r in ok if r["grid"] == 1.0]
    options = "".join([" --quick" if args.quick else "", f" --repeats {args.repeats}",
                       f" --fsolve-repeats {args.fsolve_repeats}",
                       f" --grids {' '.join(f'{g:g}' for g in args.grids)}" if args.grids else "",
                       f" --substeps {' '.join(map(str, args.substeps))}" if args.substeps
                       else "",
                       f" --schemes {' '.join(args.schemes)}" if args.schemes else "",
                       f" --out {args.out}" if args.out != str(OUT / "work_precision")
                       else ""])
    lines = [f"Command: `taskset -c 0 .venv/bin/python benchmarks/work_precision.py{options}`  ",
             f"Machine: {meta['machine']}  ", f"Date: {meta['date']}", ""]
    lines.append("Thesis grid (78 x 119): median solve CPU time / mean |A - A_ref|_F over "
                 "the flowing nodes of the analysis window:")
    lines.append("")
    columns = [(law, name) for law in LAWS for name in
               dict.fromkeys(f"{g} {w:g} mm" for g, w in SCENES)]
    pivot = []
    for label in dict.fromkeys(r["scheme"] for r in thesis):
        for sub in sorted({r["substeps"] for r in thesis}):
            cells = []
            for law, name in columns:
                match = [r for r in results if r["grid"] == 1.0 and r["scheme"] == label
                         and r["substeps"] == sub and r["law"] == law and r["scene"] == name]
                cells.append("" if not match else "stops" if match[0]["status"] != "ok" else
                             f"{match[0]['seconds'] * 1e3:.0f} ms / "
                             f"{match[0]['mean_error']:.1e}")
            if any(cells):
                pivot.append([f"{label}@{sub}", *cells])
    lines.append(markdown_table(["scheme@substeps", *(f"{law}, {name}" for law, name in columns)],
                                pivot))
    lines += ["", "The same runs in full (ms, errors in A, theta in radians, zeta):", ""]
    header = ["law", "scene", "scheme", "substeps", "CPU median ms", "wall median ms",
              "wall min ms", "repeats", "mean err",
              "max err", "mean theta err (rad)", "mean zeta err"]
    table = [[r["law"], r["scene"], r["scheme"], r["substeps"], f"{r['seconds'] * 1e3:.1f}",
              f"{r.get('wall_seconds', np.nan) * 1e3:.1f}",
              f"{r.get('min_seconds', np.nan) * 1e3:.1f}", r.get("repeats", ""),
              f"{r['mean_error']:.2e}", f"{r['max_error']:.2e}", f"{r['mean_theta']:.2e}",
              f"{r['mean_zeta']:.2e}"] for r in thesis]
    lines.append(markdown_table(header, table))
    failed = [r for r in results if r["status"] != "ok"]
    if failed:
        lines += ["", f"{len(failed)} runs stopped with SolverError (on_failure='raise'):", ""]
        lines += [f"- {r['scene']}, {r['law']}, x{r['grid']:g}, {r['scheme']}, substeps "
                  f"{r['substeps']}: {r['message'][:160]}" for r in failed]
    lines += ["", "Pareto front at the thesis grid (fastest first; `scheme@substeps`):", ""]
    for law in sorted({r["law"] for r in thesis}):
        for scene_name in sorted({r["scene"] for r in thesis}):
            points = [(r["seconds"], r["mean_error"], f"{r['scheme']}@{r['substeps']}")
                      for r in thesis if r["law"] == law and r["scene"] == scene_name]
            lines.append(f"- {law}, {scene_name}: " + ", ".join(pareto(points)))
    lines += ["", "Targets (thesis grid, planar):", ""]
    for law in sorted({r["law"] for r in thesis}):
        rows = [r for r in thesis if r["law"] == law]
        fsolve = [r["seconds"] for r in rows if r["scheme"] == "implicit_fsolve"]
        budget = 0.030 if law == "nadler" else 0.060
        for scheme_label, substeps in DEFAULTS:
            default = [r["seconds"] for r in rows
                       if (r["scheme"], r["substeps"]) == (scheme_label, substeps)]
            if not default:
                continue
            fastest = [r.get("min_seconds", np.nan) for r in rows
                       if (r["scheme"], r["substeps"]) == (scheme_label, substeps)]
            lines.append(f"- {law}: {scheme_label}@{substeps} median over scenes "
                         f"{np.median(default) * 1e3:.1f} ms (worst scene "
                         f"{max(default) * 1e3:.1f} ms; fastest repeat "
                         f"{np.min(fastest) * 1e3:.1f} ms; target {budget * 1e3:.0f} ms)")
            if fsolve:
                lines.append(f"  - implicit_fsolve {np.median(fsolve):.2f} s = "
                             f"{np.median(fsolve) / np.median(default):.0f}x "
                             f"{scheme_label}@{substeps} (target >= 100x)")
        accurate = sorted((r["seconds"], r["mean_error"], r["scheme"], r["substeps"], r["scene"])
                          for r in rows if r["mean_error"] <= 1e-3)
        per_scene = {}
        for t, e, s, n, sc in accurate:
            per_scene.setdefault(sc, (t, e, s, n))
        for sc in sorted({r["scene"] for r in rows}):
            if sc in per_scene:
                t, e, s, n = per_scene[sc]
                lines.append(f"- {law}, {sc}: fastest run with mean error <= 1e-3: {s}@{n}, "
                             f"{t * 1e3:.1f} ms, {e:.2e}")
            else:
                best = min((r["mean_error"], r["seconds"], r["scheme"], r["substeps"])
                           for r in rows if r["scene"] == sc)
                lines.append(f"- {law}, {sc}: no run reaches 1e-3; best {best[2]}@{best[3]} "
                             f"{best[0]:.2e} in {best[1] * 1e3:.1f} ms")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
