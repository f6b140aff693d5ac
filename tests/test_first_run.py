"""The first run of a new user: the packaged default scene solves without a warning, and a
masked node is explained by the rule that made it invalid."""

from __future__ import annotations

import logging

import numpy as np

import orientflow as of
from orientflow.experiment.run import RunContext, solve_scenes
from orientflow.solution import Diagnostics


def test_the_default_scene_warns_about_nothing_and_says_why_wall_nodes_are_masked(
        tmp_path, caplog):
    scene = of.load_scene("rice_10mm")
    context = RunContext(output_dir=tmp_path)
    with caplog.at_level(logging.INFO, logger="orientflow"):
        record, = solve_scenes([scene], of.Nadler(), {"on_failure": "mask"}, context)
    d = record.solution.diagnostics
    # The packaged scene's noisy velocity is stagnant in places along the walls; the nodes
    # its characteristics feed are masked there, a few of them (31 of 3286, measured) at the
    # window's edge beside the dead zones: logged, not warned (experiment/run.py).
    masked = ~record.solution.valid & ~record.solution.stagnant
    assert d.n_masked > 0 and not d.had_failures
    assert 0 < (masked & scene.window_mask()).sum() <= 0.01 * scene.window_mask().sum()
    assert context.warnings == []
    logged = [r.getMessage() for r in caplog.records if "masked (" in r.getMessage()]
    assert len(logged) == 1 and logged[0].startswith(f"rice_10mm: {d.n_masked} flowing")
    assert "from a stagnant node, where v <= " in logged[0]
    assert "inside the analysis window and left out of the scores" in logged[0]


def _diagnostics(**counts: int) -> Diagnostics:
    d = Diagnostics(stagnant_threshold_mm_s=0.5, n_stagnant=10, **counts)
    d.n_invalid = d.n_stagnant + counts.get("non_realisable_nodes", 0) + counts.get(
        "dependent_nodes", 0)
    return d


def test_a_masked_node_names_its_rule_and_what_to_do():
    assert _diagnostics().masked_summary(0) == ""
    stagnant = _diagnostics(dependent_nodes=4)
    assert stagnant.masked_summary(3) == (
        "4 flowing node(s) masked (4 on a characteristic from a stagnant node, where v <= 0.5"
        " mm/s), 3 of them inside the analysis window and left out of the scores; a lower "
        "stagnant_noise or v_min (solve options) counts fewer nodes stagnant")
    failed = _diagnostics(non_realisable_nodes=1, dependent_nodes=2)
    failed.failed_rows = [7]
    text = failed.masked_summary()
    assert text.startswith("3 flowing node(s) masked (1 non-realisable (an eigenvalue "
                           "outside [0, 1]); 2 on a characteristic from a failed or stagnant "
                           "node), left out of the scores; failures in rows [7]")
    assert text.endswith("on_failure='raise' stops at the first failed step and names it")


def test_masked_nodes_inside_the_window_are_a_warning(tmp_path):
    scene = of.kinematic_hopper(nx=20, ny=31, spacing=4 * 1.712)
    law = of.LinearZeta(lam_a=1.0, lam_b=1.0, psi_a=-5.0, psi_b=-5.0, psi_c=-5.0)
    context = RunContext(output_dir=tmp_path)
    record, = solve_scenes([scene], law, {"on_failure": "mask"}, context)
    assert record.solution.diagnostics.non_realisable_nodes > 0
    masked = [w for w in context.warnings if "masked (" in w]
    assert len(masked) == 1 and "non-realisable (an eigenvalue outside [0, 1])" in masked[0]
    assert np.any(~record.solution.valid)
