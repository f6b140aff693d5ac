"""The thesis workflow (Chapter 4 as one call and as the ``thesis`` preset)."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

import orientflow
from orientflow.fitting.thesis import thesis_comparison
from orientflow.laws import LinearZeta
from orientflow.optimizers import NelderMead
from orientflow.projections import project_2d, traceless_form

TRUTH = {"lam_a": 0.6, "lam_b": 1.2, "psi_a": -0.5, "psi_b": -1.0, "psi_c": 1.1}


def synthetic_twin(r_g: float, name: str) -> orientflow.Scene:
    # 10 x 14 nodes at 14.6 mm: the tables' bookkeeping is the claim, not the fit's accuracy,
    # and a solve costs about half that of 16 x 24 nodes at 8.6 mm.
    scene = orientflow.kinematic_hopper(nx=10, ny=14, spacing=14.6, r_g=r_g, name=name)
    scene.measurement = traceless_form(project_2d(orientflow.solve(scene,
                                                                   LinearZeta(**TRUTH)).A))
    scene.provenance["truth"] = {"law": "LinearZeta", "parameters": TRUTH}
    return scene


def test_thesis_comparison_tables_are_consistent():
    scenes = [synthetic_twin(0.634, "rice_coarse"), synthetic_twin(-0.475, "lentil_coarse")]
    comparison = thesis_comparison(scenes, LinearZeta(), NelderMead(budget=40),
                                   progress_interval_s=None)
    fit = comparison.fit
    fitted_err = np.array([s.err for s in comparison.fitted])
    start_err = np.array([s.err for s in comparison.start])
    # The fitted law's per-scene scores are those the fit minimised (mean Err).
    assert fitted_err.mean() == fit.best_value
    assert start_err.mean() == fit.start_value
    assert fit.best_value < 0.8 * fit.start_value
    nadler = np.array([s.e_a for s in comparison.nadler])
    fitted = np.array([s.e_a for s in comparison.fitted])
    np.testing.assert_allclose(comparison.improvement_percent,
                               100 * (nadler - fitted) / nadler)
    assert comparison.eq320()["start"] == LinearZeta().eq320_violation([0.634, -0.475])
    assert comparison.truth() == TRUTH

    tables = comparison.markdown()
    assert tables.count("SYNTHETIC") >= 4
    for text in ("| | rice_coarse | lentil_coarse |", "| E_A Nadler |",
                 "| E_A linear-zeta, fitted |", "| generating truth (scene provenance) | 0.6 |",
                 "| start (thesis Table 4.1) | 0.17609 | 2.1336 |", "| improvement |",
                 "40 evaluations"):
        assert text in tables, text
    first_improvement = f"{comparison.improvement_percent[0]:.2f} %"
    assert first_improvement in tables
    scalars = comparison.scalars()
    assert scalars["e_a_fitted/rice_coarse"] == comparison.fitted[0].e_a
    assert scalars["improvement_percent_mean"] == comparison.improvement_percent.mean()


def test_every_round_is_kept_in_the_history():
    scenes = [synthetic_twin(0.634, "rice_coarse"), synthetic_twin(-0.475, "lentil_coarse")]
    comparison = thesis_comparison(scenes, LinearZeta(), NelderMead(budget=4), inlet_rounds=2,
                                   progress_interval_s=None, uncertainty=False)
    fit, first = comparison.fit, comparison.earlier_rounds[0]
    np.testing.assert_array_equal(fit.history["round"], [0] * 4 + [1] * 4)
    assert fit.n_evaluations == 8 == fit.history["objective"].size
    np.testing.assert_array_equal(fit.history["objective"][:4], first.history["objective"])
    # Round 2 starts from round 1's best law.
    np.testing.assert_array_equal(fit.history["parameters"][4], first.best_law.vector())
    assert "4 + 4 evaluations" in comparison.markdown()


@pytest.mark.slow
def test_thesis_preset_runs_and_writes_its_tables(tmp_path):
    from orientflow.app import compose_config, run

    # One round of the preset's two (inlet.rounds), so the first evaluation is the start,
    # and the files' inlets (inlet.fraction=keep) to keep the test fast; the estimate of
    # the inlets' f is tested in tests/test_lifts.py and tests/test_twins.py.  No local
    # uncertainty (five parameters on four scenes, more solves than the three evaluations):
    # its tables are tests/test_uncertainty.py's, and none is asserted here.
    cfg, choices = compose_config(["+experiment=thesis", "optimizer.budget=3",
                                   "fit.num_workers=1", "inlet.rounds=1",
                                   "inlet.fraction=keep", "fit.uncertainty=false"])
    assert cfg.workflow == "thesis" and cfg.inlet.rounds == 1 and list(cfg.scene.names) == [
        "rice_10mm", "rice_15mm", "lentil_10mm", "lentil_15mm"]
    path = run(cfg, tmp_path, choices)
    tables = (tmp_path / "thesis_tables.md").read_text()
    assert "SYNTHETIC" in tables and "| | rice_10mm | rice_15mm | lentil_10mm | lentil_15mm |" \
        in tables
    assert (tmp_path / "convergence.png").stat().st_size > 5000
    scalars = json.loads((tmp_path / "thesis_tables.json").read_text())
    assert scalars["synthetic"] is True
    assert f"{100 * scalars['e_a_nadler/rice_10mm']:.2f} %" in tables
    with h5py.File(path, "r") as h5:
        history = h5["fit/history"]
        assert history["objective"].shape == (3,)
        assert history["parameters"].shape == (3, 5)
        assert history["per_scene"].shape == (3, 4)
        # The start point is evaluated first: Table 4.1 moved onto eq. 3.20's edge (its
        # lam_b |r_g| is 1.35 for rice), as the preset searches inside eq. 3.20.
        start = LinearZeta().vector()
        start[1] = 1.0 / orientflow.load_scene("rice_10mm").r_g  # the largest |r_g|
        np.testing.assert_allclose(history["parameters"][0], start)
        assert h5["fit"].attrs["constraints"] == "feasible"


@pytest.mark.slow
def test_fits_through_the_app_and_their_convergence_plot(tmp_path):
    from orientflow.app import compose_config, run
    from orientflow.artifacts import read_fit_history
    from orientflow.figures import plot_convergence_files

    results = []
    for name in ("nelder_mead", "cma"):
        # inlet.fraction=keep: the inlet's estimate (a dozen solves before and after a fit)
        # is not what is checked, here and below.
        cfg, choices = compose_config([f"optimizer={name}", "optimizer.budget=3",
                                       "law=linear_zeta", "scene=rice_10mm", "output=minimal",
                                       "fit.uncertainty=false", "inlet.fraction=keep"])
        results.append(run(cfg, tmp_path / name, choices))
        label, history = read_fit_history(results[-1])
        assert label == f"{name} ({name})"
        assert history["objective"].shape == (3,) and history["status"].shape == (3,)
        np.testing.assert_allclose(history["parameters"][0], LinearZeta().vector())
    # Both start from Table 4.1: the same first evaluation.
    first = [read_fit_history(path)[1]["objective"][0] for path in results]
    assert first[0] == first[1]
    # output=minimal writes no figure; with plots the run adds its own convergence.png.
    assert not (tmp_path / "nelder_mead" / "convergence.png").exists()
    cfg, choices = compose_config(["optimizer=nelder_mead", "optimizer.budget=2",
                                   "law=linear_zeta", "scene=rice_10mm", "output=standard",
                                   "fit.uncertainty=false", "inlet.fraction=keep"])
    run(cfg, tmp_path / "with_plots", choices)
    assert (tmp_path / "with_plots" / "convergence.png").stat().st_size > 5000
    figure = tmp_path / "convergence.png"
    plot_convergence_files(results, figure, title="rice_10mm (SYNTHETIC)")
    assert figure.stat().st_size > 5000


def test_fitting_scene_solves_the_kept_rows_exactly_as_the_full_scene():
    from orientflow.fitting.window import fitting_scene

    scene = orientflow.load_scene("rice_10mm")
    law = LinearZeta()
    cut, options = fitting_scene(scene, orientflow.SolveOptions(v_min=1e-3))
    rows = scene.window[1]
    assert cut.shape == (rows, scene.shape[1]) and rows < scene.shape[0]
    full = orientflow.solve(scene, law, v_min=1e-3)
    part = orientflow.solve(cut, law, options=options)
    np.testing.assert_allclose(part.A, full.A[:rows], rtol=0, atol=1e-13)
    np.testing.assert_array_equal(part.valid, full.valid[:rows])
    # The cut's y spacing, recomputed from its coordinates, differs from the full scene's in
    # the last bit (1.712 vs 1.7120000000000002), which moves A by ~1e-15.
    assert orientflow.score(part, cut).err == pytest.approx(orientflow.score(full, scene).err,
                                                            rel=1e-12)


def test_thesis_preset_without_optimizer_fails_with_one_sentence(tmp_path):
    from orientflow.app import RunFailed, compose_config, run

    cfg, choices = compose_config(["+experiment=thesis", "optimizer=none"])
    with pytest.raises(RunFailed, match="the thesis workflow fits a law: choose an optimizer"):
        run(cfg, tmp_path, choices)


def test_the_checks_refit_on_the_scenes_and_inlets_of_the_last_round():
    # With inlet fractions estimated per round, the last round fits scenes whose inlets
    # differ from the loaded ones; the global checks (profiles, bootstrap) must refit those.
    step = slice(None, None, 6)
    scenes = [orientflow.load_scene(n).subgrid(step, step, name=n)
              for n in ("rice_10mm", "lentil_10mm")]
    comparison = thesis_comparison(scenes, LinearZeta(), NelderMead(budget=8), inlet="fit",
                                   inlet_rounds=2, progress_interval_s=None,
                                   uncertainty=False)
    law = comparison.fit.best_law

    def mean_err(on):
        return np.mean([orientflow.score(orientflow.solve(s, law), s).err for s in on])

    assert [s.name for s in comparison.fit_scenes] == comparison.scene_names
    np.testing.assert_allclose(mean_err(comparison.fit_scenes), comparison.fit.best_value,
                               rtol=1e-12)
    assert abs(mean_err(scenes) - comparison.fit.best_value) > 1e-3 * comparison.fit.best_value


def test_a_fit_above_nadler_is_flagged_as_a_local_minimum():
    """A fitted law scoring worse than Nadler (no parameters) on the same scenes gets a
    warning naming both values; at or below Nadler's, none."""
    from types import SimpleNamespace

    from orientflow.fitting.thesis import above_nadler

    nadler = [SimpleNamespace(err=200.0), SimpleNamespace(err=260.0)]
    worse = [SimpleNamespace(err=500.0), SimpleNamespace(err=655.0)]
    warning = above_nadler(worse, nadler, "err", "mean")
    assert warning is not None and "577.5" in warning and "230" in warning
    assert above_nadler(nadler, nadler, "err", "sum") is None
    assert above_nadler([SimpleNamespace(err=100.0)] * 2, nadler, "err", "mean") is None
