"""``orientflow-compare PATH...``: one table of every run under the paths, printed as text,
Markdown or CSV, with optional figures (:mod:`orientflow.figures.runs`), an HTML report
(:mod:`orientflow.report`) and the model comparison of fits (``--models``).

The table itself (which runs there are, their rows, columns and formatting) is the run-table
model in :mod:`orientflow.runs`; the names below it are re-exported here for code written
against ``orientflow.compare`` (``load_runs``, ``collect``, ``COLUMNS``, ...).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from orientflow.artifacts.read import read_summary_isolated
from orientflow.artifacts.record import RESULT_NAME
from orientflow.errors import ArtifactError
from orientflow.fitting.uncertainty.models import MODEL_NOTE, model_rows, models_markdown
from orientflow.lifetime import command
from orientflow.runs.columns import (
    CHOICE_COLUMNS,
    COLUMNS,
    HEADERS,
    NUMERIC,
    STATUSES,
    cell_text,
    columns_of,
    filter_rows,
    is_numeric,
    resolve_column,
    sort_rows,
)
from orientflow.runs.dimensions import describe, dimensions, shared_context, varying_dimensions
from orientflow.runs.read import (
    SCENE_VALUES,
    add_swept_columns,
    collect,
    find_runs,
    load_runs,
    rows_of_run,
    swept_keys,
)
from orientflow.runs.tables import display_runs, short_run, to_csv, to_markdown, to_text

__all__ = ["CHOICE_COLUMNS", "COLUMNS", "HEADERS", "NUMERIC", "SCENE_VALUES", "STATUSES",
           "add_swept_columns", "build_parser", "cell_text", "collect", "columns_of",
           "describe", "dimensions", "display_runs", "filter_rows", "find_runs", "is_numeric",
           "load_runs", "main", "model_comparison", "resolve_column", "rows_of_run",
           "shared_context", "short_run", "sort_rows", "swept_keys", "to_csv", "to_markdown",
           "to_text", "varying_dimensions"]


def _plot_spec(text: str) -> tuple[str, str, str | None]:
    metric, sep, rest = text.partition(":")
    key, _, path = rest.partition(":")
    if not sep or not metric or not key:
        raise ValueError(f"--plot {text!r} must be METRIC:KEY[:FILE.png], e.g. e_a:law.lam_a")
    return metric, key, path or None


def model_comparison(paths: Sequence[str | Path]) -> list[dict[str, Any]]:
    """Model-comparison rows (:func:`orientflow.fitting.uncertainty.model_rows`) of every completed
    fit under ``paths`` that recorded its local uncertainty: one row per run, grouped by the
    scenes fitted and the objective."""
    entries = []
    for run in find_runs(paths):
        try:
            summary = read_summary_isolated(run / RESULT_NAME)
        except (ArtifactError, OSError, KeyError, ValueError, TypeError, AttributeError):
            continue
        fit = summary.get("fit") or {}
        local = fit.get("uncertainty")
        if summary["attrs"].get("status") != "completed" or not local or not local.get("ok"):
            continue
        entries.append({**local, "law": str(fit.get("best_law", "")).split("(")[0],
                        "scenes": ",".join(fit.get("scene_names") or []),
                        "objective": f"{fit.get('reduce', '')} {fit.get('objective', '')}",
                        "value": float(fit.get("best_value", math.nan)),
                        "n_free": len(fit.get("free_parameters") or [])})
    return model_rows(entries)


HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def _check_output(path: str | None) -> None:
    """Refuse a table or figure path that would overwrite a result or any HDF5 file (e.g.
    ``--csv runs/r1/result.h5``: a slip of the tab key must not destroy a run)."""
    if path is None:
        return
    target = Path(path)
    if target.name == RESULT_NAME or (target.is_file() and target.open("rb").read(8)
                                      == HDF5_SIGNATURE):
        raise ValueError(f"output {path!r} is a result or HDF5 file; refusing to overwrite "
                         "it with a table or figure")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="orientflow-compare",
        description="Tabulate every orientflow run under the given paths (single runs and "
                    "multiruns): scene, law, scheme, optimizer, the keys the runs override "
                    "(e.g. law.lam_a), Err, E_A, solve time, fitted parameters, status.")
    parser.add_argument("paths", nargs="+", metavar="PATH",
                        help="run directories, sweep directories or any parent (e.g. outputs)")
    parser.add_argument("--sort", default="e_a_percent", metavar="COLUMN",
                        help="column to sort by, as printed or as its key (E_A, Err, "
                             "law.lam_a, ...; default E_A; NaN last)")
    parser.add_argument("--descending", action="store_true", help="sort descending")
    parser.add_argument("--filter", action="append", default=[], metavar="COLUMN=GLOB",
                        help="keep rows whose COLUMN matches GLOB, e.g. law=nadler, "
                             "scene='rice_*' or lam_a=0.5; repeatable (all must match)")
    parser.add_argument("--status", choices=STATUSES, help="keep rows with this status")
    parser.add_argument("--format", choices=("text", "markdown", "csv"), default="text",
                        help="what to print (default: an aligned text table)")
    parser.add_argument("--csv", metavar="FILE", help="also write the table as CSV")
    parser.add_argument("--markdown", metavar="FILE", help="also write the table as Markdown")
    parser.add_argument("--figure", metavar="FILE.png",
                        help="also draw E_A per configuration (a group of bars) and scene")
    parser.add_argument("--plot", action="append", default=[], metavar="METRIC:KEY[:FILE]",
                        help="draw METRIC (e_a, err, solve_s) against a swept KEY (e.g. "
                             "law.lam_a, scheme), one line or bar group per value of the other "
                             "keys; writes FILE or <metric>_vs_<key>.png; repeatable")
    parser.add_argument("--html", metavar="FILE.html",
                        help="also write a one-page report (tables and figures embedded)")
    parser.add_argument("--models", action="store_true",
                        help="print the model comparison of the fits instead (objective, "
                             "free and determined parameters, AIC/BIC on the residuals; "
                             "docs/fitting.md)")
    return parser


@command("orientflow-compare")
def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point; returns the exit status (0, or 2 for bad arguments)."""
    args = build_parser().parse_args(argv)
    if args.models:
        try:
            models = model_comparison(args.paths)
        except FileNotFoundError as error:
            print(f"orientflow-compare: {error}", file=sys.stderr)
            return 2
        sys.stdout.write(models_markdown(models) + "\n" + MODEL_NOTE + "\n" if models else
                         "no fit with a local uncertainty found\n")
        return 0
    try:
        plots = [_plot_spec(text) for text in args.plot]
        for output in (args.csv, args.markdown, args.html, args.figure,
                       *(path for _, _, path in plots)):
            _check_output(output)
        rows = collect(args.paths)
        rows = filter_rows(rows, args.filter)
        if args.status:
            rows = [r for r in rows if r["status"] == args.status]
        rows = sort_rows(rows, args.sort, args.descending)
    except (FileNotFoundError, ValueError) as error:
        print(f"orientflow-compare: {error}", file=sys.stderr)
        return 2
    render = {"text": to_text, "markdown": to_markdown, "csv": to_csv}[args.format]
    try:
        sys.stdout.write(render(rows) if rows else "no runs found\n")
        sys.stdout.flush()
    except BrokenPipeError:  # piped into a reader that stopped, e.g. `| head`
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    try:
        if args.csv:
            Path(args.csv).write_text(to_csv(rows))
        if args.markdown:
            Path(args.markdown).write_text(to_markdown(rows))
        if args.figure or plots or args.html:
            # Here, not at the top: the figures (matplotlib, the fitting records) cost about
            # 1 s of CPU to import, a third of this command's time when it only prints a table.
            from orientflow import figures, report

            if args.figure and not figures.plot_comparison(rows, args.figure):
                print("orientflow-compare: no completed, scored run to draw; no figure "
                      "written", file=sys.stderr)
            for metric, key, path in plots:
                path = path or figures.sweep_file_name(metric, key)
                if figures.plot_sweep(rows, metric, key, path):
                    print(f"orientflow-compare: wrote {path}", file=sys.stderr)
                else:
                    print(f"orientflow-compare: no completed run with a {metric} to draw "
                          f"against {key}; {path} not written", file=sys.stderr)
            if args.html:
                report.write_html(rows, args.html, paths=args.paths,
                                  plots=[(metric, key) for metric, key, _ in plots])
                print(f"orientflow-compare: wrote {args.html}", file=sys.stderr)
    except ValueError as error:
        print(f"orientflow-compare: {error}", file=sys.stderr)
        return 2
    except OSError as error:
        print(f"orientflow-compare: cannot write output: {error}", file=sys.stderr)
        return 2
    counts = {s: sum(r["status"] == s for r in rows) for s in STATUSES}
    print(", ".join(f"{n} {s}" for s, n in counts.items() if n) or "0 rows", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
