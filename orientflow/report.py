"""A one-page HTML report of many runs (the rows of :mod:`orientflow.runs`):
:func:`write_html` writes one self-contained file (tables, the figures of
:mod:`orientflow.figures.runs` as embedded PNG) to share a sweep; no server, no network.
``orientflow-compare ... --html`` calls it.
"""

from __future__ import annotations

import base64
import html
import io
from collections.abc import Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from orientflow.artifacts.record import RESULT_NAME
from orientflow.figures.fits import plot_convergence_files
from orientflow.figures.runs import plot_comparison, plot_sweep
from orientflow.runs.columns import (
    COLUMNS,
    HEADERS,
    STATUSES,
    cell_text,
    columns_of,
    is_numeric,
    resolve_column,
)
from orientflow.runs.dimensions import (
    CHOICE_DIMENSIONS,
    dimensions,
    scored_rows,
    shared_context,
    varying_dimensions,
)
from orientflow.runs.tables import display_runs, short_run


def _png(draw: Any, *args: Any) -> str | None:
    buffer = io.BytesIO()
    if not draw(*args, buffer):
        return None
    return base64.b64encode(buffer.getvalue()).decode("ascii")


def _img(data: str, alt: str) -> str:
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'


def _table(rows: Sequence[dict[str, Any]]) -> str:
    columns = columns_of(rows)
    _, names = display_runs(rows)
    head = "".join(f"<th>{html.escape(HEADERS.get(c, c))}</th>" for c in columns)
    body = []
    for row, name in zip(rows, names, strict=True):
        cells = []
        for c in columns:
            text = name if c == "run" else cell_text(row.get(c, ""))
            title = f' title="{html.escape(row["run_path"])}"' if c == "run" else ""
            kind = ' class="num"' if is_numeric(rows, c) else ""
            if c == "status":
                kind = f' class="status {html.escape(text)}"'
            cells.append(f"<td{kind}{title}>{html.escape(text)}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


_CSS = """
body{font-family:system-ui,sans-serif;margin:1.5em auto;max-width:1200px;color:#222}
h1{font-size:1.4em}h2{font-size:1.1em;margin-top:1.6em;border-bottom:1px solid #ccc}
table{border-collapse:collapse;font-size:0.8em}th,td{padding:2px 8px;border-bottom:1px solid
#e5e5e5;text-align:left;white-space:nowrap}td.num{text-align:right;font-variant-numeric:
tabular-nums}th{background:#f3f3f3}.status.failed{color:#D55E00;font-weight:bold}
.status.incomplete,.status.unreadable{color:#E69F00}img{max-width:100%;margin:0.5em 0}
.note{background:#fff4d6;padding:0.4em 0.8em;border-left:4px solid #E69F00}
.figures{display:flex;flex-wrap:wrap;gap:1em}.figures figure{margin:0;max-width:48%}
figcaption{font-size:0.8em;color:#555}.wide{overflow-x:auto}
"""


def _run_figures(rows: Sequence[dict[str, Any]], limit: int) -> list[tuple[str, str]]:
    """``(caption, base64 PNG)`` of the figures in the first ``limit`` run directories."""
    out: list[tuple[str, str]] = []
    seen: set[str] = set()
    for row in rows:
        if row["run_path"] in seen or len(seen) >= limit:
            continue
        seen.add(row["run_path"])
        for png in sorted(Path(row["run_path"]).glob("*.png")):
            out.append((f"{short_run(row['run'])}: {png.name}",
                        base64.b64encode(png.read_bytes()).decode("ascii")))
    return out


def write_html(rows: Sequence[dict[str, Any]], path: str | Path,
               paths: Sequence[str | Path] = (), run_figures: int = 4,
               plots: Sequence[tuple[str, str]] = ()) -> Path:
    """Write a one-page, self-contained HTML report of ``rows`` (no server, no network).

    It holds: what the runs are (paths, counts by status, what is swept), the table of
    :func:`orientflow.runs.tables.to_text`'s columns, E_A per scene per configuration
    (:func:`plot_comparison`), E_A against each swept key (and solve time against the
    scheme when schemes differ; :func:`plot_sweep`), every ``(metric, key)`` of ``plots``
    (``orientflow-compare --plot``, names as :func:`orientflow.runs.columns.resolve_column`
    takes them), the fits' convergence when runs fitted, and the figures of the first
    ``run_figures`` runs.  Every figure is an embedded PNG.

    Raises:
        ValueError: a metric or key of ``plots`` is not a column.
    """
    rows = list(rows)
    sections = []
    counts = {s: sum(r["status"] == s for r in rows) for s in STATUSES}
    swept = [c for c in (columns_of(rows) if rows else ()) if c not in COLUMNS]
    scored = scored_rows(rows, "e_a_percent")
    summary = [f"{len(rows)} rows from {len({r['run_path'] for r in rows})} runs: "
               + ", ".join(f"{n} {s}" for s, n in counts.items() if n)]
    varying = (varying_dimensions(scored, ["scene", *dimensions(scored)])
               if scored else [])
    if varying:
        summary.append("what differs: " + ", ".join(html.escape(v) for v in varying))
    fixed = shared_context(scored, [d for d in ["scene", *dimensions(scored)]
                                            if d not in varying])
    if fixed:
        summary.append("common to all: " + html.escape(fixed))
    if rows and all(r["synthetic"] for r in rows if r["scene"]):
        summary.append('<span class="note">The scenes are SYNTHETIC: their measurements come '
                       "from a declared truth model with noise; nothing here is a statement "
                       "about real grains.</span>")
    sections.append("".join(f"<p>{line}</p>" for line in summary))
    sections.append("<h2>Runs</h2>" + (f"<div class=wide>{_table(rows)}</div>" if rows
                                       else "<p>no runs found</p>"))
    figures = []
    comparison = _png(plot_comparison, rows)
    if comparison:
        figures.append(("E_A per scene and configuration", comparison))
    keys = [k for k in (*CHOICE_DIMENSIONS, *swept) if k in varying]
    wanted = [("e_a_percent", key) for key in keys]
    if "scheme" in varying:
        wanted.append(("solve_s", "scheme"))
    columns = columns_of(rows) if rows else COLUMNS
    for metric, key in plots:  # those asked for (--plot), each once
        spec = (resolve_column(metric, columns), resolve_column(key, columns))
        if spec not in wanted:
            wanted.append(spec)
    for metric, key in wanted:
        data = _png(lambda buffer, m=metric, k=key: plot_sweep(rows, m, k, buffer))
        if data:
            figures.append((f"{HEADERS.get(metric, metric)} against {key}", data))
    fits = sorted({r["run_path"] for r in rows if r["optimizer"] not in ("", "none")
                   and r["status"] == "completed"})
    if fits:
        buffer = io.BytesIO()
        try:
            plot_convergence_files([Path(f) / RESULT_NAME for f in fits], buffer,
                                   title="Fit convergence of the runs that fitted")
            figures.append(("fit convergence", base64.b64encode(buffer.getvalue()).decode()))
        except (ValueError, OSError, KeyError) as error:
            sections.append(f"<p>fit convergence not drawn: {html.escape(str(error))}</p>")
    if figures:
        sections.append("<h2>Figures</h2>" + "".join(
            f"<figure>{_img(data, caption)}<figcaption>{html.escape(caption)}</figcaption>"
            "</figure>" for caption, data in figures))
    per_run = _run_figures(rows, run_figures)
    if per_run:
        sections.append(f"<h2>Figures of the first {run_figures} runs</h2><div class=figures>"
                        + "".join(f"<figure>{_img(data, caption)}<figcaption>"
                                  f"{html.escape(caption)}</figcaption></figure>"
                                  for caption, data in per_run) + "</div>")
    root, _ = display_runs(rows) if rows else ("", [])
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    title = f"orientflow runs under {html.escape(root or ', '.join(map(str, paths)) or '.')}"
    page = (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{title}</title>"
            f"<style>{_CSS}</style></head><body><h1>{title}</h1>"
            f"<p>written {stamp} by orientflow-compare from "
            f"{html.escape(' '.join(map(str, paths)))}</p>{''.join(sections)}</body></html>\n")
    path = Path(path)
    path.write_text(page)
    return path
