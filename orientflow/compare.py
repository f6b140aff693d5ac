"""``orientflow-compare PATH...``: one table of every run under the paths.

Each scene of each run is one row: scene, law, scheme, optimiser, Err, E_A, solve time,
fitted parameters and status.  A run directory is any directory holding ``result.h5`` or a
Hydra ``.hydra/`` folder; one with ``.hydra/`` but no ``result.h5`` is listed as
``incomplete`` (still running, or killed), one whose result cannot be read as ``unreadable``,
and a failed run as ``failed`` with its error.  Nothing under the paths makes it crash.
"""

from __future__ import annotations

import argparse
import csv
import fnmatch
import io
import math
import os
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from orientflow.artifacts import RESULT_NAME, ArtifactError, read_summary_isolated

COLUMNS = ("run", "scene", "law", "scheme", "optimizer", "err", "e_a_percent", "solve_s",
           "non_realisable", "masked", "parameters", "status", "error")
HEADERS = {"run": "run", "scene": "scene", "law": "law", "scheme": "scheme",
           "optimizer": "optimizer", "err": "Err", "e_a_percent": "E_A (%)",
           "solve_s": "solve (s)", "non_realisable": "non-realisable", "masked": "masked",
           "parameters": "fitted parameters", "status": "status",
           "error": "error"}
NUMERIC = ("err", "e_a_percent", "solve_s", "non_realisable", "masked")
STATUSES = ("completed", "failed", "interrupted", "incomplete", "unreadable")


def find_runs(paths: Iterable[str | Path]) -> list[Path]:
    """Run directories under ``paths`` (each a run, a multirun sweep, or any parent), sorted.

    Raises:
        FileNotFoundError: a path does not exist.
    """
    runs: set[Path] = set()
    for path in map(Path, paths):
        if not path.exists():
            raise FileNotFoundError(f"path {str(path)!r} does not exist")
        if path.is_file():
            runs.add(path.parent)
            continue
        for directory, subdirectories, files in os.walk(path):
            if RESULT_NAME in files or ".hydra" in subdirectories:
                runs.add(Path(directory))
            subdirectories[:] = [d for d in subdirectories if not d.startswith(".")]
    return sorted(runs)


def _hydra_choices(run: Path) -> dict[str, str]:
    """Config-group choices of a run from its ``.hydra/hydra.yaml`` (for incomplete runs)."""
    import yaml

    try:
        with open(run / ".hydra" / "hydra.yaml") as handle:
            hydra_cfg = yaml.safe_load(handle) or {}
        choices = hydra_cfg.get("hydra", {}).get("runtime", {}).get("choices", {}) or {}
        return {k: str(v) for k, v in choices.items() if k in ("scene", "law", "scheme",
                                                                "optimizer")}
    except (OSError, yaml.YAMLError, AttributeError):
        return {}


def _format_parameters(parameters: dict[str, float] | None) -> str:
    if not parameters:
        return ""
    return " ".join(f"{name}={value:.5g}" for name, value in parameters.items())


def _run_label(run: Path) -> str:
    """The run's path relative to the working directory, or absolute if outside it."""
    relative = os.path.relpath(run)
    return str(run.resolve()) if relative.startswith("..") else relative


def _blank_row(run: Path) -> dict[str, Any]:
    return {"run": _run_label(run), "scene": "", "law": "", "scheme": "", "optimizer": "",
            "err": math.nan, "e_a_percent": math.nan, "solve_s": math.nan,
            "non_realisable": math.nan, "masked": math.nan, "parameters": "",
            "status": "", "error": "", "synthetic": False}


def rows_of_run(run: Path) -> list[dict[str, Any]]:
    """The table rows of one run directory: one per scene, or one for a run that failed
    before its scenes were loaded, is incomplete or cannot be read."""
    base = _blank_row(run)
    result = run / RESULT_NAME
    if not result.exists():
        choices = _hydra_choices(run)
        return [{**base, **choices, "status": "incomplete",
                 "error": "no result.h5 (still running, or stopped before the end)"}]
    try:
        return _rows_of_summary(base, read_summary_isolated(result))
    except (ArtifactError, OSError, KeyError, ValueError, TypeError, AttributeError) as error:
        # One damaged or hand-edited file (e.g. a non-numeric score) costs its own row only.
        reason = str(error) if isinstance(error, ArtifactError) else (
            f"result file {str(result)!r} holds a malformed value ({type(error).__name__}: "
            f"{str(error).splitlines()[0] if str(error) else ''})")
        return [{**base, "status": "unreadable", "error": reason}]


