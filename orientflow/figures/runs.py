"""The figures of many runs (``orientflow-compare --figure``, ``--plot``, ``--html``): E_A per
scene and configuration (:func:`plot_comparison`) and a metric against a swept key
(:func:`plot_sweep`), both from the rows of :mod:`orientflow.runs`."""

from __future__ import annotations

import io
import math
import textwrap
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from orientflow.figures.style import LINE_COLOURS, pyplot, save_png
from orientflow.runs.columns import (
    COLUMNS,
    HEADERS,
    cell_text,
    columns_of,
    is_numeric,
    resolve_column,
)
from orientflow.runs.dimensions import (
    describe,
    dimensions,
    latest_rows,
    scored_rows,
    shared_context,
    varying_dimensions,
)

# Comparison figures: width, inches; one bar's height, inches (value labels beside it);
# title characters per inch of width at 9 pt; legend characters per inch at 8 pt.
COMPARE_WIDTH_IN = 8.0
BAR_HEIGHT_IN = 0.16
TITLE_CHARS_PER_IN = 12
LEGEND_CHARS_PER_IN = 13
MARKERS = "osD^vP*Xh<>p"
LINE_STYLES = ("-", "--", ":", "-.")


def distinct_colours(n: int) -> list[str]:
    """``n`` colours that differ from one another: Okabe-Ito's for up to 7 (its yellow left
    out, too light for a line), else evenly spaced along matplotlib's ``turbo`` map, which
    runs through every hue (pair them with :data:`MARKERS` and :data:`LINE_STYLES` so that
    no two series rely on colour alone)."""
    if n <= len(LINE_COLOURS):
        return list(LINE_COLOURS[:n])
    import matplotlib
    from matplotlib.colors import to_hex

    colours = matplotlib.colormaps["turbo"]
    return [to_hex(colours(0.05 + 0.9 * k / (n - 1))) for k in range(n)]


def _wrap(text: str, width_in: float, per_in: int = TITLE_CHARS_PER_IN) -> str:
    """``text`` wrapped to fit ``width_in`` inches (each line of it wrapped on its own)."""
    width = max(20, int(width_in * per_in))
    return "\n".join("\n".join(textwrap.wrap(line, width)) or line for line in text.split("\n"))


