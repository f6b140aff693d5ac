"""The layout of a scene figure: a title over a row of equal-aspect map panels, each with
its axis labels, a colour bar for the row or one per panel (or none), and a legend under
the row, sized from the panels' data aspect ratio and the measured extents of their texts.

matplotlib's constrained layout finds such margins by laying out every artist of the
figure (ticks made, every text measured, twice), then the figure is drawn: 40 % of a map
figure's drawing (docs/speed.md).  Here the margins are the sums of what sits beside each
panel (tick marks, tick labels, axis labels, the bar and its labels), each text measured
once with the renderer's font metrics (the ones the drawing uses), before any tick is
made.

Sizes are in inches; text sizes in points (1/72 inch).
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

# A map panel is PANEL_WIDTH_IN wide, its height follows its data's aspect ratio, within
# these bounds: a tall silo gets a narrower panel, a wide one a wider panel.
PANEL_WIDTH_IN = 3.6
PANEL_HEIGHT_IN = (1.2, 8.0)
PANEL_WIDTH_BOUNDS_IN = (1.0, 8.0)
# The colour bar: its width, its gap to the panel, its height as a share of the panel's
# (at least BAR_MIN_HEIGHT_IN, so that its ticks and label stay apart on a wide scene).
BAR_WIDTH_IN, BAR_GAP_IN, BAR_SHRINK, BAR_MIN_HEIGHT_IN = 0.2, 0.2, 0.8, 1.6
# Blank space at the figure's edges and between the blocks of a row.
EDGE_IN, SPACING_IN = 0.1, 0.3
POINT_IN = 1.0 / 72.0


def panel_size(aspect: float) -> tuple[float, float]:
    """``(width, height)`` of a map panel whose data is ``aspect`` times as tall as wide."""
    width = PANEL_WIDTH_IN
    height = width * aspect
    low, high = PANEL_HEIGHT_IN
    if height > high:
        width = high / aspect
    elif height < low:
        width = low / aspect
    width = min(max(width, PANEL_WIDTH_BOUNDS_IN[0]), PANEL_WIDTH_BOUNDS_IN[1])
    return width, width * aspect


def data_aspect(ax: Any) -> float:
    """How many times taller than wide the data limits of ``ax`` are (equal axis scales)."""
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    return abs(y1 - y0) / abs(x1 - x0)


def _rc(key: str) -> Any:
    import matplotlib

    params: Any = matplotlib.rcParams  # typed by literal keys; these are built from parts
    return params[key]


class Measure:
    """Text extents in inches with ``fig``'s renderer."""

    def __init__(self, fig: Any) -> None:
        self.renderer = fig.canvas.get_renderer()
        self.dpi = fig.dpi

    def text(self, text: Any) -> tuple[float, float]:
        """``(width, height)`` of a matplotlib ``Text`` as drawn (rotation, lines); zero
        for an empty or invisible one."""
        if not text.get_visible() or not text.get_text():
            return 0.0, 0.0
        box = text.get_window_extent(self.renderer)
        return box.width / self.dpi, box.height / self.dpi

    def string(self, string: str, size: Any) -> tuple[float, float]:
        """``(width, height)`` of one line ``string`` at font ``size``."""
        from matplotlib.font_manager import FontProperties

        width, height, _ = self.renderer.get_text_width_height_descent(
            string, FontProperties(size=size), ismath=string.startswith("$"))
        return width / self.dpi, height / self.dpi

    def tick_labels(self, axis: Any) -> tuple[float, float]:
        """``(widest, tallest)`` major tick label of ``axis`` (a matplotlib ``Axis``) in its
        current view, measured before the ticks are made (0 if it shows none)."""
        sides = ("labelleft", "labelright") if axis.axis_name == "y" else ("labelbottom",
                                                                         "labeltop")
        shown = axis.get_tick_params()
        if not any(shown.get(side, side in ("labelleft", "labelbottom")) for side in sides):
            return 0.0, 0.0
        low, high = sorted(axis.get_view_interval())
        slack = 1e-9 * max(abs(low), abs(high), 1.0)
        locations = [v for v in axis.get_major_locator()() if low - slack <= v <= high + slack]
        labels = axis.get_major_formatter().format_ticks(locations)
        size = _rc(f"{axis.axis_name}tick.labelsize")
        extents = [self.string(label, size) for label in labels if label]
        if not extents:
            return 0.0, 0.0
        # A line of text is at least as tall as "lp" (matplotlib's text layout).
        return (max(w for w, _ in extents),
                max(self.string("lp", size)[1], *(h for _, h in extents)))