def _rows_of_summary(base: dict[str, Any], summary: dict[str, Any]) -> list[dict[str, Any]]:
    attrs = summary["attrs"]
    if attrs.get("status") not in STATUSES:
        raise ValueError(f"status {attrs.get('status')!r} is not one of {STATUSES}")
    base.update(law=attrs.get("choice_law", ""), scheme=attrs.get("choice_scheme", ""),
                optimizer=attrs.get("choice_optimizer", ""),
                status=attrs.get("status", "unreadable"), error=attrs.get("error", ""))
    if summary["fit"] is not None:
        base["parameters"] = _format_parameters(summary["fit"]["best_parameters"])
    if not summary["scenes"]:
        names = attrs.get("scene_names") or [attrs.get("scene_label", "")]
        return [{**base, "scene": ", ".join(map(str, names)) or attrs.get("scene_label", "")}]
    rows = []
    for scene in summary["scenes"]:
        row = {**base, "scene": scene.get("name", ""),
               "synthetic": bool(scene.get("synthetic", False))}
        scores = scene.get("scores") or {}
        row["err"] = float(scores.get("err", math.nan))
        row["e_a_percent"] = 100.0 * float(scores.get("e_a", math.nan))
        row["solve_s"] = float((scene.get("timings") or {}).get("solve_s", math.nan))
        # Realisability next to the scores: nodes a step returned non-realisable, and all
        # flowing nodes the failure policy masked (the scores leave both out).
        diagnostics = scene.get("diagnostics") or {}
        row["non_realisable"] = float(diagnostics.get("non_realisable_nodes", math.nan))
        row["masked"] = float(diagnostics.get("n_invalid", math.nan)
                              - diagnostics.get("n_stagnant", math.nan))
        if row["status"] == "completed" and not scores:
            row["error"] = "no measurement: solved, not scored"
        rows.append(row)
    return rows


def collect(paths: Sequence[str | Path]) -> list[dict[str, Any]]:
    """Rows of every run under ``paths``, each run once."""
    return [row for run in find_runs(paths) for row in rows_of_run(run)]


def filter_rows(rows: list[dict[str, Any]], filters: Sequence[str]) -> list[dict[str, Any]]:
    """Keep rows matching every ``COLUMN=GLOB`` filter (shell-style, case-sensitive)."""
    for item in filters:
        column, sep, pattern = item.partition("=")
        if not sep or column not in COLUMNS:
            raise ValueError(f"filter {item!r} must be COLUMN=PATTERN with COLUMN one of "
                             f"{', '.join(COLUMNS)}")
        rows = [r for r in rows if fnmatch.fnmatchcase(_text(r[column]), pattern)]
    return rows


def sort_rows(rows: list[dict[str, Any]], key: str, descending: bool = False
              ) -> list[dict[str, Any]]:
    """Sort by ``key``; NaN (not scored, failed) always goes last, ties by run and scene."""
    if key not in COLUMNS:
        raise ValueError(f"sort key {key!r} must be one of {', '.join(COLUMNS)}")
    rows = sorted(rows, key=lambda r: (r["run"], r["scene"]))
    if key in NUMERIC:
        known = [r for r in rows if not math.isnan(r[key])]
        unknown = [r for r in rows if math.isnan(r[key])]
        return sorted(known, key=lambda r: r[key], reverse=descending) + unknown
    return sorted(rows, key=lambda r: _text(r[key]), reverse=descending)


def _text(value: Any) -> str:
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.4g}"
    return str(value)


