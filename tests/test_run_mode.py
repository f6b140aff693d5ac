"""The app reads Hydra's run mode without composing the config for it when nothing can set
``hydra.mode`` (orientflow.app._run_mode_without_composing; docs/speed.md)."""

from __future__ import annotations

import sys

import pytest

from orientflow.experiment.overrides import sets_no_run_mode

PACKAGED = ["pkg://hydra.conf", "pkg://orientflow.conf", "structured://"]


def test_packaged_configs_set_no_run_mode():
    assert sets_no_run_mode(PACKAGED, ["output=minimal", "hydra.run.dir=outputs/x"])


@pytest.mark.parametrize("override", ["hydra.mode=MULTIRUN", "+hydra.mode=RUN",
                                      "hydra/launcher=joblib", "hydra.searchpath=[pkg://x]"])
def test_an_override_that_may_set_the_mode_is_left_to_hydra(override):
    assert not sets_no_run_mode(PACKAGED, [override])


def test_a_config_directory_or_a_package_with_a_mode_key_is_left_to_hydra(tmp_path,
                                                                          monkeypatch):
    assert not sets_no_run_mode([*PACKAGED, f"file://{tmp_path}"], [])
    package = tmp_path / "moded_conf"
    (package / "experiment").mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "experiment" / "sweep.yaml").write_text(
        "# @package _global_\nhydra:\n  mode: MULTIRUN\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert not sets_no_run_mode([*PACKAGED, "pkg://moded_conf"], [])
    (package / "experiment" / "sweep.yaml").write_text("law:\n  lam_a: 1.0\n")
    assert sets_no_run_mode([*PACKAGED, "pkg://moded_conf"], [])
    sys.modules.pop("moded_conf", None)


def test_the_command_composes_the_config_once(tmp_path, monkeypatch):
    from hydra._internal.hydra import Hydra

    from orientflow import app

    composed = []
    compose = Hydra.compose_config

    def counting(self, *args, **kwargs):
        composed.append(kwargs.get("run_mode"))
        return compose(self, *args, **kwargs)

    monkeypatch.setattr(Hydra, "compose_config", counting)
    monkeypatch.setattr(sys, "argv", ["orientflow", "scene=synthetic_hopper", "output=minimal",
                                      f"hydra.run.dir={tmp_path / 'run'}"])
    app.main()
    assert len(composed) == 1
    assert (tmp_path / "run" / "result.h5").is_file()
    assert Hydra.get_mode.__name__ == "get_mode" and Hydra.get_mode.__module__ == (
        "hydra._internal.hydra")
