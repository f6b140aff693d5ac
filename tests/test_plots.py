"""Figures: oval geometry, outlet position, titles, and that every figure is written."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import orientflow
from orientflow import plots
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
