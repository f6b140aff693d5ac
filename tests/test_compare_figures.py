"""The comparison figures stay readable from 1 to 24 configurations: no title cut off, no
tick labels or value labels on top of each other, a legend that does not squeeze the axes,
colours that differ.  Checked on matplotlib's tight bounding boxes of the drawn text."""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest

from orientflow import figures
from orientflow.runs import read

SCENES = ("rice_10mm", "lentil_10mm", "rice_15mm", "lentil_15mm")


def _rows(n_configurations: int) -> list[dict]:
    """Completed rows: ``n_configurations`` (scheme x lam_a; a fitted lam_a like 0.1761
    next to 0.1) on the four scenes, with values close enough that labels could collide."""
    schemes = ("semi_lagrangian", "crank_nicolson_linear", "implicit_linear")
    lams = (0.1, 0.1761, 0.2, 0.5, 0.75, 1.0, 1.25, 1.5)
    rows = []
    for n, (scheme, lam) in enumerate(itertools.islice(itertools.product(schemes, lams),
                                                       n_configurations)):
        for m, scene in enumerate(SCENES):
            row = read._blank_row(Path(f"outputs/d/{n}_{m}"))
            row.update(status="completed", scene=scene, law="linear_zeta", scheme=scheme,
                       optimizer="none", synthetic=True, e_a_percent=6.0 + 0.01 * n + m,
                       err=180.0 + n, solve_s=0.5 + 0.01 * m, **{"law.lam_a": lam},
                       swept=("law.lam_a",))
            rows.append(row)
    return rows


def _boxes(texts, renderer):
    return [t.get_window_extent(renderer) for t in texts if t.get_visible() and t.get_text()]


def _overlapping(boxes) -> list[tuple[int, int]]:
    # Shrunk by half a pixel: labels that merely touch are not on top of each other.
    shrunk = [b.expanded(1.0, 1.0).padded(-0.5) for b in boxes]
    return [(i, j) for i, j in itertools.combinations(range(len(shrunk)), 2)
            if shrunk[i].overlaps(shrunk[j])]


def _check_readable(fig) -> None:
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    whole = fig.bbox
    ax = fig.axes[0]
    for axis in (ax.xaxis, ax.yaxis):
        labels = [t for t in axis.get_ticklabels() if t.get_text()]
        assert not _overlapping(_boxes(labels, renderer)), f"{axis.axis_name} tick labels"
    values = _boxes(ax.texts, renderer)
    assert not _overlapping(values), "value labels collide"
    title = ax.title.get_window_extent(renderer)
    assert whole.x0 <= title.x0 and title.x1 <= whole.x1 and title.y1 <= whole.y1, \
        "title clipped"
    for legend in fig.legends:
        box = legend.get_window_extent(renderer)
        assert whole.x0 <= box.x0 and box.x1 <= whole.x1 and whole.y0 <= box.y0
        assert not box.overlaps(ax.get_window_extent(renderer)), "legend over the axes"
    # The axes keep most of the width and a fair height, however long the legend.
    axes_box = ax.get_window_extent(renderer)
    assert axes_box.width >= 0.45 * whole.width and axes_box.height >= 1.2 * fig.dpi


@pytest.mark.parametrize("n", [1, 4, 24])
def test_comparison_figure_is_readable(n):
    fig, groups = figures.comparison_figure(_rows(n))
    try:
        assert len(groups) == n
        _check_readable(fig)
        bars = [patch for patch in fig.axes[0].patches]
        assert len({b.get_facecolor() for b in bars}) == len(SCENES)  # one colour a scene
        assert not any(b.get_hatch() for b in bars)
        width, height = fig.get_size_inches()
        assert width <= 12 and height <= 2.5 + 0.2 * 4 * n  # grows in height only
    finally:
        figures.pyplot().close(fig)


@pytest.mark.parametrize("n", [1, 4, 24])
@pytest.mark.parametrize("key", ["law.lam_a", "scene"])
def test_sweep_figure_is_readable(n, key):
    rows = _rows(n)
    if key == "scene":
        rows = [r for r in rows if r["scheme"] != "implicit_linear"] or rows
    fig, drawn = figures.sweep_figure(rows, "solve_s" if key == "scene" else "e_a", key)
    try:
        _check_readable(fig)
        ax = fig.axes[0]
        if key == "law.lam_a":
            colours = [line.get_color() for line in ax.get_lines()]
            styles = {(line.get_color(), line.get_marker(), line.get_linestyle())
                      for line in ax.get_lines()}
            assert len(set(colours)) == len(colours) == len(drawn.series)
            assert len(styles) == len(drawn.series)
        else:  # one bar per other configuration at every scene, none split by scene
            assert all(len(points) == len(drawn.x) for points in drawn.series.values())
        labels = [t.get_text() for legend in fig.legends for t in legend.get_texts()]
        assert not any("budget" in label for label in labels)
    finally:
        figures.pyplot().close(fig)


def test_distinct_colours_differ():
    for n in (1, 7, 8, 24):
        assert len(set(figures.distinct_colours(n))) == n
