"""A run computes each scene's kinematics once: the inlet-fraction estimate, the fit, the
final solve and the law-range check of a flow law all march with the same (issue 23)."""

from __future__ import annotations

import dataclasses

import orientflow
from orientflow.fitting.inlet import has_lifted_inlet, relift
from orientflow.projections import project_2d, traceless_form
from orientflow.schemes import numpy_march


def test_a_run_computes_each_scene_kinematics_once(tmp_path, monkeypatch):
    """A fit of a flow law (which reads the velocity gradient) to a measured scene whose
    inlet fraction is estimated before and after the fit: every solve of the run, and the
    law-range check, take the kinematics the workflow computed once."""
    from orientflow import app
    from orientflow.experiment.run import RunContext
    from orientflow.experiment.workflows import solve_and_score
    from orientflow.scenes.io import save_scene

    # A 16 x 22 hopper keeps the run at about a second of CPU.
    scene = orientflow.kinematic_hopper(nx=16, ny=22, spacing=8.0, name="tiny_hopper")
    truth = orientflow.solve(scene, orientflow.Nadler(), "implicit", on_failure="mask")
    scene = relift(dataclasses.replace(
        scene, measurement=traceless_form(project_2d(truth.A))), 0.5)
    assert has_lifted_inlet(scene)
    path = save_scene(scene, tmp_path / "tiny_hopper.h5")

    calls = []
    original = numpy_march.kinematics_of

    def counting(*args, **kwargs):
        calls.append(1)
        return original(*args, **kwargs)

    monkeypatch.setattr(numpy_march, "kinematics_of", counting)
    # The workflow itself, without the app's Hydra start and files (the app only hands it
    # the config).
    cfg, _ = app.compose_config(["scene=file", f"scene.names=[{path}]", "law=flow_type",
                                 "optimizer=nelder_mead", "optimizer.budget=3",
                                 "fit.uncertainty=false", "inlet.fraction=fit",
                                 "output=minimal"])
    outcome = solve_and_score.run(cfg, RunContext(output_dir=tmp_path,
                                                  config=app.validate(cfg)))
    assert outcome.fit is not None and outcome.scenes[0].law_range
    assert "fraction_estimated_by" in outcome.scenes[0].scene.provenance["inlet_lift"]
    assert len(calls) == 1
