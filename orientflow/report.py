"""Figures and a one-page HTML report of many runs (the rows of :mod:`orientflow.compare`).

* :func:`plot_comparison`: E_A per scene, one bar per configuration (every combination of
  law, scheme, optimiser and swept keys that occurs), so no two runs that differ in anything
  but the scene are merged.
* :func:`plot_sweep`: a metric against a swept key, one line (numeric key) or one bar group
  (other keys) per combination of the other keys that vary.
* :func:`write_html`: one self-contained HTML file (tables, figures as embedded PNG) to share
  a sweep; no server, no network.

``orientflow-compare ... --figure/--plot/--html`` call these.
"""

from __future__ import annotations

import base64
import html
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from orientflow import compare
from orientflow.naming import short_keys
from orientflow.plots import LINE_COLOURS, OKABE_ITO, pyplot

# Dimensions that tell runs apart besides the swept keys, in label order.
CHOICE_DIMENSIONS = ("law", "scheme", "optimizer")


def _scored(rows: Sequence[dict[str, Any]], metric: str) -> list[dict[str, Any]]:
    return [r for r in rows if r["status"] == "completed"
            and isinstance(r.get(metric), float) and not math.isnan(r[metric])]


def _dimensions(rows: Sequence[dict[str, Any]], exclude: Sequence[str] = ()) -> list[str]:
    """Law, scheme, optimiser and swept keys, minus ``exclude``."""
    columns = compare.columns_of(rows) if rows else compare.COLUMNS
    swept = [c for c in columns if c not in compare.COLUMNS]
    return [d for d in (*CHOICE_DIMENSIONS, *swept) if d not in exclude]


def _varying(rows: Sequence[dict[str, Any]], dimensions: Sequence[str]) -> list[str]:
    return [d for d in dimensions if len({compare._text(r.get(d, "")) for r in rows}) > 1]


def _part(dimension: str, value: Any, names: dict[str, str]) -> str:
    text = compare._text(value)
    if dimension in ("law", "scheme", "scene") or not text:
        return text  # a run without a value of a swept key: nothing to say
    if dimension == "optimizer":
        return "no fit" if text in ("", "none") else f"fit: {text}"
    return f"{names.get(dimension, dimension)}={text}"


def describe(row: dict[str, Any], dimensions: Sequence[str]) -> str:
    """``"linear_zeta, lam_a=0.5"``: the row's values of ``dimensions``, short keys."""
    names = short_keys([d for d in dimensions if d not in (*CHOICE_DIMENSIONS, "scene")])
    parts = [_part(d, row.get(d, ""), names) for d in dimensions]
    return ", ".join(p for p in parts if p) or "all runs"


def _context(rows: Sequence[dict[str, Any]], fixed: Sequence[str]) -> str:
    """What all ``rows`` share, for a title: ``law linear_zeta, scheme implicit``."""
    if not rows:
        return ""
    names = short_keys([d for d in fixed if d not in (*CHOICE_DIMENSIONS, "scene")])
    parts = []
    for d in fixed:
        value = compare._text(rows[0].get(d, ""))
        if not value or (d == "optimizer" and value == "none"):
            continue
        parts.append(f"{d} {value}" if d in (*CHOICE_DIMENSIONS, "scene")
                     else f"{names.get(d, d)}={value}")
    if all(r["synthetic"] for r in rows):
        parts.append("SYNTHETIC scenes")
    return ", ".join(parts)


def _latest(rows: Sequence[dict[str, Any]], key: Any) -> tuple[dict[Any, dict], int]:
    """One row per ``key(row)``: the latest run (Hydra's names sort by time); and how many
    repeated runs of one configuration were left out."""
    chosen: dict[Any, dict] = {}
    for row in sorted(rows, key=lambda r: r["run"]):
        chosen[key(row)] = row
    return chosen, len(rows) - len(chosen)


def _save(plt: Any, fig: Any, path: str | Path | io.BytesIO, dpi: int) -> None:
    fig.savefig(path, dpi=dpi, format="png")
    plt.close(fig)