def _tick_space(axis_name: str) -> float:
    """Tick length plus its gap to the label, inches."""
    return (_rc(f"{axis_name}tick.major.size") + _rc(f"{axis_name}tick.major.pad")) * POINT_IN


@dataclass
class _Panel:
    ax: Any
    bar: Any | None
    left: float      # y tick labels and y label, left of the panel
    slot: float      # the panel, or its title or x label when wider
    bottom: float    # x tick labels and x label, under the panel
    top: float       # the title over the panel
    overhang: float  # half the widest x tick label, past the panel's right edge
    y_label_at: float  # the y label's and x label's distance from the panel, inches
    x_label_at: float
    x: float = 0.0     # the panel's left edge and its bar's from the figure's, inches
    bar_x: float = 0.0
    bar_label_at: float = 0.0


def _label_gap(label: Any) -> float:
    return _rc("axes.labelpad") * POINT_IN if label.get_text() else 0.0


def _panel(measure: Measure, ax: Any, width: float) -> _Panel:
    y_label_at = measure.tick_labels(ax.yaxis)[0] + _tick_space("y") + _label_gap(ax.yaxis.label)
    x_tick_width, x_tick_height = measure.tick_labels(ax.xaxis)
    x_label_at = _tick_space("x") + x_tick_height + _label_gap(ax.xaxis.label)
    label_width, label_height = measure.text(ax.xaxis.label)
    title_width, title_height = measure.text(ax.title)
    # Annotations near an edge (the outlet's label on the axis of a silo) may reach past it.
    box = ax.get_window_extent(measure.renderer)
    notes = [text.get_window_extent(measure.renderer) for text in ax.texts
             if text.get_visible() and text.get_text()]
    left_note = max((box.x0 - note.x0 for note in notes), default=0.0) / measure.dpi
    right_note = max((note.x1 - box.x1 for note in notes), default=0.0) / measure.dpi
    return _Panel(ax, None, max(y_label_at + measure.text(ax.yaxis.label)[0], left_note),
                  max(width, title_width, label_width), x_label_at + label_height,
                  title_height + _rc("axes.titlepad") * POINT_IN,
                  max(0.5 * x_tick_width, right_note), y_label_at, x_label_at)


def _fit_bar_label(measure: Measure, bar: Any, height: float) -> tuple[float, float]:
    """Wrap the label of colour bar ``bar`` into lines no longer than ``height``;
    ``(width right of the bar, the label's distance from the bar)``."""
    label = bar.yaxis.label
    text = label.get_text().replace("\n", " ")
    length = measure.string(text, label.get_size())[0] if text else 0.0
    if length > height:
        lines = math.ceil(length / height)
        label.set_text("\n".join(textwrap.wrap(text, math.ceil(len(text) / lines) + 2)))
    label_at = measure.tick_labels(bar.yaxis)[0] + _tick_space("y") + _label_gap(label)
    return label_at + measure.text(label)[0], label_at


@dataclass
class RowLayout:
    """The horizontal layout of a row of panels (:func:`row_layout`): the figure's width,
    the characters a line of text at a size may hold, and what :func:`place` needs."""

    width: float
    panels: list[_Panel]
    panel_size: tuple[float, float]
    bar_height: float
    shared_bar: Any | None
    shared_bar_x: float
    shared_bar_label_at: float
    measure: Measure

    def characters(self, sample: str, size: float) -> int:
        """How many characters of text like ``sample`` at ``size`` points fit on a line of
        the figure's width (less its edges)."""
        sample_width = self.measure.string(sample, size)[0]
        per_inch = len(sample) / max(sample_width, 1e-9)
        return max(20, int((self.width - 2 * EDGE_IN) * per_inch * 0.97))


