"""Lifts 2D -> 3D, projection 3D -> 2D, visual form, principal angle, ordering, conventions."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from orientflow.projections import (
    lift,
    lift_fixed_share,
    lift_round_trip,
    lift_thesis,
    ordering_2d,
    principal_angle,
    project_2d,
    to_symmetry_axis,
    traceless_form,
    visual_form,
    wrap_axial,
)
from orientflow.tensors import check_realisable


def traceless(q11, q12):
    return np.array([[q11, q12], [q12, -q11]], dtype=float)


def oriented_2d(theta, gap):
    """Trace-1 2D tensor with eigenvalues (1 +- gap)/2, major axis at angle theta."""
    c, s = np.cos(theta), np.sin(theta)
    major, minor = np.array([c, s]), np.array([-s, c])
    return 0.5 * (1 + gap) * np.outer(major, major) + 0.5 * (1 - gap) * np.outer(minor, minor)


def test_visual_form_hand_values_and_inverse():
    Q = traceless(0.3, 0.4)  # |Q|_F = sqrt(2 * 0.25) = 0.7071
    T = visual_form(Q)
    np.testing.assert_allclose(T, [[0.5 + 0.3 / np.sqrt(2), 0.4 / np.sqrt(2)],
                                   [0.4 / np.sqrt(2), 0.5 - 0.3 / np.sqrt(2)]], atol=1e-15)
    assert np.trace(T) == pytest.approx(1.0)
    np.testing.assert_allclose(np.linalg.eigvalsh(T), [0.5 - np.sqrt(0.5) / 2,
                                                       0.5 + np.sqrt(0.5) / 2], atol=1e-15)
    assert ordering_2d(T) == pytest.approx(np.sqrt(0.5), abs=1e-15)
    np.testing.assert_allclose(traceless_form(T), Q, atol=1e-15)


def test_project_2d_splits_the_out_of_plane_share():
    A = np.array([[0.5, 0.1, 0.0], [0.1, 0.2, 0.0], [0.0, 0.0, 0.3]])
    np.testing.assert_allclose(project_2d(A), [[0.65, 0.1], [0.1, 0.35]], atol=1e-15)
    assert principal_angle(project_2d(A)) == pytest.approx(0.5 * np.arctan2(0.2, 0.3))


@pytest.mark.parametrize("theta", np.linspace(-np.pi / 2, np.pi / 2, 13)[1:])
def test_principal_angle_recovers_the_axis_in_its_range(theta):
    T = oriented_2d(theta, 0.6)
    assert principal_angle(T) == pytest.approx(theta, abs=1e-12)
    assert ordering_2d(T) == pytest.approx(0.6, abs=1e-14)


def test_principal_angle_of_an_exactly_vertical_axis_is_plus_half_pi():
    T = np.array([[0.2, -0.0], [-0.0, 0.8]])
    assert principal_angle(T) == pytest.approx(np.pi / 2)
    assert principal_angle(np.eye(2) / 2) == 0.0


def test_wrap_axial_hand_values():
    angles = np.array([0.9, -0.6, 0.5, -0.5, 1.5, 0.2]) * np.pi
    np.testing.assert_allclose(wrap_axial(angles),
                               np.array([-0.1, 0.4, -0.5, -0.5, -0.5, 0.2]) * np.pi, atol=1e-14)


def test_conventions_turn_oblate_long_axes_and_spectral_axes():
    Q = traceless(0.2, 0.1)
    rice, lentil = 0.634, -0.475
    np.testing.assert_array_equal(to_symmetry_axis(Q, rice, "symmetry_axis"), Q)
    np.testing.assert_array_equal(to_symmetry_axis(Q, rice, "long_axis"), Q)
    np.testing.assert_array_equal(to_symmetry_axis(Q, lentil, "long_axis"), -Q)
    np.testing.assert_array_equal(to_symmetry_axis(Q, rice, "spectral"), -Q)
    np.testing.assert_array_equal(to_symmetry_axis(Q, lentil, "spectral"), Q)
    with pytest.raises(ValueError, match="measurement convention must be one of"):
        to_symmetry_axis(Q, rice, "major")


def test_flat_lentils_symmetry_axis_vertical_long_axis_horizontal():
    # Lentils lying flat: thickness (symmetry) axis vertical (y), so their image long axis
    # is horizontal.
    A = np.diag([0.15, 0.7, 0.15])
    Q_symmetry = traceless_form(project_2d(A))
    assert principal_angle(visual_form(Q_symmetry)) == pytest.approx(np.pi / 2)
    Q_long = to_symmetry_axis(Q_symmetry, -0.475, "long_axis")
    assert principal_angle(visual_form(Q_long)) == pytest.approx(0.0)
    assert ordering_2d(visual_form(Q_long)) == pytest.approx(ordering_2d(project_2d(A)))


def test_thesis_lift_hand_values_and_flags_negative_A33():
    Q = np.stack([traceless(0.2, 0.1), traceless(-0.2, 0.1)])
    result = lift_thesis(Q)
    np.testing.assert_allclose(result.A[0], [[0.5, 0.1, 0], [0.1, 0.1, 0], [0, 0, 0.4]],
                               atol=1e-15)
    np.testing.assert_allclose(result.A[1], [[0.5, 0.1, 0], [0.1, 0.9, 0], [0, 0, -0.4]],
                               atol=1e-15)
    np.testing.assert_allclose(np.trace(result.A, axis1=1, axis2=2), 1.0, atol=1e-15)
    np.testing.assert_array_equal(result.non_realisable, [False, True])
    assert result.n_non_realisable == 1
    assert lift(Q, "thesis").n_non_realisable == 1


@settings(max_examples=60, deadline=None)
@given(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(0.0, 1.0))
def test_fixed_share_lift_is_always_realisable(q11, q12, share):
    Q = traceless(q11, q12)
    result = lift_fixed_share(Q, out_of_plane=share)
    assert check_realisable(result.A, tol=1e-12).ok
    assert result.A[2, 2] == pytest.approx(share)
    assert bool(result.clipped) == (np.sqrt(2 * (q11**2 + q12**2)) > 1.0)
    if ordering_2d(visual_form(Q)) > 1e-6 and share < 0.99:
        angle_change = wrap_axial(principal_angle(project_2d(result.A))
                                  - principal_angle(visual_form(Q)))
        assert abs(angle_change) < 1e-9


def test_fixed_share_lift_without_out_of_plane_share_inverts_the_projection():
    Q = np.stack([traceless(0.3, -0.2), traceless(-0.1, 0.05)])
    result = lift(Q, "fixed_share", out_of_plane=0.0)
    np.testing.assert_allclose(project_2d(result.A), visual_form(Q), atol=1e-15)
    assert result.n_non_realisable == 0
    with pytest.raises(ValueError, match="lift method must be one of"):
        lift(Q, "magic")


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 1.0), st.floats(-np.pi, np.pi), st.floats(0.0, 1.0))
def test_round_trip_lift_inverts_the_projection_and_is_realisable(gap, theta, fraction):
    """For every realisable measured T (any gap in [0, 1], any angle) and any fraction:
    project_2d(lift(T)) == T to round-off, the lift is realisable, A33 = f * 2 lambda_min."""
    T = oriented_2d(theta, gap)
    result = lift_round_trip(traceless_form(T), fraction)
    np.testing.assert_allclose(project_2d(result.A), T, rtol=0, atol=1e-14)
    assert check_realisable(result.A, tol=1e-12).ok and result.n_non_realisable == 0
    assert result.A[2, 2] == pytest.approx(fraction * (1.0 - gap), abs=1e-14)
    assert not result.clipped


def test_round_trip_lift_defaults_to_the_uniaxial_tensor_and_reports_clipped_nodes():
    T = oriented_2d(0.3, 0.5)
    A = lift(traceless_form(T)).A  # default: round_trip, f = 1/3
    eigenvalues = np.linalg.eigvalsh(A)
    # Uniaxial about the measured in-plane axis: the two minor eigenvalues are equal.
    assert eigenvalues[0] == pytest.approx(eigenvalues[1], abs=1e-14)
    assert eigenvalues[2] == pytest.approx(0.75 - 0.25 / 3, abs=1e-14)
    # A noisy node with |Q|_F > 1 is not realisable: clipped to |Q|_F = 1 and reported.
    Q = np.stack([traceless(0.8, 0.0), traceless(0.1, 0.2)])
    result = lift_round_trip(Q, 0.5)
    np.testing.assert_array_equal(result.clipped, [True, False])
    assert result.report() == {"method": "round_trip", "fraction": 0.5, "n_nodes": 2,
                               "n_clipped": 1, "n_non_realisable": 0}
    np.testing.assert_allclose(ordering_2d(project_2d(result.A[0])), 1.0, atol=1e-14)
    np.testing.assert_allclose(project_2d(result.A[1]), visual_form(Q[1]), atol=1e-15)
    with pytest.raises(ValueError, match="fraction must be in"):
        lift_round_trip(Q, 1.5)


def test_fixed_share_lift_does_not_round_trip():
    """Its defect, stated in its docstring: the projection's gap is (1 - A33) times T's."""
    T = oriented_2d(0.2, 0.6)
    result = lift_fixed_share(traceless_form(T), out_of_plane=1 / 3)
    assert ordering_2d(project_2d(result.A)) == pytest.approx(0.6 * 2 / 3, abs=1e-14)
