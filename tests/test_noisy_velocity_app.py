"""Noisy velocity through the app (issue 9): a scene file with PIV-like noise, `scene=file`.

The thesis-size analytic hopper (78 x 119 nodes at 1.712 mm, rice, 10 mm outlet) is written
as a scene file with additive velocity noise, solved by the app with its defaults (the
``auto`` gradient estimator and the realisable ``semi_lagrangian`` scheme), and compared
with the streamline reference of the CLEAN field.  benchmarks/noise_ladder.py runs the same
at 0.5, 1 and 2 %.
"""

from __future__ import annotations

import numpy as np
import pytest

import orientflow as of
from orientflow import artifacts
from orientflow.app import compose_config, run
from orientflow.gradients import add_velocity_noise, max_speed
from orientflow.reference import reference_solution, solution_error
from orientflow.scenes.scene import THESIS_WINDOW


@pytest.fixture(scope="module")
def clean():
    return of.kinematic_hopper(name="hopper_clean")


@pytest.fixture(scope="module")
def reference(clean, tmp_path_factory):
    return reference_solution(clean, of.Nadler(),
                              cache_dir=tmp_path_factory.mktemp("reference"))


def run_file(scene: of.Scene, directory) -> tuple[dict, dict]:
    path = directory / f"{scene.name}.h5"
    of.save_scene(scene, path)
    cfg, choices = compose_config(["scene=file", f"scene.names=[{path}]", "output=full",
                                   "output.plots=[]"])
    assert choices["scheme"] == "semi_lagrangian" and choices["gradient"] == "auto"
    result = run(cfg, directory / "run", choices)
    summary = artifacts.read_summary(result)
    assert summary["attrs"]["status"] == "completed"
    return summary["scenes"][0], artifacts.read_arrays(result, scene.name)


def window_mask(shape) -> np.ndarray:
    r0, r1, c0, c1 = THESIS_WINDOW
    mask = np.zeros(shape, bool)
    mask[r0:r1, c0:c1] = True
    return mask


@pytest.mark.slow
def test_clean_field_keeps_its_accuracy_through_the_app(clean, reference, tmp_path):
    record, arrays = run_file(clean, tmp_path)
    d = record["diagnostics"]
    assert d["gradient_method"] == "auto" and d["gradient_chosen"] == "finite_difference"
    assert d["n_non_realisable"] == 0
    error = solution_error(arrays["A"], arrays["valid"], reference)
    # Every window node but the few the dead zones beside the outlet feed (the dependence
    # rule, docs/model.md section 3.2): 3279 of 3286 measured.
    window = window_mask(clean.shape).sum()
    assert window > error.n_nodes >= 0.99 * window
    assert error.mean_frobenius <= 1e-3


@pytest.mark.slow
def test_one_percent_noise_is_realisable_valid_and_close_to_the_clean_reference(
        clean, reference, tmp_path):
    noisy = add_velocity_noise(clean, absolute=0.01, seed=1, name="hopper_noise1")
    record, arrays = run_file(noisy, tmp_path)
    d = record["diagnostics"]
    assert d["n_non_realisable"] == 0
    assert d["velocity_noise_fraction"] == pytest.approx(0.01, rel=0.08)
    assert d["gradient_chosen"] == "gaussian" and d["gradient_divergence_free"] == "yes"
    window = window_mask(clean.shape)
    assert (arrays["valid"] & window).sum() >= 0.95 * window.sum()
    error = solution_error(arrays["A"], arrays["valid"], reference)
    assert error.mean_frobenius <= 2e-2  # unsmoothed finite differences: 1.2e-1


def test_noise_level_negative_v_in_the_corners_loads_and_solves(clean, tmp_path):
    noisy = add_velocity_noise(clean, absolute=0.01, seed=2, name="hopper_negative_corners")
    v = noisy.v.copy()
    corners = np.zeros(clean.shape, bool)
    corners[-25:, :12] = corners[-25:, -12:] = True
    # Noise around zero in the dead zones, down to 3 standard deviations below it.
    sigma = 0.01 * max_speed(clean.u, clean.v)
    v[corners] = np.clip(clean.v[corners] + sigma * np.random.default_rng(3).standard_normal(
        corners.sum()), -3 * sigma, None)
    v[corners & (clean.v < sigma)] = -np.abs(v[corners & (clean.v < sigma)])
    assert v[corners].min() < -0.02 * clean.v.max()  # the old 1 % rule refused this
    scene = of.Scene(x=noisy.x, y=noisy.y, u=noisy.u, v=v, r_g=noisy.r_g,
                     A_inlet=noisy.A_inlet, name=noisy.name, window=noisy.window,
                     provenance=noisy.provenance)
    record, arrays = run_file(scene, tmp_path)
    assert record["diagnostics"]["n_non_realisable"] == 0
    assert np.isfinite(arrays["A"]).all()
    # The dead zones (clean v below the noise) are stagnant: held and not scored.
    dead = corners & (clean.v < sigma)
    assert (~arrays["valid"][dead]).mean() > 0.9
    window = window_mask(clean.shape)
    assert (arrays["valid"] & window).sum() >= 0.95 * window.sum()
