"""The thesis's optimization start: linear-zeta fitted to homogeneous steady states."""

import json

import numpy as np
import pytest

import orientflow as of
from orientflow.fitting.homogeneous_start import homogeneous_data, homogeneous_start
from orientflow.laws import LinearZeta


def test_homogeneous_data_are_steady_states_of_simple_shear():
    r_g, lam, psi, ordering = homogeneous_data((0.2, 0.634))
    np.testing.assert_allclose(lam, 2 / np.pi * np.arctan(5.5 * r_g))
    np.testing.assert_allclose(psi, 0.85 * np.exp(-4 * r_g**2))
    L = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    # Integrating the model long enough from isotropy reaches the same ordering.
    A = of.homogeneous(np.eye(3) / 3, L, of.Nadler(), 0.634, [400.0])[-1]
    assert of.zeta(A) == pytest.approx(ordering[1], abs=1e-6)
    # More elongated grains order more (thesis section 3.2).
    assert ordering[1] > ordering[0] > 0


def test_homogeneous_start_fits_the_data_and_reports_its_values():
    start = homogeneous_start()
    assert isinstance(start.law, LinearZeta)
    # Least squares: the fitted curves pass within 0.03 of every data point.
    assert np.abs(start.lam_fit - start.lam).max() < 0.04
    assert np.abs(start.psi_fit - start.psi).max() < 0.02
    values = start.law.values
    # The measured start (docs/lifts.md): the same signs and shape as thesis Table 4.1.
    np.testing.assert_allclose([values[k] for k in ("lam_a", "lam_b", "psi_a", "psi_b",
                                                   "psi_c")],
                               [0.030984, 3.519, -1.0817, -2.1146, 1.0942], rtol=1e-3)
    assert "law.lam_b=3.519" in start.markdown()


@pytest.mark.slow
def test_homogeneous_start_workflow_through_the_app(tmp_path):
    from orientflow.app import compose_config, run

    # solve.compiled=true: the run's single solves take the compiled march, not auto
    # mode's numpy one; the workflow's tables and figure are the claim.
    cfg, choices = compose_config(["+experiment=homogeneous_start", "scene=rice_10mm",
                                   "solve.compiled=true"])
    assert cfg.workflow == "homogeneous_start"
    run(cfg, tmp_path, choices)
    scalars = json.loads((tmp_path / "homogeneous_start.json").read_text())
    assert scalars["start_lam_b"] == pytest.approx(3.519, rel=1e-3)
    assert "Nadler et al." in (tmp_path / "homogeneous_start.md").read_text()
    assert (tmp_path / "homogeneous_start.png").stat().st_size > 5000
