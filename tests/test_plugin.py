"""The example plugin, installed by `bash tasks.sh setup`, seen from orientflow's side."""

from __future__ import annotations

import importlib.util

import pytest

import orientflow
from orientflow import artifacts
from orientflow.app import compose_config, run
from orientflow.experiment.build import build_law


def test_plugin_is_installed():
    assert importlib.util.find_spec("orientflow_saturating_law") is not None, (
        "the example plugin is not installed: run `bash tasks.sh setup` (it runs "
        "`pip install -e plugins/orientflow-saturating-law`)")


def test_plugin_law_runs_by_name_and_keeps_the_thesis_range(tmp_path):
    # solve.compiled=true: the inlet estimate's single solves take the compiled march (auto
    # mode's numpy one cost most of the run); the plugin law is called alike on both paths.
    cfg, choices = compose_config(["law=saturating_zeta", "law.lam_b=1.0", "law.psi_b=0.5",
                                   "output=minimal", "solve.compiled=true"])
    law = build_law(cfg.law)
    assert type(law).__name__ == "SaturatingZeta" and law.lam_b == 1.0
    assert isinstance(law, orientflow.Law) and law.depends_on_A
    summary = artifacts.read_summary(run(cfg, tmp_path, choices))
    (scene,) = summary["scenes"]
    diagnostics = scene["diagnostics"]
    assert diagnostics["newton_failures"] == 0
    # Unlike Table 4.1's linear-zeta law, eq. 3.20 holds everywhere.
    assert 0.0 < diagnostics["law_lam_min"] <= diagnostics["law_lam_max"] < 1.0
    assert diagnostics["law_psi_min"] > 0.0
    assert diagnostics["law_expectation_violated"] is False
    assert 0.0 < scene["scores"]["e_a"] < 1.0


def test_plugin_parameter_bounds_are_enforced_through_the_app(tmp_path):
    cfg, _ = compose_config(["law=saturating_zeta", "law.psi_a=0"])
    with pytest.raises(ValueError, match="psi_a=0.0 is outside its bounds"):
        build_law(cfg.law)
