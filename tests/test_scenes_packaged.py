"""The packaged SYNTHETIC scenes: contents, solvability with every scheme, regeneration,
and the truth-reproduction checks of the synthetic measurement.

Since generator version 2 the scenes arrive like measurements (2D Q with noise, PIV-like
noisy velocity with wall friction, inlet lifted from the measured first row) and keep the
clean velocity and the 3D truth apart in ``validation``."""

import numpy as np
import pytest

import orientflow as of
from orientflow.projections import (
    ordering_2d,
    principal_angle,
    project_2d,
    to_symmetry_axis,
    visual_form,
)
from orientflow.scenes import PACKAGED_SCENES, THESIS_WINDOW, describe, load_scene
from orientflow.synthetic import generate as gen

R_G = {"rice": (6.7 - 1.5) / 8.2, "lentil": (1.6 - 4.5) / 6.1, "beads": 0.2 / 6.0}
B_MM = {"rice": 2.47, "lentil": 3.19, "beads": 2.97}


def grain_of(name):
    return name.split("_")[0]


@pytest.fixture(scope="module")
def scenes():
    return {name: load_scene(name) for name in PACKAGED_SCENES}


def test_the_seven_thesis_cases_are_packaged():
    assert PACKAGED_SCENES == ("rice_10mm", "rice_12mm", "rice_15mm", "lentil_10mm",
                               "lentil_12mm", "lentil_15mm", "beads_3mm_10mm")


@pytest.mark.parametrize("name", PACKAGED_SCENES)
def test_packaged_scene_contents(scenes, name):
    scene = scenes[name]
    grain = grain_of(name)
    assert scene.name == name
    assert scene.shape == (119, 78) and scene.dx == pytest.approx(1.712)
    assert scene.window == THESIS_WINDOW == (4, 110, 24, 55)
    assert scene.window_mask().sum() == 3286
    assert scene.r_g == pytest.approx(R_G[grain], abs=1e-12)
    assert (scene.r_g < 0) == (grain == "lentil")
    p = scene.provenance
    assert p["synthetic"] is True and "SYNTHETIC" in p["notice"]
    assert p["B_mm"] == B_MM[grain] and p["width_mm"] == 130.0
    assert p["outlet_width_mm"] == float(name.split("_")[-1][:-2])
    assert p["generator_version"] == 2
    assert p["truth"]["law"] == "SceneTruth" and p["truth"]["parameters"] == gen.TRUTH_PARAMETERS
    assert (p["truth"]["scheme"], p["truth"]["refinement"]) == ("crank_nicolson", 2)
    assert p["noise"]["sigma"] == 0.02 and isinstance(p["noise"]["seed"], int)
    assert p["velocity_noise"]["absolute_fraction_of_max_speed"] == 0.005
    assert p["velocity"]["wall_slip"] == 0.3 and p["wall_layer_mm"] > 4.0
    assert scene.measurement_convention == "long_axis"
    # A measurement has no exact gradient: the clean field's is kept for validation only.
    assert scene.grad_exact is None
    assert set(scene.validation) == {"u_clean", "v_clean", "grad_clean", "A_truth",
                                     "A_inlet_truth"}
    noise = scene.v - scene.validation["v_clean"]
    assert noise.std() == pytest.approx(0.005 * np.hypot(scene.validation["u_clean"],
                                                         scene.validation["v_clean"]).max(),
                                        rel=0.05)
    # Grains lie mostly horizontally after filling: rice's symmetry axis and the lentils'
    # long axis (their symmetry axis is the vertical thickness) within the 0.15 rad tilt.
    truth_inlet = scene.validation["A_inlet_truth"]
    inlet_angle = principal_angle(project_2d(truth_inlet))
    expected = np.pi / 2 if grain == "lentil" else 0.0
    assert np.abs(of.projections.wrap_axial(inlet_angle - expected)).max() <= 0.15 + 1e-12
    measured_inlet = principal_angle(visual_form(scene.measurement[0]))
    assert np.abs(np.median(measured_inlet)) < 0.1
    assert of.check_realisable(truth_inlet).ok


@pytest.mark.parametrize("name", PACKAGED_SCENES)
def test_packaged_inlet_is_lifted_realisable_and_projects_back_to_the_measured_row(scenes,
                                                                                  name):
    scene = scenes[name]
    lifted = scene.provenance["inlet_lift"]
    assert lifted == {"method": "round_trip", "fraction": 1 / 3, "n_nodes": 78,
                      "n_clipped": 0, "n_non_realisable": 0}
    assert of.check_realisable(scene.A_inlet, tol=1e-14).ok
    measured = visual_form(to_symmetry_axis(scene.measurement[0], scene.r_g,
                                            scene.measurement_convention))
    np.testing.assert_allclose(project_2d(scene.A_inlet), measured, rtol=0, atol=1e-15)
    text = describe(name)
    assert text.startswith(f"{name}: SYNTHETIC") and "seed" in text and "B = " in text
    assert "round_trip lift" in text and "wall layer" in text


