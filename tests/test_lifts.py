"""Twin experiments on the inlet lift: an analytic twin imported as a user would (plain .npz,
no 3D inlet, no exact gradient) is scored by its true law close to zero through the app."""

from __future__ import annotations

import numpy as np
import pytest

import orientflow as of
from orientflow import artifacts
from orientflow.fitting.inlet import estimate_fraction, has_lifted_inlet, relift
from orientflow.laws import LinearZeta, Nadler
from orientflow.projections import project_2d, visual_form
from orientflow.synthetic.generate import analytic_twin

LINEAR_ZETA_TRUTH = {"lam_a": 1.2, "lam_b": 0.9, "psi_a": 0.05, "psi_b": 0.6, "psi_c": 0.08}
TRUTHS = {"nadler": (Nadler(), ["law=nadler"]),
          "linear_zeta": (LinearZeta(**LINEAR_ZETA_TRUTH),
                          ["law=linear_zeta"] + [f"law.{k}={v}"
                                                 for k, v in LINEAR_ZETA_TRUTH.items()])}


@pytest.fixture(scope="module", params=sorted(TRUTHS))
def twin_file(request, tmp_path_factory):
    """The thesis-grid analytic twin of one truth, written as a plain .npz."""
    law, overrides = TRUTHS[request.param]
    arrays = analytic_twin(law)
    A_truth = arrays.pop("A_truth")
    path = tmp_path_factory.mktemp("twin") / f"twin_{request.param}.npz"
    np.savez(path, **arrays)
    return request.param, path, overrides, A_truth


def run_app(overrides, directory):
    from orientflow.app import compose_config, run

    # solve.compiled=true: the inlet estimate's single solves take the compiled march, not
    # auto mode's numpy one (the same scheme and model, to rounding: tests/test_kernels.py).
    cfg, choices = compose_config([*overrides, "solve.compiled=true"])
    return artifacts.read_summary(run(cfg, directory, choices))["scenes"][0]


@pytest.mark.slow
def test_true_law_scores_the_npz_twin_near_zero_through_the_app(twin_file, tmp_path):
    """`orientflow scene=file scene.names=[twin.npz] law=<true law>`: E_A <= 1.5 % (measured
    0.08-0.10 % with the default scheme; with the fixed-share lift of before 5.7 % and 7.8 %)."""
    name, path, overrides, _ = twin_file
    scene = run_app(["scene=file", f"scene.names=[{path}]", "output=minimal", *overrides],
                    tmp_path / "fit")
    assert scene["scores"]["representation"] == "T"
    assert scene["scores"]["e_a"] <= 0.015, (name, scene["scores"]["e_a"])
    lifted = scene["provenance"]["inlet_lift"]
    assert lifted["method"] == "round_trip" and lifted["n_clipped"] == 0
    assert lifted["n_non_realisable"] == 0
    # The twin's inlet (kinematic_hopper: eigenvalues 0.6, 0.25, 0.15) has f = 0.15/0.65.
    assert lifted["fraction"] == pytest.approx(0.15 / 0.65, abs=0.01)
    # The old default lift is far off on the same file.
    old = run_app(["scene=file", f"scene.names=[{path}]", "output=minimal", *overrides,
                   "inlet.fraction=keep"], tmp_path / "keep")
    assert old["scores"]["e_a"] > scene["scores"]["e_a"]


def test_lifted_inlet_round_trips_and_the_estimate_recovers_the_truth_inlet(twin_file):
    name, path, _, A_truth = twin_file
    scene = of.load_scene(path)
    assert has_lifted_inlet(scene)
    np.testing.assert_allclose(project_2d(scene.A_inlet), visual_form(scene.measurement[0]),
                               rtol=0, atol=1e-15)
    law = TRUTHS[name][0]
    estimate = estimate_fraction(scene, law, {"scheme": "crank_nicolson_linear"})
    best = relift(scene, estimate.fraction)
    # The truth's own inlet is recovered closely (f 0.228-0.231 against 0.2308: the
    # finite-difference gradients of the run differ from the truth's exact ones).
    np.testing.assert_allclose(best.A_inlet, A_truth[0], rtol=0, atol=3e-3)
    assert estimate.value < 0.005


def test_fixed_fraction_and_keep_are_honoured(twin_file, tmp_path):
    _, path, overrides, _ = twin_file
    fixed = run_app(["scene=file", f"scene.names=[{path}]", "output=minimal", *overrides,
                     "inlet.fraction=0.5"], tmp_path)
    assert fixed["provenance"]["inlet_lift"]["fraction"] == 0.5
    assert fixed["scores"]["e_a"] > 0.02


def test_q_representation_is_named_and_larger(twin_file, tmp_path):
    _, path, overrides, _ = twin_file
    scenes = {rep: run_app(["scene=file", f"scene.names=[{path}]", "output=minimal",
                            *overrides, "inlet.fraction=0.5", f"score.representation={rep}"],
                           tmp_path / rep)["scores"] for rep in ("T", "Q")}
    assert scenes["Q"]["representation"] == "Q" and "traceless" in scenes["Q"][
        "representation_description"]
    assert scenes["Q"]["e_a"] > scenes["T"]["e_a"]
    assert scenes["Q"]["err"] == pytest.approx(scenes["T"]["err"], rel=1e-12)


def test_validation_group_round_trips_and_version_1_files_still_load(tmp_path):
    import h5py

    scene = of.kinematic_hopper(nx=8, ny=10, spacing=8.0)
    scene.validation = {"u_clean": scene.u.copy(), "A_inlet_truth": scene.A_inlet.copy()}
    from orientflow.scenes.io import FORMAT_VERSION

    path = of.save_scene(scene, tmp_path / "v2.h5")
    with h5py.File(path) as h5:
        # Written at the current version (3 added the geometry), which keeps /validation.
        assert h5.attrs["format_version"] == FORMAT_VERSION >= 2 and "validation" in h5
    loaded = of.load_scene(path)
    np.testing.assert_array_equal(loaded.validation["u_clean"], scene.u)
    np.testing.assert_array_equal(loaded.validation["A_inlet_truth"], scene.A_inlet)
    # A file as version 1 wrote it (no /validation) loads as before.
    with h5py.File(path, "r+") as h5:
        del h5["validation"]
        h5.attrs["format_version"] = 1
    old = of.load_scene(path)
    assert old.validation == {}
    np.testing.assert_array_equal(old.A_inlet, scene.A_inlet)
    # A subgrid keeps the validation arrays on its nodes.
    part = loaded.subgrid(slice(0, None, 2), slice(0, None, 2))
    np.testing.assert_array_equal(part.validation["u_clean"], scene.u[::2, ::2])
    np.testing.assert_array_equal(part.validation["A_inlet_truth"], scene.A_inlet[::2])