def _legend_below(fig: Any, handles: Sequence[Any], labels: Sequence[str], title: str | None,
                  width_in: float) -> tuple[Any, float]:
    """A legend under the axes in as many columns as the longest label allows; returns it
    and the height it needs, inches (the caller adds that to the figure)."""
    longest = max((len(label) for label in labels), default=1) + 4
    columns = max(1, min(len(labels), int(width_in * LEGEND_CHARS_PER_IN) // longest))
    rows = math.ceil(len(labels) / columns)
    legend = fig.legend(handles, labels, loc="outside lower center", ncols=columns,
                        fontsize=8, title=title, title_fontsize=8, frameon=False)
    return legend, 0.2 * rows + (0.25 if title else 0.0) + 0.1


def _horizontal_bars(ax: Any, categories: Sequence[str], series: Mapping[str, Mapping[str, float]],
                     colours: Sequence[str], fmt: str) -> list[Any]:
    """Grouped horizontal bars: one group per category (top to bottom), one bar per series
    in it; the value beside each bar (no two labels share a line).  Returns the handles."""
    n = max(1, len(series))
    height = 0.8 / n
    positions = np.arange(len(categories))
    handles = []
    for k, (label, values) in enumerate(series.items()):
        widths = [values.get(c, np.nan) for c in categories]
        bars = ax.barh(positions - 0.4 + (k + 0.5) * height, widths, height, label=label,
                       color=colours[k])
        ax.bar_label(bars, labels=["" if not np.isfinite(w) else fmt % w for w in widths],
                     fontsize=6.5, padding=2)
        handles.append(bars)
    ax.set_yticks(positions, list(categories))
    ax.set_ylim(len(categories) - 0.5, -0.5)  # the first category on top
    ax.margins(x=0.12)  # room for the value labels at the bar ends
    ax.grid(True, axis="x", alpha=0.3)
    return handles


def _bar_figure(plt: Any, n_bars: int, labels: Sequence[str]) -> tuple[Any, Any, float]:
    """A figure for ``n_bars`` horizontal bars under the category ``labels`` (a wide label
    column takes width from the bars, never the other way round)."""
    label_in = min(3.5, 0.065 * max((len(label) for label in labels), default=4) + 0.3)
    width = COMPARE_WIDTH_IN + label_in
    height = 1.8 + BAR_HEIGHT_IN * n_bars
    fig, ax = plt.subplots(figsize=(width, height), constrained_layout=True)
    return fig, ax, width


def comparison_figure(rows: Sequence[dict[str, Any]]) -> tuple[Any, list[str]] | None:
    """The figure of :func:`plot_comparison` and its configuration labels (None when no
    completed, scored row is left); the caller saves and closes it."""
    scored = scored_rows(rows, "e_a_percent")
    if not scored:
        return None
    configuration = dimensions(scored)
    varying = varying_dimensions(scored, configuration)
    fixed = [d for d in configuration if d not in varying]
    chosen, repeats = latest_rows(
        scored, lambda r: (r["scene"], describe(r, varying)))
    scenes = sorted({r["scene"] for r in scored})
    groups = sorted({describe(r, varying) for r in scored})
    series = {scene: {name: chosen[(scene, name)]["e_a_percent"] for name in groups
                      if (scene, name) in chosen} for scene in scenes}
    plt = pyplot()
    fig, ax, width = _bar_figure(plt, len(groups) * len(scenes), groups)
    handles = _horizontal_bars(ax, groups, series, distinct_colours(len(scenes)), "%.2f")
    ax.set_xlabel("E_A (%, eq. 4.5), lower is better")
    if varying:
        ax.set_ylabel(", ".join(varying))
    notes = [n for n in (shared_context(scored, fixed),) if n]
    if repeats:
        notes.append(f"{repeats} repeated run(s) of a configuration: latest drawn")
    ax.set_title(_wrap("E_A per configuration and scene" + ("\n" + "; ".join(notes)
                                                            if notes else ""), width),
                 fontsize=9)
    # The title says "SYNTHETIC scenes" when all are; otherwise the legend marks each.
    synthetic = {r["scene"] for r in scored if r["synthetic"]}
    names = [f"{s} (SYNTHETIC)" if s in synthetic and len(synthetic) < len(scenes) else s
             for s in scenes]
    legend, extra = _legend_below(fig, handles, names, "scene", width)
    fig.set_figheight(fig.get_figheight() + extra)
    return fig, groups


def plot_comparison(rows: Sequence[dict[str, Any]], path: str | Path | io.BytesIO,
                    dpi: int = 120) -> list[str] | None:
    """Bar chart of E_A (%) per configuration and scene (as thesis Table 4.2): one group of
    horizontal bars per configuration, one bar (colour) per scene, the value beside it.

    A configuration is the combination of law, scheme, optimizer and the swept keys that
    change results (:func:`orientflow.runs.dimensions.dimensions`: the output level does not);
    only the parts that vary between the runs label the groups, the rest is in the title.
    Repeated runs of one configuration and scene draw the latest (said in the title).  The
    figure grows in height with the number of bars, never in width.

    Returns:
        The configuration labels, or None (nothing written) when no completed, scored row
        is left.
    """
    drawn = comparison_figure(rows)
    if drawn is None:
        return None
    fig, groups = drawn
    save_png(pyplot(), fig, path, dpi)
    return groups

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


def _sparse_ticks(values: Sequence[float], axis_in: float) -> list[float]:
    """The swept values to label on a numeric axis ``axis_in`` inches long: each value
    unless it would sit closer than about 0.45 in to the last one labelled."""
    if not values:
        return []
    span = (max(values) - min(values)) or 1.0
    kept = [values[0]]
    for value in values[1:]:
        if (value - kept[-1]) / span * axis_in >= 0.45:
            kept.append(value)
    return kept


def sweep_figure(rows: Sequence[dict[str, Any]], metric: str, key: str
                 ) -> tuple[Any, SweepPlot] | None:
    """The figure of :func:`plot_sweep` and what it drew (None: nothing to draw); the caller
    saves and closes it.  Raises as :func:`plot_sweep`."""
    columns = columns_of(rows) if rows else COLUMNS
    metric = resolve_column(metric, columns)
    key = resolve_column(key, columns)
    if not is_numeric(rows, metric):
        raise ValueError(f"--plot metric {metric!r} is not a number column; choose one of "
                         f"{', '.join(c for c in columns if is_numeric(rows, c))}")
    scored = scored_rows(rows, metric)
    used = [r for r in scored if cell_text(r.get(key, ""))]
    if not used:
        return None
    numeric_x = is_numeric(used, key)
    candidates = [d for d in ("scene", *dimensions(used)) if d != key]
    others = varying_dimensions(used, candidates)
    fixed = [d for d in candidates if d not in others]
    chosen, repeats = latest_rows(
        used, lambda r: (describe(r, others), cell_text(r[key])))
    if numeric_x:
        xs = sorted({r[key] for r in used if not math.isnan(r[key])})
    else:
        xs = sorted({cell_text(r[key]) for r in used})
    drawn = SweepPlot(metric=metric, key=key, x=list(xs))
    for row in sorted(chosen.values(), key=lambda r: (describe(r, others), r["run"])):
        x = row[key] if numeric_x else cell_text(row[key])
        drawn.series.setdefault(describe(row, others), []).append((x, row[metric]))
    labels = sorted(drawn.series)
    colours = distinct_colours(len(labels))
    header = HEADERS.get(metric, metric)
    plt = pyplot()
    if numeric_x:
        width = COMPARE_WIDTH_IN
        fig, ax = plt.subplots(figsize=(width, 4.2), constrained_layout=True)
        handles = []
        for k, label in enumerate(labels):
            points = sorted(drawn.series[label])
            line, = ax.plot([p[0] for p in points], [p[1] for p in points],
                            marker=MARKERS[k % len(MARKERS)], color=colours[k], label=label,
                            linestyle=LINE_STYLES[k % len(LINE_STYLES)])
            handles.append(line)
        ticks = _sparse_ticks(xs, width - 1.5)
        ax.set_xticks(ticks, [cell_text(x) for x in ticks])
        ax.set_xlabel(key)
        ax.set_ylabel(header)
        ax.grid(True, alpha=0.3)
    else:
        fig, ax, width = _bar_figure(plt, len(xs) * len(labels), xs)
        series = {label: dict(drawn.series[label]) for label in labels}
        handles = _horizontal_bars(ax, xs, series, colours, "%.3g")
        ax.set_ylabel(key)
        ax.set_xlabel(header)
    notes = [n for n in (shared_context(used, fixed),) if n]
    if repeats:
        notes.append(f"{repeats} repeated run(s): latest drawn")
    if len(scored) > len(used):
        notes.append(f"{len(scored) - len(used)} run(s) without a {key} left out")
    ax.set_title(_wrap(f"{header} against {key}" + ("\n" + "; ".join(notes) if notes else ""),
                       width), fontsize=9)
    if len(labels) > 1 or others:
        legend, extra = _legend_below(fig, handles, labels,
                                      ", ".join(others) if others else None, width)
        fig.set_figheight(fig.get_figheight() + extra)
    return fig, drawn


def plot_sweep(rows: Sequence[dict[str, Any]], metric: str, key: str,
               path: str | Path | io.BytesIO, dpi: int = 120) -> SweepPlot | None:
    """``metric`` against the swept ``key``: a line per combination of the other varying
    keys (scene included) for a numeric key, grouped horizontal bars for any other key.

    Series differ in colour (:func:`distinct_colours`) and, for lines, in marker and line
    style; the legend is under the axes, in columns; the numeric axis labels the swept
    values that do not crowd each other.

    Args:
        rows: rows of :func:`orientflow.runs.read.collect`.
        metric, key: column names as :func:`orientflow.runs.columns.resolve_column` accepts,
            e.g. ``e_a`` and ``law.lam_a``, or ``solve_s`` and ``scheme``.
        path: the PNG to write (or a binary buffer).

    Returns:
        The :class:`SweepPlot` drawn, or None (nothing written) without a completed row
        with a value of ``metric``.

    Raises:
        ValueError: ``metric`` or ``key`` is not a column, or ``metric`` not a number.
    """
    made = sweep_figure(rows, metric, key)
    if made is None:
        return None
    fig, drawn = made
    save_png(pyplot(), fig, path, dpi)
    return drawn