def row_layout(fig: Any, axes: Sequence[Any], bars: Sequence[Any], *,
               bar_per_panel: bool) -> RowLayout:
    """Measure a row of map panels ``axes`` (equal aspect, their content, limits, titles
    and labels set) and their colour bars ``bars`` (one per panel with ``bar_per_panel``,
    else at most one for the row), and resize the figure to the row's width.

    The panels are sized from the first panel's data aspect ratio (:func:`panel_size`);
    the height is settled by :func:`place`.
    """
    width, height = panel_size(data_aspect(axes[0]))
    bar_height = max(BAR_SHRINK * height, BAR_MIN_HEIGHT_IN) if bars else 0.0
    # Ticks are chosen from each axis's length: give the axes their final size first.
    provisional = (2 * len(axes) + 2) * (width + 2.0), max(height, bar_height) + 4.0
    fig.set_size_inches(*provisional)
    for ax in axes:
        ax.set_position([0.0, 0.0, width / provisional[0], height / provisional[1]])
    for bar in bars:
        bar.set_position([0.0, 0.0, BAR_WIDTH_IN / provisional[0],
                          bar_height / provisional[1]])
    measure = Measure(fig)
    panels = [_panel(measure, ax, width) for ax in axes]
    bar_right = [_fit_bar_label(measure, bar, bar_height) for bar in bars]
    # One walk from left to right: each panel's y labels, the panel (centred in its slot),
    # its bar or the overhang of its last x tick label, the spacing to the next panel.
    x = EDGE_IN
    for index, panel in enumerate(panels):
        if index:
            x += SPACING_IN
        x += panel.left
        panel.x = x + 0.5 * (panel.slot - width)
        x += panel.slot
        if bar_per_panel and bars:
            panel.bar, panel.bar_label_at = bars[index], bar_right[index][1]
            panel.bar_x = x + max(BAR_GAP_IN, panel.overhang)
            x = panel.bar_x + BAR_WIDTH_IN + bar_right[index][0]
        else:
            x += panel.overhang
    shared = bars[0] if bars and not bar_per_panel else None
    shared_x = shared_label_at = 0.0
    if shared is not None:
        shared_x = x + max(BAR_GAP_IN - panels[-1].overhang, 0.0)
        shared_label_at = bar_right[0][1]
        x = shared_x + BAR_WIDTH_IN + bar_right[0][0]
    total = x + EDGE_IN
    fig.set_size_inches(total, provisional[1])
    return RowLayout(total, panels, (width, height), bar_height, shared, shared_x,
                     shared_label_at, measure)


def place(fig: Any, row: RowLayout, title: Any | None, legend: Any | None) -> None:
    """Set the figure's height and every position: ``title`` (the figure's suptitle,
    anchored at its top centre) over the panels' titles, the row, the panels' x labels,
    then ``legend`` (a figure legend, anchored at its bottom centre) at the bottom.

    The axis labels are placed from the measured tick labels, so that matplotlib need not
    measure the ticks again when it draws (its automatic label positions do; so do its
    automatic title positions: give the panels' titles ``y=1.0``)."""
    width, height = row.panel_size
    title_height = row.measure.text(title)[1] if title is not None else 0.0
    legend_height = 0.0
    if legend is not None:
        legend_height = legend.get_window_extent(row.measure.renderer).height / fig.dpi
    top = EDGE_IN + title_height + (SPACING_IN / 2 if title_height else 0.0)
    top += max(panel.top for panel in row.panels)
    row_height = max(height, row.bar_height)
    bottom = max(panel.bottom for panel in row.panels)
    bottom += (SPACING_IN / 2 + legend_height if legend_height else 0.0) + EDGE_IN
    total = top + row_height + bottom
    fig.set_size_inches(row.width, total)

    def rect(left: float, low: float, w: float, h: float) -> list[float]:
        return [left / row.width, low / total, w / row.width, h / total]

    panel_low = bottom + 0.5 * (row_height - height)
    bar_low = bottom + 0.5 * (row_height - row.bar_height)
    for panel in row.panels:
        panel.ax.set_position(rect(panel.x, panel_low, width, height))
        panel.ax.yaxis.set_label_coords(-panel.y_label_at / width, 0.5)
        panel.ax.xaxis.set_label_coords(0.5, -panel.x_label_at / height)
        if panel.bar is not None:
            _place_bar(panel.bar, rect(panel.bar_x, bar_low, BAR_WIDTH_IN, row.bar_height),
                       panel.bar_label_at)
    if row.shared_bar is not None:
        _place_bar(row.shared_bar, rect(row.shared_bar_x, bar_low, BAR_WIDTH_IN,
                                        row.bar_height), row.shared_bar_label_at)
    if title is not None:
        title.set_position((0.5, 1.0 - EDGE_IN / total))
        title.set_verticalalignment("top")
    if legend is not None:
        legend.set_bbox_to_anchor((0.5, EDGE_IN / total), transform=fig.transFigure)


def _place_bar(bar: Any, position: list[float], label_at: float) -> None:
    bar.set_position(position)
    bar.yaxis.set_label_coords(1.0 + label_at / BAR_WIDTH_IN, 0.5)
