"""Figures: oval geometry, outlet position, titles, and that every figure is written."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import orientflow
from orientflow.figures import scenes as plots
from orientflow.projections import project_2d, traceless_form


@pytest.fixture(scope="module")
def case():
    scene = orientflow.kinematic_hopper(nx=30, ny=40, spacing=4.4, name="small_hopper")
    truth = orientflow.solve(scene, orientflow.LinearZeta(), "implicit", on_failure="mask")
    scene = dataclasses.replace(scene, measurement=traceless_form(project_2d(truth.A)),
                                window=(2, 38, 5, 25))
    solution = orientflow.solve(scene, orientflow.Nadler(), "implicit", on_failure="mask")
    return scene, solution, orientflow.score(solution, scene)


def test_ovals_have_eigenvalue_semi_axes_along_the_eigenvectors():
    angle = np.radians(30.0)
    rotation = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    T = rotation @ np.diag([0.8, 0.2]) @ rotation.T
    polygon = plots._ellipses(T[None], np.array([[10.0, 20.0]]), scale=2.0, n_vertices=73)[0]
    offsets = polygon - [10.0, 20.0]
    radii = np.hypot(*offsets.T)
    assert radii.max() == pytest.approx(1.6, rel=1e-9)  # 2.0 * 0.8
    assert radii.min() == pytest.approx(0.4, rel=1e-3)  # 2.0 * 0.2
    far = offsets[np.argmax(radii)]
    assert np.degrees(np.arctan2(far[1], far[0])) % 180 == pytest.approx(30.0, abs=1e-6)


def test_outlet_comes_from_the_provenance(case):
    scene, _, _ = case
    left, right, y, known = plots._outlet(scene)
    centre = 0.5 * (scene.x[0] + scene.x[-1])
    assert known and (left, right) == pytest.approx((centre - 5.0, centre + 5.0))
    assert y == pytest.approx(scene.y[-1] + 1.712)
    bare = dataclasses.replace(scene, provenance={})
    assert plots._outlet(bare) == (centre, centre, scene.y[-1], False)


def test_synthetic_scenes_say_so_in_titles(case):
    scene, _, _ = case
    assert plots._title(scene, "x") == "small_hopper (SYNTHETIC): x"
    assert plots._title(dataclasses.replace(scene, provenance={}), "x") == "small_hopper: x"


@pytest.mark.parametrize("kind", sorted(plots.PLOTS))
def test_every_figure_is_written(tmp_path, case, kind):
    from matplotlib.image import imread

    scene, solution, scores = case
    path = tmp_path / f"{kind}.png"
    assert plots.PLOTS[kind](scene, solution, scores, path, dpi=60) is True
    image = imread(path)
    assert image.shape[0] > 150 and image.shape[1] > 200
    assert image[..., :3].std() > 0.05  # not a blank canvas


def test_error_maps_need_scores(tmp_path, case):
    scene, solution, _ = case
    assert plots.plot_errors(scene, solution, None, tmp_path / "e.png") is False
    assert not (tmp_path / "e.png").exists()


def _drawn(monkeypatch, kind, scene, solution, scores, tmp_path):
    """The figure ``kind`` draws, before it is closed (and the PNG it writes)."""
    figures = []
    original = plots.save_png

    def keep(plt, fig, path, dpi):
        figures.append(fig)
        fig.savefig(path, dpi=dpi)
        return True

    monkeypatch.setattr(plots, "save_png", keep)
    assert plots.PLOTS[kind](scene, solution, scores, tmp_path / f"{kind}.png", dpi=50)
    monkeypatch.setattr(plots, "save_png", original)
    return figures[0]


@pytest.mark.parametrize("kind", sorted(plots.PLOTS))
def test_titles_name_law_and_scheme_and_legends_stay_off_the_data(monkeypatch, tmp_path,
                                                                  case, kind):
    scene, solution, scores = case
    fig = _drawn(monkeypatch, kind, scene, solution, scores, tmp_path)
    title = fig._suptitle.get_text()
    assert title.startswith("small_hopper (SYNTHETIC)")
    assert "law Nadler(" in title and "scheme implicit" in title.replace("\n", " ")
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    legends = fig.legends + [ax.get_legend() for ax in fig.axes if ax.get_legend()]
    assert legends, "the window and outlet need a legend"
    labels = [t.get_text() for legend in legends for t in legend.get_texts()]
    assert any("analysis window" in label for label in labels)
    for legend in legends:
        box = legend.get_window_extent(renderer)
        for ax in fig.axes:
            if ax.get_label() != "<colorbar>":
                assert not box.overlaps(ax.get_window_extent(renderer)), labels
    assert "symmetry axis" in (legends[0].get_title().get_text() + title)


def test_glyphs_show_both_fields_and_say_how_they_are_subsampled(monkeypatch, tmp_path, case):
    from matplotlib.colors import to_hex

    scene, solution, scores = case
    fig = _drawn(monkeypatch, "glyphs", scene, solution, scores, tmp_path)
    panels = [ax for ax in fig.axes]
    assert [ax.get_title().split("\n")[0] for ax in panels] == [
        "measurement", "model", "overlay"]
    # 30 columns, at most 26 across: every 2nd node; the overlay at most 13: every 3rd.
    assert "every 2nd node in x and y" in panels[0].get_title()
    assert "every 3rd node in x and y" in panels[2].get_title()
    colours = [{to_hex(c) for c in (coll.get_facecolor().tolist() or [])
                + coll.get_edgecolor().tolist()} for coll in panels[2].collections]
    assert plots.MODEL_COLOUR.lower() in colours[0]
    assert plots.MEASUREMENT_COLOUR.lower() in colours[1]


def test_lentil_angles_state_the_symmetry_axis_convention(case):
    scene, _, _ = case
    oblate = dataclasses.replace(scene, r_g=-0.48)
    assert "disc normal (short axis)" in plots.convention(oblate)
    assert "long axis" in plots.convention(scene)


@pytest.mark.parametrize(("nx", "ny"), [(90, 6), (6, 90)])
def test_the_layout_keeps_every_text_on_the_canvas_and_off_the_other_axes(monkeypatch,
                                                                         tmp_path, nx, ny):
    # A scene 15 times wider than tall and one 15 times taller than wide: the extremes the
    # layout's panel bounds are for (a hopper's maps are 1.5, a silo's 3 times taller).
    scene = orientflow.kinematic_hopper(nx=nx, ny=ny, spacing=2.0, name="extreme")
    solution = orientflow.solve(scene, orientflow.Nadler(), on_failure="mask")
    fig = _drawn(monkeypatch, "angles", scene, solution, None, tmp_path)
    renderer = fig.canvas.get_renderer()
    canvas = fig.bbox
    boxes = {ax.get_label() or f"panel {i}": ax.get_tightbbox(renderer)
             for i, ax in enumerate(fig.axes)}
    boxes["title"] = fig._suptitle.get_window_extent(renderer)
    boxes["legend"] = fig.legends[0].get_window_extent(renderer)
    for name, box in boxes.items():
        # One pixel of slack: extents are rounded to pixels when drawn.
        assert (box.x0 >= canvas.x0 - 1 and box.y0 >= canvas.y0 - 1
                and box.x1 <= canvas.x1 + 1 and box.y1 <= canvas.y1 + 1), (name, box, canvas)
    names = sorted(boxes)
    for i, first in enumerate(names):
        for second in names[i + 1:]:
            assert not boxes[first].overlaps(boxes[second]), (first, second)