def to_csv(rows: list[dict[str, Any]], columns: Sequence[str] = COLUMNS) -> str:
    """CSV text with a header row; numbers at full precision, NaN as empty."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow(["" if isinstance(row[c], float) and math.isnan(row[c]) else row[c]
                         for c in columns])
    return buffer.getvalue()


def to_markdown(rows: list[dict[str, Any]], columns: Sequence[str] = COLUMNS) -> str:
    """A Markdown pipe table; numbers to 4 significant digits."""
    def cell(value: Any) -> str:
        return _text(value).replace("|", "\\|").replace("\n", " ")

    lines = ["| " + " | ".join(HEADERS[c] for c in columns) + " |",
             "|" + "|".join("---:" if c in NUMERIC else "---" for c in columns) + "|"]
    lines += ["| " + " | ".join(cell(r[c]) for c in columns) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def to_text(rows: list[dict[str, Any]], columns: Sequence[str] = COLUMNS,
            max_width: int = 48) -> str:
    """A fixed-width table for the terminal; long cells are cut to ``max_width``."""
    def cell(value: Any, column: str) -> str:
        text = _text(value).replace("\n", " ")
        if len(text) <= max_width:
            return text
        # A run's path differs from its neighbours' at the end: keep the end.
        return "..." + text[3 - max_width:] if column == "run" else text[: max_width - 3] + "..."

    table = [[HEADERS[c] for c in columns]] + [[cell(r[c], c) for c in columns] for r in rows]
    widths = [max(len(line[i]) for line in table) for i in range(len(columns))]
    out = []
    for n, line in enumerate(table):
        out.append("  ".join(text.rjust(w) if columns[i] in NUMERIC and n else text.ljust(w)
                             for i, (text, w) in enumerate(zip(line, widths, strict=True))))
        if n == 0:
            out.append("  ".join("-" * w for w in widths))
    return "\n".join(line.rstrip() for line in out) + "\n"


def plot_comparison(rows: list[dict[str, Any]], path: str | Path, dpi: int = 120) -> bool:
    """Bar chart of E_A (%) per scene grouped by law (as thesis Table 4.2), one bar per
    law (and optimiser, when fitted); the lowest E_A of each pair is drawn.

    Returns False (nothing written) when no completed, scored row is left.
    """
    scored = [r for r in rows if r["status"] == "completed" and not math.isnan(r["e_a_percent"])]
    if not scored:
        return False
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    import numpy as np

    def group(row: dict[str, Any]) -> str:
        fitted = row["optimizer"] not in ("", "none")
        return f"{row['law']} (fit: {row['optimizer']})" if fitted else row["law"]

    scenes = sorted({r["scene"] for r in scored})
    groups = sorted({group(r) for r in scored})
    best = {}
    for row in scored:
        key = (row["scene"], group(row))
        best[key] = min(best.get(key, math.inf), row["e_a_percent"])
    width = 0.8 / len(groups)
    fig, ax = plt.subplots(figsize=(max(6.0, 0.9 * len(scenes) * len(groups) + 2.0), 4.0),
                           constrained_layout=True)
    positions = np.arange(len(scenes))
    for k, name in enumerate(groups):
        heights = [best.get((scene, name), np.nan) for scene in scenes]
        bars = ax.bar(positions + (k - (len(groups) - 1) / 2) * width, heights, width,
                      label=name)
        ax.bar_label(bars, fmt="%.1f", fontsize=7, padding=1)
    synthetic = {r["scene"] for r in scored if r["synthetic"]}
    ax.set_xticks(positions, [f"{s}\n(SYNTHETIC)" if s in synthetic else s for s in scenes])
    ax.set_ylabel("E_A (%), lower is better")
    ax.set_title("E_A per scene and law (best run of each)", fontsize=10)
    ax.legend(fontsize=8, title="law", title_fontsize=8)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return True


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="orientflow-compare",
        description="Tabulate every orientflow run under the given paths (single runs and "
                    "multiruns): scene, law, scheme, optimizer, Err, E_A, solve time, fitted "
                    "parameters, status.")
    parser.add_argument("paths", nargs="+", metavar="PATH",
                        help="run directories, sweep directories or any parent (e.g. outputs)")
    parser.add_argument("--sort", default="e_a_percent", choices=COLUMNS,
                        help="column to sort by (default e_a_percent; NaN last)")
    parser.add_argument("--descending", action="store_true", help="sort descending")
    parser.add_argument("--filter", action="append", default=[], metavar="COLUMN=GLOB",
                        help="keep rows whose COLUMN matches GLOB, e.g. law=nadler or "
                             "scene='rice_*'; repeatable (all must match)")
    parser.add_argument("--status", choices=STATUSES, help="keep rows with this status")
    parser.add_argument("--format", choices=("text", "markdown", "csv"), default="text",
                        help="what to print (default: an aligned text table)")
    parser.add_argument("--csv", metavar="FILE", help="also write the table as CSV")
    parser.add_argument("--markdown", metavar="FILE", help="also write the table as Markdown")
    parser.add_argument("--figure", metavar="FILE.png",
                        help="also draw E_A per scene grouped by law")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point; returns the exit status (0, or 2 for bad arguments)."""
    args = build_parser().parse_args(argv)
    try:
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
        if args.figure and not plot_comparison(rows, args.figure):
            print("orientflow-compare: no completed, scored run to draw; no figure written",
                  file=sys.stderr)
    except OSError as error:
        print(f"orientflow-compare: cannot write output: {error}", file=sys.stderr)
        return 2
    counts = {s: sum(r["status"] == s for r in rows) for s in STATUSES}
    print(", ".join(f"{n} {s}" for s, n in counts.items() if n) or "0 rows", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
