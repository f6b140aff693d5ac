"""Err (thesis 3.3) and E_A (eq. 4.5) against hand-computed values on small tensors."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from orientflow import Scene, Solution, score, score_many
from orientflow.projections import traceless_form
from orientflow.solution import Diagnostics

SHAPE = (3, 4)


def rotated_2d(theta, gap):
    c, s = np.cos(theta), np.sin(theta)
    major, minor = np.array([c, s]), np.array([-s, c])
    return 0.5 * (1 + gap) * np.outer(major, major) + 0.5 * (1 - gap) * np.outer(minor, minor)


def small_scene(measurement, r_g=0.5, convention="symmetry_axis", window=None, valid=None):
    ny, nx = SHAPE
    A_inlet = np.tile(np.diag([0.5, 0.2, 0.3]), (nx, 1, 1))
    return Scene(x=np.arange(nx) * 2.0, y=np.arange(ny) * 2.0, u=np.zeros(SHAPE),
                 v=np.ones(SHAPE), r_g=r_g, A_inlet=A_inlet, name="small",
                 measurement=measurement, window=window, measurement_convention=convention,
                 measurement_valid=valid)


def solution_of(A, valid=None):
    valid = np.ones(SHAPE, dtype=bool) if valid is None else valid
    return Solution(A=A, valid=valid, stagnant=np.zeros(SHAPE, dtype=bool),
                    diagnostics=Diagnostics())


def model_field(theta, gap, out_of_plane=0.2):
    """3D tensors whose eq. 4.1 projection is rotated_2d(theta, gap)."""
    A = np.zeros((*SHAPE, 3, 3))
    A[..., :2, :2] = rotated_2d(theta, gap) - 0.5 * out_of_plane * np.eye(2)
    A[..., 2, 2] = out_of_plane
    return A


def measured_field(theta, gap):
    return np.broadcast_to(traceless_form(rotated_2d(theta, gap)), (*SHAPE, 2, 2)).copy()


def test_axial_wrap_around_case_by_hand():
    # Model axis at +1.4 rad, measured at -1.4 rad: they differ by 0.3416 rad, not 2.8.
    theta_m, theta_e, gap_m, gap_e = 1.4, -1.4, 0.5, 0.3
    scores = score(solution_of(model_field(theta_m, gap_m)),
                   small_scene(measured_field(theta_e, gap_e)))
    d_theta = 2.8 - np.pi
    node_err = abs(d_theta) / (2 * np.pi) + abs(gap_m - gap_e)
    assert node_err == pytest.approx(0.0543658 + 0.2, abs=1e-6)
    assert scores.n_nodes == 12
    assert scores.err == pytest.approx(12 * node_err, rel=1e-12)
    assert scores.err_theta == pytest.approx(12 * abs(d_theta) / (2 * np.pi), rel=1e-12)
    # T = I/2 + (gap/2) n(theta), n:n' = 2 cos(2 (theta - theta')), |n|^2 = 2.
    difference_sq = 2 * (0.15**2 + 0.25**2 - 2 * 0.15 * 0.25 * np.cos(2 * (theta_e - theta_m)))
    e_a = np.sqrt(difference_sq) / np.sqrt(0.5 + 2 * 0.15**2)
    assert scores.e_a == pytest.approx(e_a, rel=1e-12)
    np.testing.assert_allclose(scores.theta_model, theta_m, atol=1e-12)
    np.testing.assert_allclose(scores.theta_measured, theta_e, atol=1e-12)
    np.testing.assert_allclose(scores.zeta_measured, gap_e, atol=1e-12)
    np.testing.assert_allclose(scores.err_map, node_err, rtol=1e-12)


def test_identical_fields_score_zero_and_isotropic_denominator():
    A = model_field(0.3, 0.4)
    scores = score(solution_of(A), small_scene(measured_field(0.3, 0.4)))
    assert scores.err == pytest.approx(0.0, abs=1e-12)
    assert scores.e_a == pytest.approx(0.0, abs=1e-12)
    # Isotropic measurement: |T_exp|_F = 1/sqrt(2); model gap 0.4 at 0 rad differs by
    # 0.2 n, |0.2 n|_F = 0.2 sqrt(2), so E_A = 0.4.
    isotropic = score(solution_of(model_field(0.0, 0.4)), small_scene(np.zeros((*SHAPE, 2, 2))))
    assert isotropic.e_a == pytest.approx(0.4, rel=1e-12)
    assert isotropic.err_zeta == pytest.approx(12 * 0.4, rel=1e-12)


def test_window_valid_and_measured_masks_select_the_scored_nodes():
    A = model_field(0.0, 0.5)
    A[0, 0] = model_field(1.0, 0.1)[0, 0]  # a wrong node outside what is scored
    valid = np.ones(SHAPE, dtype=bool)
    valid[1, 1] = False
    measured = np.ones(SHAPE, dtype=bool)
    measured[2, 3] = False
    A[1, 1] = A[0, 0]
    A[2, 3] = A[0, 0]
    scene = small_scene(measured_field(0.0, 0.5), window=(0, 3, 1, 4), valid=measured)
    scores = score(solution_of(A, valid), scene)
    assert scores.n_nodes == 9 - 2
    assert scores.err == pytest.approx(0.0, abs=1e-12)
    assert np.isnan(scores.err_map[0, 0]) and np.isnan(scores.e_a_map[1, 1])
    assert np.isnan(scores.e_a_map[2, 3]) and scores.e_a_map[0, 1] == pytest.approx(0.0)
    assert not scores.scored[0, 0] and scores.scored[2, 2]


def test_long_axis_measurement_of_oblate_grains_is_turned_before_comparing():
    A = model_field(np.pi / 2, 0.4)  # symmetry axes vertical, as of lentils lying flat
    symmetry = measured_field(np.pi / 2, 0.4)
    long_axis = measured_field(0.0, 0.4)  # their image long axes are horizontal
    as_long = score(solution_of(A), small_scene(long_axis, r_g=-0.475, convention="long_axis"))
    assert as_long.e_a == pytest.approx(0.0, abs=1e-12)
    assert as_long.err == pytest.approx(0.0, abs=1e-12)
    wrong = score(solution_of(A), small_scene(long_axis, r_g=-0.475))
    assert wrong.err_theta == pytest.approx(12 * 0.25, rel=1e-9)  # 90 degrees off
    spectral = score(solution_of(A), small_scene(symmetry, r_g=-0.475, convention="spectral"))
    assert spectral.e_a == pytest.approx(0.0, abs=1e-12)


def test_no_measurement_gives_none_and_score_many_skips_it():
    A = model_field(0.0, 0.5)
    measured = small_scene(measured_field(0.0, 0.3))
    unmeasured = small_scene(None)
    assert score(solution_of(A), unmeasured) is None
    many = score_many([solution_of(A)] * 3, [measured, unmeasured, measured])
    single = score(solution_of(A), measured)
    assert many.per_scene[1] is None and many.n_scored == 2
    assert many.err_sum == pytest.approx(2 * single.err)
    assert many.e_a_mean == pytest.approx(single.e_a)
    assert many.scalars()["err/small"] == pytest.approx(single.err)
    assert single.scalars()["e_a_percent"] == pytest.approx(100 * single.e_a)
    with pytest.raises(ValueError, match="one solution per scene"):
        score_many([solution_of(A)], [measured, measured])


@settings(max_examples=40, deadline=None)
@given(st.floats(-np.pi, np.pi), st.floats(-np.pi, np.pi), st.floats(0.05, 0.95),
       st.floats(0.05, 0.95), st.floats(-np.pi, np.pi))
def test_scores_are_axial_and_frame_independent(theta_m, theta_e, gap_m, gap_e, turn):
    """Angles differing by pi are the same axis; turning both fields changes nothing; the
    angle term of a node never exceeds 1/4 (a right angle).  Gaps start at 0.05 because an
    isotropic tensor has no axis (its angle is set to 0, so Err jumps there)."""
    base = score(solution_of(model_field(theta_m, gap_m)),
                 small_scene(measured_field(theta_e, gap_e)))
    flipped = score(solution_of(model_field(theta_m + np.pi, gap_m)),
                    small_scene(measured_field(theta_e - np.pi, gap_e)))
    turned = score(solution_of(model_field(theta_m + turn, gap_m)),
                   small_scene(measured_field(theta_e + turn, gap_e)))
    for other in (flipped, turned):
        assert other.err == pytest.approx(base.err, abs=1e-8)
        assert other.e_a == pytest.approx(base.e_a, abs=1e-10)
    assert base.err_theta <= 12 * 0.25 + 1e-12
    assert base.err_zeta == pytest.approx(12 * abs(gap_m - gap_e), abs=1e-10)
