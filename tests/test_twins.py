"""Twin experiments on the whole pipeline with the packaged scenes' truth law (SceneTruth).

Coarse analytic hoppers (16 x 24 nodes at 8.6 mm, the whole grid scored) for rice and
lentils at two outlets are measured like the packaged scenes: the truth's 2D projection plus
Gaussian noise on Q11 and Q12, PIV-like noise on the velocity, and the inlet lifted from the
measured first row.  The app's solve options are used (scheme, gradient estimator)."""

from __future__ import annotations

import numpy as np
import pytest

import orientflow as of
from orientflow.fitting.driver import fit
from orientflow.fitting.inlet import prepare_inlets
from orientflow.gradients import piv_noise
from orientflow.optimizers import NelderMead
from orientflow.projections import project_2d, traceless_form
from orientflow.scenes.importers import from_arrays
from orientflow.synthetic.truth import SceneTruth

RICE_R_G, LENTIL_R_G = 0.634, -0.475
TRUTH = SceneTruth()
FREE = ["lam_0", "lam_1", "psi_0", "psi_1"]


@pytest.fixture(scope="module")
def options():
    from orientflow.app import compose_config
    from orientflow.experiment.build import build_scheme, solve_options

    cfg, _ = compose_config([])
    return solve_options(cfg, build_scheme(cfg.scheme))


def twin(r_g, outlet, options, q_noise=0.0, v_noise=0.0, seed=0):
    """A coarse hopper measured from TRUTH's solution, imported with a lifted inlet."""
    clean = of.kinematic_hopper(nx=16, ny=24, spacing=8.6, r_g=r_g, outlet_width=outlet,
                                inlet_eigenvalues=(0.55, 0.15, 0.30), name=f"{r_g}_{outlet}")
    Q = traceless_form(project_2d(of.solve(clean, TRUTH, **options).A))
    rng = np.random.default_rng(seed)
    q11, q12 = (Q[..., 0, 0] + q_noise * rng.standard_normal(clean.shape),
                Q[..., 0, 1] + q_noise * rng.standard_normal(clean.shape))
    u, v = piv_noise(clean.u, clean.v, absolute=v_noise, seed=seed + 1)
    return from_arrays(clean.x, clean.y, u, v, q11, q12, r_g, convention="symmetry_axis",
                       name=clean.name)


def law_curves(law, r_g, zetas):
    A = np.array([np.diag([1 / 3 + 2 * t / 3, 1 / 3 - t / 3, 1 / 3 - t / 3]) for t in zetas])
    return np.array(law(r_g, A))


def test_noise_free_twins_score_the_true_law_near_zero(options):
    for r_g in (RICE_R_G, LENTIL_R_G):
        scene = prepare_inlets([twin(r_g, 10.0, options)], TRUTH, options, "fit")[0]
        scores = of.score(of.solve(scene, TRUTH, **options), scene)
        assert scores.e_a < 0.002, (r_g, scores.e_a)
        # The twin's inlet has f = 0.30 / (2 * 0.15 + 0.30) = 0.5.
        assert scene.provenance["inlet_lift"]["fraction"] == pytest.approx(0.5, abs=0.02)


@pytest.mark.slow
def test_noisy_joint_fit_on_the_packaged_scenes_recovers_the_truth_within_band(options):
    """The four thesis scenes as shipped (Q noise 0.02, PIV-like velocity noise 0.5 % of
    max |v|, inlet lifted from the noisy first row, f estimated for the start law and again
    for the fitted law): the joint fit of lam_0 and psi_0 (lam_1, psi_1, psi_q, psi_r held)
    from 20-30 % off recovers the law within |d lam| < 0.05 and |d psi| < 0.02 over zeta in
    [0.3, 0.8], the orderings the scenes hold (measured: lam_0 2.39, psi_0 0.113; 0.041 and
    0.013, the worst at zeta = 0.3 for lentils).  The four-parameter fit and the bias of each
    lift are in benchmarks/lift_bias.py (docs/lifts.md): lam_0 and lam_1 trade along a
    valley (only s = lam_0 + lam_1 zeta near the data's zeta is determined), so the band is
    stated on the law, not on the parameters."""
    scenes = [of.load_scene(name) for name in ("rice_10mm", "rice_15mm", "lentil_10mm",
                                               "lentil_15mm")]
    # The compiled march for every solve: the inlet estimates' single solves (about 13 per
    # scene and law, two laws) and the truth's four ran on the numpy path in auto mode, 25 of
    # the test's 31 s of CPU; the fit's batches were compiled already.  The kernels march
    # the same model (tests/test_kernels.py compares the two paths): the fit's best value
    # moved by 1e-17 and the law's deviations not at all.
    options = {**options, "compiled": True}
    start = SceneTruth(lam_0=2.2, psi_0=0.13)
    prepared = prepare_inlets(scenes, start, options, "fit")
    # uncertainty=False: nothing here asserts the local uncertainty (tests/test_uncertainty.py
    # does), and over the two law parameters and four inlet fractions it cost about as many
    # solves as the fit (it runs after the fit, so the fit and its result are unchanged).
    result = fit(prepared, start, NelderMead(budget=40), free=["lam_0", "psi_0"],
                 objective="e_a", solve_options=options, progress_interval_s=None,
                 uncertainty=False)
    law = result.best_law
    zetas = np.linspace(0.3, 0.8, 6)
    for r_g in (RICE_R_G, LENTIL_R_G):
        deviation = np.abs(law_curves(law, r_g, zetas) - law_curves(TRUTH, r_g, zetas))
        assert deviation[0].max() < 0.05 and deviation[1].max() < 0.02, (r_g, law, deviation)
    # The fit explains the data about as well as the truth does, not better than noise.
    truth_scenes = prepare_inlets(scenes, TRUTH, options, "fit")
    truth_value = np.mean([of.score(of.solve(s, TRUTH, **options), s).e_a
                           for s in truth_scenes])
    assert 0.9 * truth_value < result.best_value < 1.1 * truth_value
