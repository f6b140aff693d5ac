"""The packaged SYNTHETIC scenes: contents, solvability with every scheme, regeneration,
and the truth-reproduction checks of the synthetic measurement."""

import numpy as np
import pytest

import orientflow as of
from orientflow.projections import ordering_2d, principal_angle, project_2d, visual_form
from orientflow.scenes import PACKAGED_SCENES, THESIS_WINDOW, describe, load_scene
from orientflow.scenes import generate as gen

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
    assert p["truth"] == {"law": "LinearZeta", "parameters": gen.TRUTH_PARAMETERS,
                          "scheme": "crank_nicolson", "refinement": 2, "exact_gradient": True,
                          "n_stagnant_nodes_held": p["truth"]["n_stagnant_nodes_held"]}
    assert p["noise"]["sigma"] == 0.02 and isinstance(p["noise"]["seed"], int)
    assert scene.measurement_convention == "long_axis"
    assert scene.grad_exact is not None
    # Grains lie mostly horizontally after filling: rice's symmetry axis and the lentils'
    # long axis (their symmetry axis is the vertical thickness) within the 0.15 rad tilt.
    inlet_angle = principal_angle(project_2d(scene.A_inlet))
    expected = np.pi / 2 if grain == "lentil" else 0.0
    assert np.abs(of.projections.wrap_axial(inlet_angle - expected)).max() <= 0.15 + 1e-12
    measured_inlet = principal_angle(visual_form(scene.measurement[0]))
    assert np.abs(np.median(measured_inlet)) < 0.1
    assert of.check_realisable(scene.A_inlet).ok
    text = describe(name)
    assert text.startswith(f"{name}: SYNTHETIC") and "seed" in text and "B = " in text


@pytest.mark.parametrize("name", PACKAGED_SCENES)
def test_packaged_scene_solves_with_every_scheme(scenes, name):
    """Full grid with every scheme but implicit_fsolve, which (dense Jacobian, seconds per
    full solve) runs on a crop of the upper 100 rows coarsened by 3 in x and y."""
    scene = scenes[name]
    law = of.LinearZeta()
    for scheme in of.SCHEMES:
        if scheme == "implicit_fsolve":
            target = scene.subgrid(slice(0, 100, 3), slice(18, 60, 3))
            assert target.shape == (34, 14)
        else:
            target = scene
        solution = of.solve(target, law, scheme, on_failure="mask")
        assert np.isfinite(solution.A).all(), scheme
        diagnostics = solution.diagnostics
        assert diagnostics.newton_failures == 0 and diagnostics.realisability.ok
        # Heun returns two non-realisable tensors on the last row, just above the outlet;
        # they are masked.  Every other scheme fails nowhere.
        last = {target.shape[0] - 1} if scheme == "heun" else set()
        assert set(diagnostics.failed_rows) <= last, (scheme, diagnostics.failed_rows)
        scores = of.score(solution, target)
        assert np.isfinite(scores.e_a) and 0.0 < scores.e_a < 0.5, (scheme, scores.e_a)
        assert scores.n_nodes == int((target.window_mask() & solution.valid).sum()) > 0


def test_neither_law_is_the_truth(scenes):
    """The truth is neither Nadler nor linear-zeta at Table 4.1: both miss it by more than
    the noise, and by comparable amounts (within a factor 2)."""
    for name in ("rice_10mm", "lentil_10mm"):
        e_a = {law.name: of.score(of.solve(scenes[name], law), scenes[name]).e_a
               for law in (of.Nadler(), of.LinearZeta())}
        assert min(e_a.values()) > 0.05, (name, e_a)
        assert max(e_a.values()) < 2 * min(e_a.values()), (name, e_a)


@pytest.mark.parametrize("name", ["rice_10mm", "lentil_15mm"])
def test_regenerating_gives_the_shipped_file(scenes, name):
    """Geometry, velocity and inlet are analytic and match to rounding; the measurement
    holds a Newton-solved truth, so it matches to solver tolerance (changes to the solvers'
    tolerances move it by ~1e-9), far below the noise of 2e-2 it carries."""
    shipped, fresh = scenes[name], gen.packaged(name)
    for field in ("x", "y", "u", "v", "A_inlet", "grad_exact"):
        np.testing.assert_allclose(getattr(fresh, field), getattr(shipped, field),
                                   rtol=0, atol=1e-12, err_msg=field)
    np.testing.assert_allclose(fresh.measurement, shipped.measurement, rtol=0, atol=1e-6)
    assert (fresh.r_g, fresh.window, fresh.grain) == (shipped.r_g, shipped.window, shipped.grain)
    assert fresh.provenance == shipped.provenance


@pytest.mark.parametrize("grain, convention", [("lentil", "long_axis"), ("rice", "long_axis"),
                                                ("lentil", "spectral")])
def test_noise_free_nadler_truth_is_reproduced(grain, convention):
    scene = gen.synthesize(gen.GRAINS[grain], 10.0, truth=of.Nadler(), seed=0,
                           truth_scheme="implicit", refinement=1, noise_sigma=0.0,
                           convention=convention)
    solution = of.solve(scene, of.Nadler(), "implicit", exact_gradient=True)
    scores = of.score(solution, scene)
    assert scores.n_nodes == 3286
    assert scores.e_a < 1e-12 and scores.err < 1e-9


def test_noisy_truth_gives_the_expected_noise_level():
    """With Gaussian noise sigma on Q11 and Q12, |dT|_F = sqrt(n11^2 + n12^2) is Rayleigh with
    mean sigma sqrt(pi/2), so E_A ~ sigma sqrt(pi/2) mean(1/|T_true|_F)."""
    sigma = 0.03
    kwargs = dict(truth=of.Nadler(), seed=7, truth_scheme="implicit", refinement=1,
                  convention="long_axis")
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
