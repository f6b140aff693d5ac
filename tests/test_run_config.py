"""The run's typed config: one default per key, and the checked sections reach the workflows.

Bad values and ``+`` typos of each section are refused in one sentence by
``tests/test_overrides.py``; here: the YAML and the dataclasses state the same defaults, and
what the app validated is what a workflow's helpers read.
"""

from __future__ import annotations

import dataclasses

from orientflow import app
from orientflow.experiment import build
from orientflow.experiment.config import InletConfig, RunConfig, ScoreConfig
from orientflow.experiment.run import RunContext


def test_conf_yaml_states_the_dataclasses_defaults():
    """conf/config.yaml (and the default output group) restate each section's defaults for
    readers: they must be the dataclasses' own, or a key would have two defaults."""
    cfg, _ = app.compose_config([])
    checked = app.validate(cfg)
    assert isinstance(checked, RunConfig)
    for section in dataclasses.fields(RunConfig):
        assert getattr(checked, section.name) == getattr(RunConfig(), section.name), section.name


def test_the_checked_sections_are_what_the_workflow_helpers_read(tmp_path):
    cfg, _ = app.compose_config(["score.representation=Q", "inlet.fraction=0.25",
                                 "fit.objective=e_a", "checks.seed=7"])
    checked = app.validate(cfg)
    assert checked.inlet == InletConfig(fraction=0.25)
    assert checked.checks.seed == 7
    options = build.fit_options(checked)
    assert options["representation"] == "Q" and options["objective"] == "e_a"
    # A workflow run outside the app gets every section's defaults.
    assert RunContext(output_dir=tmp_path).config.score == ScoreConfig()


def _count_validations(monkeypatch) -> list[int]:
    """A list that gains an entry each time the config is validated."""
    from orientflow.experiment import config

    calls: list[int] = []
    original = config.validate

    def counting(cfg):
        calls.append(1)
        return original(cfg)

    monkeypatch.setattr(config, "validate", counting)
    return calls


def test_a_run_validates_its_config_once(tmp_path, monkeypatch):
    """The command's pre-flight check (the Hydra callback, before anything is written)
    validates the config; the run, the objects built before it and the workflow take the
    checked sections from there instead of validating again."""
    import inprocess

    calls = _count_validations(monkeypatch)
    result = inprocess.orientflow(["scene=synthetic_hopper", "scene.generator.nx=9",
                                   "scene.generator.ny=9", "output=minimal",
                                   "solve.substeps=2"], tmp_path)
    assert result.returncode == 0, result.stderr
    assert len(calls) == 1
    assert "substeps: 2" in next((tmp_path / "outputs").rglob("config.yaml")).read_text()


def test_compose_config_then_run_validates_once(tmp_path, monkeypatch):
    """The path of tests and notebooks: compose_config checks the config, and run() of that
    config takes the checked sections instead of validating again; a config changed after
    composing is validated again."""
    calls = _count_validations(monkeypatch)
    overrides = ["scene=synthetic_hopper", "scene.generator.nx=9", "scene.generator.ny=9",
                 "output=minimal"]
    cfg, choices = app.compose_config(overrides)
    app.run(cfg, tmp_path / "composed", choices)
    assert len(calls) == 1
    cfg, choices = app.compose_config(overrides)
    cfg.solve.substeps = 2
    app.run(cfg, tmp_path / "changed", choices)
    assert len(calls) == 3
