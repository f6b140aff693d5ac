"""The plugin's law: hand-computed values, the eq. 3.20 range for any parameters in bounds,
and its config found through the Hydra search-path plugin."""

from __future__ import annotations

import numpy as np
import pytest
from orientflow_saturating_law import SaturatingZeta

ISOTROPIC = np.eye(3) / 3.0  # zeta = 0
ALIGNED = np.diag([1.0, 0.0, 0.0])  # zeta = 1
PLANAR = np.diag([0.5, 0.5, 0.0])  # zeta = 0.5


def test_hand_computed_values():
    law = SaturatingZeta(lam_b=0.5, psi_b=0.3)
    # Rice, r_g = 0.634: isotropic -> tanh(0.634 * 2.33), 0.85 exp(-4 * 0.634^2) * 1.3.
    lam, psi = law.evaluate(0.634, ISOTROPIC)
    assert lam == pytest.approx(0.9009458324152945, rel=1e-12)
    assert psi == pytest.approx(0.22135696262366245, rel=1e-12)
    # Aligned: the zeta terms vanish.
    lam, psi = law.evaluate(0.634, ALIGNED)
    assert lam == pytest.approx(0.821111564956513, rel=1e-12)
    assert psi == pytest.approx(0.1702745866335865, rel=1e-12)
    # Lentil, r_g = -0.475, zeta = 0.5: disorder (1 - zeta)^2 = 0.25.
    lam, psi = law.evaluate(-0.475, PLANAR)
    assert lam == pytest.approx(-0.7299521820872853, rel=1e-12)
    assert psi == pytest.approx(0.37057542900160917, rel=1e-12)


def test_broadcasts_over_nodes():
    A = np.stack([ISOTROPIC, ALIGNED, PLANAR]).reshape(3, 1, 3, 3)
    lam, psi = SaturatingZeta(lam_b=1.0).evaluate(0.3, A)
    assert lam.shape == psi.shape == (3, 1)
    assert lam[0, 0] > lam[2, 0] > lam[1, 0]  # more disorder, larger lam with lam_b > 0


def test_keeps_the_thesis_range_for_every_parameter_in_bounds():
    lower, upper = SaturatingZeta.bounds()
    rng = np.random.default_rng(3)
    corners = np.array(np.meshgrid(*zip(lower, upper, strict=True))).reshape(5, -1).T
    vectors = np.vstack([corners, rng.uniform(lower, upper, size=(200, 5))])
    orderings = np.stack([ISOTROPIC, ALIGNED, PLANAR])
    for vector in vectors:
        law = SaturatingZeta().with_vector(vector)
        for r_g in (-0.9, -0.475, 0.05, 0.634, 0.9):
            lam, psi = law.evaluate(r_g, orderings)
            assert np.all(np.abs(lam) < 1.0) and np.all(psi > 0.0)


def test_bounds_refuse_a_negative_psi():
    with pytest.raises(ValueError, match="psi_b=-1.0 is outside its bounds"):
        SaturatingZeta(psi_b=-1.0)


def test_config_is_found_through_the_search_path_plugin():
    from hydra import compose, initialize_config_module

    with initialize_config_module(config_module="orientflow.conf", version_base="1.3"):
        cfg = compose("config", overrides=["law=saturating_zeta"])
    assert cfg.law._target_ == "orientflow_saturating_law.SaturatingZeta"
    assert set(cfg.law) - {"_target_"} == set(SaturatingZeta.parameters)
    assert {k: cfg.law[k] for k in SaturatingZeta.parameters} == {
        k: p.default for k, p in SaturatingZeta.parameters.items()}