# Every scheme on one scene of each grain (the 12 and 15 mm outlets of a grain change the
# widths of one generator, not the path through a scheme); the other scenes solve with the
# default scheme and crank_nicolson, the scheme the truth was made with.
EVERY_SCHEME_ON = ("rice_10mm", "lentil_15mm", "beads_3mm_10mm")
SCHEMES_ON_THE_OTHERS = ("semi_lagrangian", "crank_nicolson")


@pytest.mark.parametrize("name", PACKAGED_SCENES)
@pytest.mark.slow
def test_packaged_scene_solves_with_every_scheme(scenes, name):
    """The clean validation twin (clean velocity, truth inlet) solves with every scheme (on
    one scene per grain, EVERY_SCHEME_ON); the noisy scene, as shipped, solves with every
    scheme under on_failure="mask" with finite values and a finite score (realisability on
    noisy fields is the default scheme's business, tests/test_schemes*.py).  On the clean
    twin the explicit scheme (FTCS, eq. 3.8) diverges at the two columns beyond the rice
    hopper's walls, where the wall layer's shear meets the slowest flow: masked there, and
    the nodes depending on them below, a few of which lie in the window's bottom rows; the
    default is on_failure="mask" throughout.
    implicit_fsolve (dense Jacobian, seconds per full solve) runs on a crop of the upper 100
    rows coarsened by 3 in x and y."""
    law = of.LinearZeta()
    # The noisy pass on one rice and one lentil scene keeps the suite fast.
    for noisy in (False, True) if name in ("rice_10mm", "lentil_15mm") else (False,):
        scene = scenes[name] if noisy else gen.validation_scene(scenes[name])
        for scheme in of.SCHEMES if name in EVERY_SCHEME_ON else SCHEMES_ON_THE_OTHERS:
            if scheme == "implicit_fsolve":
                target = scene.subgrid(slice(0, 100, 3), slice(18, 60, 3))
                assert target.shape == (34, 14)
            else:
                target = scene
            solution = of.solve(target, law, scheme, on_failure="mask")
            assert np.isfinite(solution.A).all(), scheme
            scores = of.score(solution, target)
            assert np.isfinite(scores.e_a) and 0.0 < scores.e_a < 0.5, (scheme, scores.e_a)
            assert scores.n_nodes == int((target.window_mask() & solution.valid).sum()) > 0
            if not noisy:
                assert solution.diagnostics.newton_failures == 0
                failed = ~solution.valid & ~solution.stagnant
                lost = int((failed & target.window_mask()).sum())
                # The nodes explicit and Heun lose beyond the rice hopper's walls taint the
                # characteristics below them (the dependence rule, docs/model.md section
                # 3.2): measured 10 and 8 of the window's 3286 nodes, in its bottom rows.
                if scheme in ("explicit", "heun"):
                    assert lost <= 0.005 * target.window_mask().sum(), (scheme, lost)
                else:
                    assert lost == 0, (scheme, lost)
                # Heun masks a few non-realisable tensors just above the outlet (below the
                # window); every other scheme but explicit fails nowhere.
                assert scheme in ("explicit", "heun") or not solution.diagnostics.failed_rows


def app_e_a(tmp_path, overrides):
    from orientflow import artifacts
    from orientflow.app import compose_config, run

    cfg, choices = compose_config(["output=minimal", *overrides])
    path = run(cfg, tmp_path / "_".join(overrides).replace("/", "_"), choices)
    return artifacts.read_summary(path)["scenes"][0]["scores"]["e_a"]


TRUTH_OVERRIDES = ["law=nadler", "law._target_=orientflow.synthetic.truth.SceneTruth"]


@pytest.mark.parametrize("name", ["rice_10mm", "lentil_10mm"])
@pytest.mark.slow
def test_every_shipped_law_scores_clearly_above_the_noise_floor(tmp_path, name):
    """Through the app with its defaults (scheme, gradients, inlet fraction estimated per
    law): the truth law's E_A is the noise floor; the shipped laws at their defaults
    (Nadler; linear-zeta at Table 4.1) miss the truth by clearly more."""
    floor = app_e_a(tmp_path, [f"scene={name}", *TRUTH_OVERRIDES])
    nadler = app_e_a(tmp_path, [f"scene={name}", "law=nadler"])
    linear_zeta = app_e_a(tmp_path, [f"scene={name}", "law=linear_zeta"])
    assert floor < 0.06, floor
    assert nadler > 1.3 * floor and linear_zeta > 1.3 * floor, (floor, nadler, linear_zeta)


