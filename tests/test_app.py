"""The Hydra app through the compose API: what a run computes and writes, and bad input."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hydra.errors import MissingConfigException

import orientflow
from orientflow import artifacts
from orientflow.app import ConfigError, RunFailed, compose_config, run
from orientflow.experiment.build import build_law, build_scheme, load_scenes
from orientflow.experiment.run import workflow_names


def test_default_run_scores_rice_10mm_with_nadler_like_a_direct_solve(tmp_path):
    cfg, choices = compose_config()
    assert choices == {"scene": "rice_10mm", "law": "nadler", "scheme": "semi_lagrangian",
                       "gradient": "auto", "optimizer": "none", "output": "standard",
                       "closure": "quadratic"}
    path = run(cfg, tmp_path, choices)
    summary = artifacts.read_summary(path)
    assert summary["attrs"]["status"] == "completed"
    assert summary["attrs"]["error"] == ""
    assert summary["attrs"]["choice_law"] == "nadler"
    assert summary["attrs"]["output_level"] == "maps"
    (scene,) = summary["scenes"]
    assert scene["name"] == "rice_10mm"
    assert scene["provenance"]["synthetic"] is True

    # The app estimates the inlet's out-of-plane fraction for the law first (inlet.fraction).
    from orientflow.experiment.build import build_scheme, solve_options
    from orientflow.fitting.inlet import prepare_inlets

    options = solve_options(cfg, build_scheme(cfg.scheme))
    direct_scene = prepare_inlets([orientflow.load_scene("rice_10mm")], orientflow.Nadler(),
                                  options, "fit")[0]
    assert scene["provenance"]["inlet_lift"]["fraction"] == direct_scene.provenance[
        "inlet_lift"]["fraction"]
    direct = orientflow.score(orientflow.solve(direct_scene, orientflow.Nadler(), **options),
                              direct_scene)
    assert scene["scores"]["err"] == pytest.approx(direct.err, rel=1e-12)
    assert scene["scores"]["e_a"] == pytest.approx(direct.e_a, rel=1e-12)
    # 3286 window nodes less the 31 that take over 5 % of their value from the dead zones
    # beside the outlet (the dependence rule, docs/model.md section 3.2).
    assert scene["scores"]["n_nodes"] == direct.n_nodes == 3255
    assert scene["diagnostics"]["scheme"] == "semi_lagrangian"
    assert scene["diagnostics"]["non_realisable_nodes"] == 0
    assert scene["diagnostics"]["newton_failures"] == 0
    assert summary["timings"]["total_s"] >= summary["timings"]["solve_s"] > 0
    # Standard output: maps but no 3D fields, and the cheap principal-angle figure.
    arrays = artifacts.read_arrays(path, "rice_10mm")
    assert "A" not in arrays
    assert arrays["theta_model"].shape == (119, 78)
    np.testing.assert_allclose(np.nanmean(arrays["e_a_map"]), direct.e_a, rtol=1e-12)
    assert summary["attrs"]["plots"] == ["rice_10mm_angles.png"]
    assert (tmp_path / "rice_10mm_angles.png").stat().st_size > 20_000
    assert "law:\n  _target_: orientflow.laws.Nadler" in summary["attrs"]["config_yaml"]


@pytest.mark.slow
def test_override_run_writes_fields_and_reports_the_eq_3_20_violation(tmp_path):
    # inlet.fraction=keep: the inlet's estimation (a dozen Crank-Nicolson solves) is tested
    # on the default run above.
    cfg, choices = compose_config(["law=linear_zeta", "scheme=crank_nicolson",
                                   "output=full", "output.plots=[]", "inlet.fraction=keep"])
    path = run(cfg, tmp_path, choices)
    summary = artifacts.read_summary(path)
    assert summary["law"]["parameters"] == {"lam_a": 0.17609, "lam_b": 2.1336,
                                            "psi_a": -1.1723, "psi_b": -1.4416,
                                            "psi_c": 1.3951}
    diagnostics = summary["scenes"][0]["diagnostics"]
    assert diagnostics["scheme"] == "crank_nicolson"
    # Table 4.1's law gives |lam| > 1 for rice at low ordering (docs/model.md section 2).
    assert diagnostics["law_lam_max"] > 1.0
    assert diagnostics["law_expectation_violated"] is True
    assert any("eq. 3.20" in w for w in summary["attrs"]["warnings"])
    A = artifacts.read_arrays(path, 0, ["A"])["A"]
    assert A.shape == (119, 78, 3, 3)
    np.testing.assert_allclose(np.trace(A, axis1=-2, axis2=-1), 1.0, atol=1e-12)


@pytest.mark.slow
def test_multi_scene_run_records_every_scene(tmp_path):
    # inlet.fraction=keep: estimating each scene's inlet (a dozen solves each) is tested on
    # the default run above.
    cfg, choices = compose_config(["scene=thesis", "output=minimal", "inlet.fraction=keep"])
    path = run(cfg, tmp_path, choices)
    summary = artifacts.read_summary(path)
    names = [s["name"] for s in summary["scenes"]]
    assert names == ["rice_10mm", "rice_15mm", "lentil_10mm", "lentil_15mm"]
    assert summary["attrs"]["scene_label"] == "thesis"
    assert all(0.0 < s["scores"]["e_a"] < 1.0 for s in summary["scenes"])
    assert artifacts.read_arrays(path, "lentil_15mm") == {}  # minimal: scalars only
    assert summary["attrs"]["plots"] == [] and list(tmp_path.glob("*.png")) == []


def test_scene_without_measurement_is_solved_not_scored(tmp_path):
    cfg, choices = compose_config(["+experiment=quick"])
    summary = artifacts.read_summary(run(cfg, tmp_path, choices))
    (scene,) = summary["scenes"]
    assert scene["solved"] is True and scene["scored"] is False
    assert scene["scores"] is None
    assert scene["shape"] == [60, 40]


def test_fit_writes_history_and_solves_with_the_best_law(tmp_path):
    # inlet.fraction=keep: the default would re-estimate the inlet's f for the fitted law
    # before the final solve, and that solve's Err would no longer be the fit's value.
    cfg, choices = compose_config(["law=linear_zeta", "optimizer=nelder_mead",
                                   "optimizer.budget=6", "fit.free=[lam_a]",
                                   "output=minimal", "inlet.fraction=keep",
                                   "fit.uncertainty=false"])  # tested in test_uncertainty.py
    path = run(cfg, tmp_path, choices)
    summary = artifacts.read_summary(path)
    fit = summary["fit"]
    assert fit["n_evaluations"] == 6
    assert fit["free_parameters"] == ["lam_a"]
    assert summary["law"]["parameters"] == fit["best_parameters"]
    import h5py

    with h5py.File(path) as h5:
        objective = h5["fit/history/objective"][()]
        parameters = h5["fit/history/parameters"][()]
    assert objective.shape == (6,) and parameters.shape == (6, 5)
    assert fit["best_value"] == pytest.approx(objective.min())
    best = parameters[np.argmin(objective)]
    assert fit["best_parameters"]["lam_a"] == pytest.approx(best[0])
    # The final solve uses the fitted law, so its Err is the fit's best value.
    assert summary["scenes"][0]["scores"]["err"] == pytest.approx(fit["best_value"], rel=1e-9)


def test_every_law_and_scheme_yaml_builds():
    from pathlib import Path

    from orientflow.conf import __file__ as conf_init

    root = Path(conf_init).parent
    for yaml in sorted((root / "law").glob("*.yaml")):
        cfg, _ = compose_config([f"law={yaml.stem}"])
        assert isinstance(build_law(cfg.law), orientflow.Law)
    built = set()
    for yaml in sorted((root / "scheme").glob("*.yaml")):
        cfg, _ = compose_config([f"scheme={yaml.stem}"])
        built.add(build_scheme(cfg.scheme).name)
    assert built == set(orientflow.SCHEMES)


def _failed(tmp_path, overrides, expected):
    cfg, choices = compose_config(overrides)
    with pytest.raises(RunFailed, match=re.escape(expected)) as raised:
        run(cfg, tmp_path, choices)
    summary = artifacts.read_summary(tmp_path / artifacts.RESULT_NAME)
    assert summary["attrs"]["status"] == "failed"
    assert expected in summary["attrs"]["error"]
    assert "\n" not in str(raised.value)
    assert summary["attrs"]["traceback"].startswith("Traceback (most recent call last)")
    return summary


def test_out_of_bounds_parameter_fails_with_one_sentence(tmp_path):
    summary = _failed(tmp_path, ["law=linear_zeta", "law.lam_a=99"],
                      "parameter lam_a=99.0 is outside its bounds [-5.0, 5.0]")
    assert summary["scenes"] == []


def test_wrong_type_fails_naming_the_key(tmp_path):
    _failed(tmp_path, ["law=linear_zeta", "law.psi_c=high"], "law.psi_c must be a number")


def test_unreadable_scene_file_fails_naming_the_file(tmp_path):
    bad = tmp_path / "broken.h5"
    bad.write_bytes(b"not an HDF5 file at all")
    _failed(tmp_path / "run", ["scene=file", f"scene.names=[{bad}]"],
            f"scene '{bad}' cannot be loaded")


def test_solver_failure_under_raise_is_a_failed_run(tmp_path):
    summary = _failed(tmp_path, ["scheme=explicit", "solve.on_failure=raise",
                                 "scene=lentil_10mm", "solve.divergence_bound=0.5"],
                      "scheme 'explicit' failed")
    assert summary["attrs"]["error_type"] == "SolverError"


def test_unknown_law_and_unknown_key_are_config_errors():
    with pytest.raises(MissingConfigException, match="Could not find 'law/nope'"):
        compose_config(["law=nope"])
    # Not Hydra's "use +law.lam_z": the chosen law's keys (issue 27's hint).
    with pytest.raises(ConfigError, match="law=linear_zeta has no key 'lam_z'; its keys are "
                                          "lam_a, lam_b, psi_a, psi_b, psi_c"):
        compose_config(["law=linear_zeta", "law.lam_z=1"])


def test_building_blocks_reject_bad_values():
    cfg, _ = compose_config(["scene=file", "scene.names=[]"])
    with pytest.raises(ConfigError, match="scene.names is empty"):
        load_scenes(cfg.scene)
    cfg, _ = compose_config(["scene=file", "scene.names=[rice_10mm,rice_10mm]"])
    with pytest.raises(ConfigError, match="same scene twice"):
        load_scenes(cfg.scene)
    cfg, _ = compose_config(["law=nadler", "law._target_=orientflow.Scene"])
    with pytest.raises(ConfigError, match=r"law._target_ orientflow.Scene is not a subclass"):
        build_law(cfg.law)
    assert {"solve_and_score", "thesis", "homogeneous_start"} <= set(workflow_names())


@pytest.mark.parametrize("name", ["no_such_workflow", "../app", "Thesis"])
def test_an_unknown_workflow_is_one_sentence_listing_the_modules(tmp_path, name):
    cfg, choices = compose_config(["output=minimal"])
    cfg.workflow = name
    with pytest.raises(RunFailed) as caught:
        run(cfg, tmp_path / "run", choices)
    message = str(caught.value)
    assert f"workflow {name!r} is unknown" in message and "\n" not in message
    assert all(module in message for module in ("solve_and_score", "thesis",
                                                 "homogeneous_start"))
    assert artifacts.read_summary(tmp_path / "run" / "result.h5")["attrs"]["status"] == "failed"


def _readme_commands(program):
    """Argument lists of the README's indented ``.venv/bin/<program>`` command lines."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    text = re.sub(r"\\\n\s*", " ", text)  # join continued lines
    return [line.split()[1:] for line in text.splitlines()
            if line.strip().startswith(f".venv/bin/{program} ")
            or line.strip() == f".venv/bin/{program}"]