def plot_comparison(rows: Sequence[dict[str, Any]], path: str | Path | io.BytesIO,
                    dpi: int = 120) -> list[str] | None:
    """Bar chart of E_A (%) per scene (as thesis Table 4.2), one bar per configuration.

    A configuration is the combination of law, scheme, optimiser and swept keys; only the
    parts that vary between the runs label the bars, the rest is in the title.  Repeated
    runs of one configuration and scene draw the latest (said in the title).

    Returns:
        The bar labels, or None (nothing written) when no completed, scored row is left.
    """
    scored = _scored(rows, "e_a_percent")
    if not scored:
        return None
    import numpy as np

    dimensions = _dimensions(scored)
    varying = _varying(scored, dimensions)
    fixed = [d for d in dimensions if d not in varying]
    chosen, repeats = _latest(scored, lambda r: (r["scene"], describe(r, varying)))
    scenes = sorted({r["scene"] for r in scored})
    groups = sorted({describe(r, varying) for r in scored})
    plt = pyplot()
    width = 0.8 / len(groups)
    fig, ax = plt.subplots(figsize=(max(6.0, 0.7 * len(scenes) * len(groups) + 4.0), 4.2),
                           constrained_layout=True)
    positions = np.arange(len(scenes))
    for k, name in enumerate(groups):
        heights = [chosen[(s, name)]["e_a_percent"] if (s, name) in chosen else np.nan
                   for s in scenes]
        bars = ax.bar(positions + (k - (len(groups) - 1) / 2) * width, heights, width,
                      label=name, color=OKABE_ITO[k % len(OKABE_ITO)],
                      hatch=_HATCHES[(k // len(OKABE_ITO)) % len(_HATCHES)])
        ax.bar_label(bars, fmt="%.1f", fontsize=7, padding=1)
    synthetic = {r["scene"] for r in scored if r["synthetic"]}
    ax.set_xticks(positions, [f"{s}\n(SYNTHETIC)" if s in synthetic else s for s in scenes])
    ax.set_xlabel("scene")
    ax.set_ylabel("E_A (%, eq. 4.5), lower is better")
    title = "E_A per scene, one bar per configuration"
    context = _context(scored, fixed)
    notes = [context] if context else []
    if repeats:
        notes.append(f"{repeats} repeated run(s) of a configuration: latest drawn")
    ax.set_title(title + ("\n" + "; ".join(notes) if notes else ""), fontsize=9)
    ax.legend(title=", ".join(varying) if varying else None, fontsize=8, title_fontsize=8,
              loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    _save(plt, fig, path, dpi)
    return groups


_HATCHES = ("", "//", "..", "xx")


@dataclass
class SweepPlot:
    """What :func:`plot_sweep` drew: ``metric`` and ``key`` (resolved column names), the x
    values in order, and per series label its ``(x, y)`` points."""

    metric: str
    key: str
    x: list[Any]
    series: dict[str, list[tuple[Any, float]]] = field(default_factory=dict)


def sweep_file_name(metric: str, key: str) -> str:
    """Default file of ``--plot METRIC:KEY``: ``<metric>_vs_<key>.png``."""
    return f"{metric}_vs_{key}.png".replace("/", "_")


def plot_sweep(rows: Sequence[dict[str, Any]], metric: str, key: str,
               path: str | Path | io.BytesIO, dpi: int = 120) -> SweepPlot | None:
    """``metric`` against the swept ``key``: a line per combination of the other varying
    keys (scene included) for a numeric key, grouped bars for any other key.

    Args:
        rows: rows of :func:`orientflow.compare.collect`.
        metric, key: column names as :func:`orientflow.compare.resolve_column` accepts,
            e.g. ``e_a`` and ``law.lam_a``, or ``solve_s`` and ``scheme``.
        path: the PNG to write (or a binary buffer).

    Returns:
        The :class:`SweepPlot` drawn, or None (nothing written) without a completed row
        with a value of ``metric``.

    Raises:
        ValueError: ``metric`` or ``key`` is not a column, or ``metric`` not a number.
    """
    columns = compare.columns_of(rows) if rows else compare.COLUMNS
    metric = compare.resolve_column(metric, columns)
    key = compare.resolve_column(key, columns)
    if not compare.is_numeric(rows, metric):
        raise ValueError(f"--plot metric {metric!r} is not a number column; choose one of "
                         f"{', '.join(c for c in columns if compare.is_numeric(rows, c))}")
    scored = _scored(rows, metric)
    used = [r for r in scored if compare._text(r.get(key, ""))]
    if not used:
        return None
    numeric_x = compare.is_numeric(used, key)
    others = _varying(used, ["scene", *_dimensions(used, exclude=(key,))])
    fixed = [d for d in ["scene", *_dimensions(used, exclude=(key,))] if d not in others]
    chosen, repeats = _latest(used, lambda r: (describe(r, others), compare._text(r[key])))
    if numeric_x:
        xs = sorted({r[key] for r in used if not math.isnan(r[key])})
    else:
        xs = sorted({compare._text(r[key]) for r in used})
    drawn = SweepPlot(metric=metric, key=key, x=list(xs))
    for row in sorted(chosen.values(), key=lambda r: (describe(r, others), r["run"])):
        x = row[key] if numeric_x else compare._text(row[key])
        drawn.series.setdefault(describe(row, others), []).append((x, row[metric]))
    import numpy as np

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 4.2), constrained_layout=True)
    markers = "osD^vP*X"
    if numeric_x:
        for k, (label, points) in enumerate(sorted(drawn.series.items())):
            points.sort()
            ax.plot([p[0] for p in points], [p[1] for p in points], marker=markers[k % 8],
                    color=LINE_COLOURS[k % len(LINE_COLOURS)], label=label,
                    linestyle=("-", "--", ":")[k // len(LINE_COLOURS) % 3])
        ax.set_xticks(xs, [compare._text(x) for x in xs])
    else:
        width = 0.8 / max(1, len(drawn.series))
        positions = np.arange(len(xs))
        for k, (label, points) in enumerate(sorted(drawn.series.items())):
            heights = dict(points)
            bars = ax.bar(positions + (k - (len(drawn.series) - 1) / 2) * width,
                          [heights.get(x, np.nan) for x in xs], width, label=label,
                          color=OKABE_ITO[k % len(OKABE_ITO)])
            ax.bar_label(bars, fmt="%.3g", fontsize=7, padding=1)
        ax.set_xticks(positions, xs)
    ax.set_xlabel(key)
    ax.set_ylabel(compare.HEADERS.get(metric, metric))
    ax.grid(True, alpha=0.3)
    notes = [n for n in (_context(used, fixed),) if n]
    if repeats:
        notes.append(f"{repeats} repeated run(s): latest drawn")
    if len(scored) > len(used):
        notes.append(f"{len(scored) - len(used)} run(s) without a {key} left out")
    ax.set_title(f"{compare.HEADERS.get(metric, metric)} against {key}"
                 + ("\n" + "; ".join(notes) if notes else ""), fontsize=9)
    if len(drawn.series) > 1 or others:
        ax.legend(title=", ".join(others) if others else None, fontsize=8, title_fontsize=8,
                  loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    _save(plt, fig, path, dpi)
    return drawn


def _png(draw: Any, *args: Any) -> str | None:
    buffer = io.BytesIO()
    if not draw(*args, buffer):
        return None
    return base64.b64encode(buffer.getvalue()).decode("ascii")


def _img(data: str, alt: str) -> str:
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'


def _table(rows: Sequence[dict[str, Any]]) -> str:
    columns = compare.columns_of(rows)
    _, names = compare.display_runs(rows)
    head = "".join(f"<th>{html.escape(compare.HEADERS.get(c, c))}</th>" for c in columns)
    body = []
    for row, name in zip(rows, names, strict=True):
        cells = []
        for c in columns:
            text = name if c == "run" else compare._text(row.get(c, ""))
            title = f' title="{html.escape(row["run_path"])}"' if c == "run" else ""
            kind = ' class="num"' if compare.is_numeric(rows, c) else ""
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
            out.append((f"{compare.short_run(row['run'])}: {png.name}",
                        base64.b64encode(png.read_bytes()).decode("ascii")))
    return out


def write_html(rows: Sequence[dict[str, Any]], path: str | Path,
               paths: Sequence[str | Path] = (), run_figures: int = 4) -> Path:
    """Write a one-page, self-contained HTML report of ``rows`` (no server, no network).

    It holds: what the runs are (paths, counts by status, what is swept), the table of
    :func:`orientflow.compare.to_text`'s columns, E_A per scene per configuration
    (:func:`plot_comparison`), E_A against each swept key (and solve time against the
    scheme when schemes differ; :func:`plot_sweep`), the fits' convergence when runs fitted,
    and the figures of the first ``run_figures`` runs.  Every figure is an embedded PNG.
    """
    rows = list(rows)
    sections = []
    counts = {s: sum(r["status"] == s for r in rows) for s in compare.STATUSES}
    swept = [c for c in (compare.columns_of(rows) if rows else ()) if c not in compare.COLUMNS]
    scored = _scored(rows, "e_a_percent")
    summary = [f"{len(rows)} rows from {len({r['run_path'] for r in rows})} runs: "
               + ", ".join(f"{n} {s}" for s, n in counts.items() if n)]
    varying = _varying(scored, ["scene", *_dimensions(scored)]) if scored else []
    if varying:
        summary.append("what differs: " + ", ".join(html.escape(v) for v in varying))
    fixed = _context(scored, [d for d in ["scene", *_dimensions(scored)] if d not in varying])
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
    for key in keys:
        data = _png(lambda buffer, k=key: plot_sweep(rows, "e_a_percent", k, buffer))
        if data:
            figures.append((f"E_A against {key}", data))
    if "scheme" in varying:
        data = _png(lambda buffer: plot_sweep(rows, "solve_s", "scheme", buffer))
        if data:
            figures.append(("solve time against the scheme", data))
    fits = sorted({r["run_path"] for r in rows if r["optimizer"] not in ("", "none")
                   and r["status"] == "completed"})
    if fits:
        from orientflow.optimisers.plots import plot_convergence_files

        buffer = io.BytesIO()
        try:
            plot_convergence_files([Path(f) / compare.RESULT_NAME for f in fits], buffer,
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
    root, _ = compare.display_runs(rows) if rows else ("", [])
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    title = f"orientflow runs under {html.escape(root or ', '.join(map(str, paths)) or '.')}"
    page = (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{title}</title>"
            f"<style>{_CSS}</style></head><body><h1>{title}</h1>"
            f"<p>written {stamp} by orientflow-compare from "
            f"{html.escape(' '.join(map(str, paths)))}</p>{''.join(sections)}</body></html>\n")
    path = Path(path)
    path.write_text(page)
    return path