@pytest.mark.parametrize("name", ["rice_10mm", "lentil_15mm"])
def test_regenerating_gives_the_shipped_file(scenes, name):
    """Geometry, velocity and inlet are analytic and match to rounding; the measurement
    holds a Newton-solved truth, so it matches to solver tolerance (changes to the solvers'
    tolerances move it by ~1e-9), far below the noise of 2e-2 it carries."""
    shipped, fresh = scenes[name], gen.packaged(name)
    for field in ("x", "y", "u", "v", "A_inlet"):
        np.testing.assert_allclose(getattr(fresh, field), getattr(shipped, field),
                                   rtol=0, atol=1e-12, err_msg=field)
    assert shipped.grad_exact is None and fresh.grad_exact is None
    for key in ("u_clean", "v_clean", "grad_clean", "A_inlet_truth"):
        np.testing.assert_allclose(fresh.validation[key], shipped.validation[key], rtol=0,
                                   atol=1e-12, err_msg=key)
    np.testing.assert_allclose(fresh.validation["A_truth"], shipped.validation["A_truth"],
                               rtol=0, atol=1e-6)
    np.testing.assert_allclose(fresh.measurement, shipped.measurement, rtol=0, atol=1e-6)
    assert (fresh.r_g, fresh.window, fresh.grain) == (shipped.r_g, shipped.window, shipped.grain)
    assert fresh.provenance == shipped.provenance


@pytest.mark.parametrize("grain, convention", [("lentil", "long_axis"), ("rice", "long_axis"),
                                                ("lentil", "spectral")])
def test_noise_free_nadler_truth_is_reproduced(grain, convention):
    scene = gen.synthesize(gen.GRAINS[grain], 10.0, truth=of.Nadler(), seed=0,
                           truth_scheme="implicit", refinement=1, noise_sigma=0.0,
                           velocity_noise=0.0, inlet_from="truth", convention=convention)
    solution = of.solve(scene, of.Nadler(), "implicit", exact_gradient=True)
    scores = of.score(solution, scene)
    assert scores.n_nodes == 3286
    assert scores.e_a < 1e-12 and scores.err < 1e-9


def test_noisy_truth_gives_the_expected_noise_level():
    """With Gaussian noise sigma on Q11 and Q12, |dT|_F = sqrt(n11^2 + n12^2) is Rayleigh with
    mean sigma sqrt(pi/2), so E_A ~ sigma sqrt(pi/2) mean(1/|T_true|_F)."""
    sigma = 0.03
    kwargs = dict(truth=of.Nadler(), seed=7, truth_scheme="implicit", refinement=1,
                  convention="long_axis", velocity_noise=0.0, inlet_from="truth")
    clean = gen.synthesize(gen.GRAINS["rice"], 10.0, noise_sigma=0.0, **kwargs)
    noisy = gen.synthesize(gen.GRAINS["rice"], 10.0, noise_sigma=sigma, **kwargs)
    solution = of.solve(noisy, of.Nadler(), "implicit", exact_gradient=True)
    scores = of.score(solution, noisy)
    window = noisy.window_mask()
    T_true = visual_form(clean.measurement[window])
    expected = sigma * np.sqrt(np.pi / 2) * np.mean(1.0 / np.linalg.norm(T_true, axis=(1, 2)))
    assert scores.e_a == pytest.approx(expected, rel=0.03)
    assert 0.035 < scores.e_a < 0.06
    # The noise on the 2D ordering has the same scale: mean |d zeta| ~ sigma sqrt(2/pi) sqrt(2)
    zeta_noise = np.abs(ordering_2d(visual_form(noisy.measurement[window]))
                        - ordering_2d(T_true)).mean()
    assert zeta_noise == pytest.approx(sigma * np.sqrt(2.0) * np.sqrt(2 / np.pi), rel=0.1)


def test_the_truth_law_keeps_its_old_target_for_earlier_configs():
    """Configs written before the generators left orientflow.scenes name the truth law
    there; orientflow.scenes.truth re-exports it."""
    from orientflow.app import compose_config
    from orientflow.experiment.build import build_law
    from orientflow.synthetic.truth import SceneTruth

    cfg, _ = compose_config(["law=nadler", "law._target_=orientflow.scenes.truth.SceneTruth"])
    assert isinstance(build_law(cfg.law), SceneTruth)