@pytest.mark.slow
def test_readme_orientflow_commands_compose():
    commands = _readme_commands("orientflow")
    assert len(commands) >= 6
    for args in commands:
        # The cluster launcher is not installed here; my_law is the README's own example.
        if any("submitit" in a or "my_law" in a for a in args):
            continue
        # A sweep's first value stands for all of them.
        overrides = [a.split(",")[0] if "=" in a and "[" not in a else a
                     for a in args if a != "-m"]
        cfg, _ = compose_config(overrides)
        build_law(cfg.law)
        build_scheme(cfg.scheme)


def test_readme_compare_commands_parse():
    from orientflow.compare import build_parser

    commands = _readme_commands("orientflow-compare")
    assert len(commands) >= 2
    for args in commands:
        assert build_parser().parse_args(args).paths == ["outputs"]


def test_fitting_what_cannot_be_fitted_fails_clearly(tmp_path):
    _failed(tmp_path / "a", ["optimizer=nelder_mead"],
            "law Nadler has no free parameters to fit")
    _failed(tmp_path / "b", ["+experiment=quick", "law=linear_zeta", "optimizer=nelder_mead"],
            "no scene of the run has a measurement to fit against")


def test_result_records_the_commit_the_run_started_from(tmp_path, monkeypatch):
    """A commit made while a long run works must not be recorded as the run's code."""
    current = {"commit": ("a" * 40, False)}
    monkeypatch.setattr(artifacts.record, "git_commit", lambda root=None: current["commit"])
    write_result = artifacts.write_result

    def commit_then_write(*args, **kwargs):
        current["commit"] = ("b" * 40, True)  # someone commits before the run finishes
        return write_result(*args, **kwargs)

    monkeypatch.setattr(artifacts, "write_result", commit_then_write)
    cfg, choices = compose_config(["output=minimal", "inlet.fraction=0.3333333333333333"])
    summary = artifacts.read_summary(run(cfg, tmp_path, choices))
    assert summary["attrs"]["git_commit"] == "a" * 40
    assert summary["attrs"]["git_dirty"] is False
