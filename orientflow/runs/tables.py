"""The run table as text: CSV (full precision), Markdown and a fixed-width table for the
terminal, with run directories shortened to what identifies them (:func:`display_runs`).
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from orientflow.runs.columns import HEADERS, cell_text, columns_of, is_numeric


def to_csv(rows: list[dict[str, Any]], columns: Sequence[str] | None = None) -> str:
    """CSV text with a header row of column keys; numbers at full precision, NaN empty."""
    columns = columns or columns_of(rows)
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow(["" if isinstance(row.get(c), float) and math.isnan(row[c])
                         else row.get(c, "") for c in columns])
    return buffer.getvalue()


def to_markdown(rows: list[dict[str, Any]], columns: Sequence[str] | None = None) -> str:
    """A Markdown pipe table; numbers to 4 significant digits."""
    columns = columns or columns_of(rows)

    def cell(value: Any) -> str:
        return cell_text(value).replace("|", "\\|").replace("\n", " ")

    lines = ["| " + " | ".join(HEADERS.get(c, c) for c in columns) + " |",
             "|" + "|".join("---:" if is_numeric(rows, c) else "---" for c in columns) + "|"]
    lines += ["| " + " | ".join(cell(r.get(c, "")) for c in columns) + " |" for r in rows]
    return "\n".join(lines) + "\n"


_TIME = re.compile(r"^(\d\d-\d\d-\d\d(?:\.\d+)?)(_multirun)?")
_JOB = re.compile(r"^(\d+)_")


def short_run(run: str) -> str:
    """A run's path with the descriptive part of Hydra's names dropped (the columns show it)
    and the identifying part kept: ``2026-12-14/23-39-08.151358_multirun/0`` for
    ``2026-12-14/23-39-08.151358_multirun_lam_a=0.1,0.5/0_rice_10mm_nadler_..._lam_a=0.1``.
    Other names are kept whole."""
    parts = Path(run).parts
    out = []
    in_sweep = False
    for part in parts:
        time_match = _TIME.match(part)
        job_match = _JOB.match(part)
        if time_match:
            out.append(time_match.group(0))
            in_sweep = bool(time_match.group(2))
        elif in_sweep and job_match:
            out.append(job_match.group(1))
            in_sweep = False
        else:
            out.append(part)
    return str(Path(*out)) if out else run


def common_root(runs: Sequence[str]) -> str:
    """The longest directory that every path of ``runs`` starts with ("" if none), never a
    run itself (each keeps at least its own last component)."""
    split = [Path(run).parts for run in runs]
    if not split:
        return ""
    prefix = []
    for parts in zip(*split, strict=False):
        if len(set(parts)) != 1:
            break
        prefix.append(parts[0])
    prefix = prefix[: min(len(p) for p in split) - 1]
    return str(Path(*prefix)) if prefix else ""


def display_runs(rows: Sequence[dict[str, Any]]) -> tuple[str, list[str]]:
    """``(root, names)``: the directory all runs are under and each row's run below it, both
    in :func:`short_run` form (the timestamp and job number always kept)."""
    shorts = [short_run(r["run"]) for r in rows]
    root = common_root(shorts)
    return root, [os.path.relpath(s, root) if root else s for s in shorts]


def to_text(rows: list[dict[str, Any]], columns: Sequence[str] | None = None) -> str:
    """A fixed-width table for the terminal, nothing cut; runs are shown by
    :func:`display_runs` under a first line naming their common directory."""
    columns = columns or columns_of(rows)
    root, names = display_runs(rows)
    shown = [{**row, "run": name} for row, name in zip(rows, names, strict=True)]
    numeric = {c: is_numeric(rows, c) for c in columns}
    table = [[HEADERS.get(c, c) for c in columns]]
    table += [[cell_text(r.get(c, "")).replace("\n", " ") for c in columns] for r in shown]
    widths = [max(len(line[i]) for line in table) for i in range(len(columns))]
    out = [f"runs under {root or '.'}/ (full paths: --format csv)"] if "run" in columns else []
    for n, line in enumerate(table):
        out.append("  ".join(text.rjust(w) if numeric[columns[i]] and n else text.ljust(w)
                             for i, (text, w) in enumerate(zip(line, widths, strict=True))))
        if n == 0:
            out.append("  ".join("-" * w for w in widths))
    return "\n".join(line.rstrip() for line in out) + "\n"

