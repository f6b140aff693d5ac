"""Axisymmetric scenes through the workflow: packaged silos, a multirun over both geometries,
orientflow-compare's geometry column, and a fit on a silo."""

from __future__ import annotations

import inprocess
import numpy as np
import pytest

import orientflow as of
from orientflow import artifacts, compare
from orientflow.app import compose_config, run
from orientflow.scenes.io import AXISYMMETRIC_SCENES, describe
from orientflow.scenes.silo import SILO_WINDOW
from orientflow.synthetic.generate_axisymmetric import AXISYMMETRIC_SPECS, packaged_silo


@pytest.mark.parametrize("name", AXISYMMETRIC_SCENES)
def test_packaged_silo_contents(name):
    scene = of.load_scene(name)
    assert scene.geometry == "axisymmetric" and scene.x[0] == 0.0
    assert scene.shape == (119, 39) and scene.window == SILO_WINDOW
    assert scene.measurement is not None and scene.grad_exact is None  # noisy velocity
    assert scene.provenance["synthetic"] and "inlet_lift" in scene.provenance
    grain, diameter, _ = AXISYMMETRIC_SPECS[name]
    assert scene.provenance["orifice_diameter_mm"] == diameter and grain in scene.name
    assert "geometry: axisymmetric silo of radius 65.06 mm" in describe(name)
    solution = of.solve(scene, of.Nadler(), "semi_lagrangian", on_failure="mask")
    assert solution.diagnostics.space == "planar"
    assert solution.diagnostics.non_realisable_nodes == 0
    assert of.score(solution, scene).e_a < 0.3


def test_regenerating_a_silo_gives_the_shipped_file():
    name = "silo_lentil_15mm"
    shipped, fresh = of.load_scene(name), packaged_silo(name)
    # Not bit for bit: the generator evaluates exp, sqrt and trigonometric functions whose
    # last bits differ between libm builds (u differed by 1.8e-15 mm/s in 131 of 4641 nodes
    # on another machine).  Geometry, velocity and inlet are analytic: 1e-12 is a thousand
    # times such rounding.  The measurement holds a Newton-solved truth, which a change in
    # the last bit of its input can move by up to the solver's tolerance (~1e-9; as in
    # test_scenes_packaged.py), far below the noise of 2e-2 it carries.
    for key in ("x", "y", "u", "v", "A_inlet"):
        np.testing.assert_allclose(getattr(fresh, key), getattr(shipped, key), rtol=0,
                                   atol=1e-12, err_msg=key)
    np.testing.assert_allclose(fresh.measurement, shipped.measurement, rtol=0, atol=1e-6)
    assert fresh.geometry == shipped.geometry and fresh.window == shipped.window


@pytest.mark.slow
def test_multirun_over_both_geometries_and_compare_lists_them(tmp_path):
    # The command's main in this process (tests/inprocess.py; tests/test_app_cli.py runs
    # the console script): Hydra's basic launcher runs the four jobs here too.
    # inlet.fraction=keep: the inlet's estimation (a dozen solves a job) is not what is tested.
    result = inprocess.orientflow(["-m", "scene=rice_10mm,silo_rice_10mm",
                                   "law=nadler,linear_zeta", "output=minimal",
                                   "inlet.fraction=keep"], tmp_path)
    assert result.returncode == 0, result.stderr
    rows = compare.collect([tmp_path / "outputs"])
    assert sorted((r["scene"], r["geometry"], r["law"]) for r in rows) == [
        ("rice_10mm", "planar", "linear_zeta"), ("rice_10mm", "planar", "nadler"),
        ("silo_rice_10mm", "axisymmetric", "linear_zeta"),
        ("silo_rice_10mm", "axisymmetric", "nadler")]
    assert all(r["status"] == "completed" and np.isfinite(r["e_a_percent"]) for r in rows)
    assert "axisymmetric" in compare.to_text(rows)


@pytest.mark.slow
def test_fit_on_a_silo_runs_unchanged(tmp_path):
    cfg, choices = compose_config(["scene=silo_rice_15mm", "law=linear_zeta",
                                   "optimizer=nelder_mead", "optimizer.budget=12",
                                   "fit.free=[lam_a,lam_b]", "output=minimal",
                                   "inlet.fraction=keep"])  # as in the multirun above
    path = run(cfg, tmp_path, choices)
    summary = artifacts.read_summary(path)
    assert summary["attrs"]["status"] == "completed"
    assert summary["scenes"][0]["geometry"] == "axisymmetric"
    assert summary["fit"]["n_evaluations"] >= 12
    assert set(summary["fit"]["best_parameters"]) >= {"lam_a", "lam_b"}
    assert np.isfinite(summary["scenes"][0]["scores"]["e_a"])


def test_truth_law_with_the_truth_inlet_reaches_the_noise_floor_of_a_silo():
    """The whole chain (noisy velocity smoothed on the mirrored grid, axisymmetric projection,
    hoop rate, march) reproduces the generator's fine-grid truth to its measurement noise."""
    import dataclasses

    from orientflow.synthetic.generate import GRAINS
    from orientflow.synthetic.generate_axisymmetric import silo_scene, truth_law

    packaged = of.load_scene("silo_rice_10mm")
    truth_inlet = dataclasses.replace(packaged, A_inlet=silo_scene(GRAINS["rice"], 10.0).A_inlet)
    e_a = {type(law).__name__: of.score(of.solve(truth_inlet, law, "semi_lagrangian",
                                                 on_failure="mask"), truth_inlet).e_a
           for law in (truth_law(), of.Nadler())}
    assert e_a["SceneTruth"] < 0.035 and e_a["Nadler"] > 2 * e_a["SceneTruth"], e_a
