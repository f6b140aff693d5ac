"""The streamline reference: convergence in its tolerance, agreement with refined marches,
exclusions, caching, and the error measure."""

from __future__ import annotations

import numpy as np
import pytest

import orientflow as of
from orientflow.reference import (
    ReferenceError,
    reference_solution,
    solution_error,
)
from orientflow.scenes.hopper import inlet_orientation

SPACING = 1.712


def hopper(coarsening: float, **options) -> of.Scene:
    """The thesis hopper's extent on a grid of spacing ``coarsening * 1.712`` mm."""
    nx, ny = int(round(77 / coarsening)) + 1, int(round(118 / coarsening)) + 1
    return of.kinematic_hopper(nx=nx, ny=ny, spacing=SPACING * coarsening, **options)


def box(scene: of.Scene, X: tuple[float, float], above: tuple[float, float]) -> np.ndarray:
    """Nodes with offset X from the outlet centre and height above the last row in ranges."""
    x_off = scene.x - scene.x.mean()
    h = scene.y[-1] - scene.y
    return (((h >= above[0]) & (h <= above[1]))[:, None]
            & ((x_off >= X[0]) & (x_off <= X[1]))[None, :])


def test_tolerance_study_converges():
    scene = hopper(4.0)
    # From the outlet rows (fast, strongly sheared flow) to mid-height, across the channel.
    nodes = box(scene, (-30.0, 30.0), (5.0, 120.0)) & (np.arange(scene.shape[0]) % 3 == 0
                                                       )[:, None]
    fields = {rtol: reference_solution(scene, of.Nadler(), nodes=nodes, rtol=rtol,
                                       atol=rtol * 1e-2, cache_dir=False)
              for rtol in (1e-5, 1e-7, 1e-9, 1e-11)}
    finest = fields[1e-11]
    assert finest.computed.sum() >= 40
    assert finest.computed.sum() + finest.excluded_stagnant.sum() == nodes.sum()
    gaps = [np.nanmax(np.abs(fields[r].A - finest.A)) for r in (1e-5, 1e-7, 1e-9)]
    # Each 100-fold tightening shrinks the gap at least 20-fold, down to below 1e-9.
    assert gaps[0] < 1e-4
    assert gaps[1] < gaps[0] / 20 and gaps[2] < gaps[1] / 20
    assert gaps[2] < 1e-9
    assert finest.info["max_landing_error_mm"] < 1e-6


def test_reference_is_realisable_and_traceless_deviation():
    scene = hopper(4.0, r_g=-0.475)
    reference = reference_solution(scene, of.LinearZeta(), cache_dir=False,
                                   nodes=box(scene, (-40.0, 40.0), (0.0, 200.0))
                                   & (np.arange(scene.shape[1]) % 3 == 0)[None, :])
    assert reference.computed.sum() > 100
    A = reference.A[reference.computed]
    assert np.abs(np.trace(A, axis1=-2, axis2=-1) - 1).max() < 1e-9
    assert np.linalg.eigvalsh(A)[:, 0].min() > 0.0
    assert np.abs(A[:, 0, 2]).max() == 0.0 and np.abs(A[:, 1, 2]).max() == 0.0


def test_inlet_row_is_the_exact_inlet_and_stagnant_nodes_are_excluded():
    scene = hopper(4.0)
    # The inlet row and the bottom rows, where the corners are stagnant.
    everything = np.zeros(scene.shape, bool)
    everything[[0, -3, -2, -1]] = True
    reference = reference_solution(scene, of.Nadler(), nodes=everything, cache_dir=False)
    expected = inlet_orientation(scene.x - scene.x.mean(), 130.0, (0.6, 0.25, 0.15), 0.15)
    np.testing.assert_array_equal(reference.A[0], expected)
    stagnant = everything & (scene.v <= 1e-3 * scene.v.max())
    assert stagnant.sum() > 10
    np.testing.assert_array_equal(reference.excluded_stagnant, stagnant)
    assert not reference.computed[stagnant].any()
    excluded = (reference.excluded_stagnant | reference.excluded_streamline
                | reference.excluded_failed)
    np.testing.assert_array_equal(reference.computed, everything & ~excluded)
    assert "stagnant" in reference.summary()


def test_crank_nicolson_converges_to_the_reference_at_second_order():
    law = of.Nadler()
    errors = []
    for coarsening in (2.0, 1.0, 0.5):
        scene = hopper(coarsening)
        nodes = box(scene, (-5.0, 5.0), (80.0, 100.0))
        reference = reference_solution(scene, law, nodes=nodes, cache_dir=False)
        solution = of.solve(scene, law, "crank_nicolson")
        errors.append(solution_error(solution.A, solution.valid, reference).mean_frobenius)
    assert errors[0] > errors[1] > errors[2]
    # Halving the spacing cuts the error by 4 once asymptotic (2nd order; measured 3.3 from
    # x2 to x1 and 4.09 from x1 to x0.5): the reference is the limit the march converges to.
    assert errors[0] / errors[1] > 3.0
    assert 3.7 < errors[1] / errors[2] < 4.5


def test_cache_round_trip(tmp_path):
    scene = hopper(4.0)
    first = reference_solution(scene, of.Nadler(), cache_dir=tmp_path,
                               nodes=box(scene, (-20, 20), (20, 60)))
    files = list(tmp_path.iterdir())
    assert len(files) == 1
    again = reference_solution(scene, of.Nadler(), cache_dir=tmp_path,
                               nodes=box(scene, (-20, 20), (20, 60)))
    np.testing.assert_array_equal(first.A, again.A)
    np.testing.assert_array_equal(first.computed, again.computed)
    assert again.info == first.info
    # A different law or tolerance is a different entry.
    reference_solution(scene, of.Nadler(), cache_dir=tmp_path, rtol=1e-8,
                       nodes=box(scene, (-20, 20), (20, 60)))
    assert len(list(tmp_path.iterdir())) == 2


def test_non_analytic_scene_is_refused():
    scene = hopper(4.0)
    plain = of.Scene(x=scene.x, y=scene.y, u=scene.u, v=scene.v, r_g=scene.r_g,
                     A_inlet=scene.A_inlet, name="measured")
    with pytest.raises(ReferenceError, match="not an analytic kinematic_hopper scene"):
        reference_solution(plain, of.Nadler(), cache_dir=False)
    with pytest.raises(ReferenceError, match="boolean mask of shape"):
        reference_solution(scene, of.Nadler(), nodes=np.ones((3, 3), bool), cache_dir=False)


def test_solution_error_wraps_angles_axially():
    def planar(angle: float) -> np.ndarray:
        c, s = np.cos(angle), np.sin(angle)
        A = np.zeros((3, 3))
        A[:2, :2] = 0.6 * np.outer([c, s], [c, s]) + 0.3 * np.outer([-s, c], [-s, c])
        A[2, 2] = 0.1
        return A

    scene = hopper(4.0)
    reference = reference_solution(scene, of.Nadler(), cache_dir=False,
                                   nodes=box(scene, (-5, 5), (50, 60)))
    mask = reference.computed
    reference.A[mask] = planar(np.pi / 2 - 0.01)
    A = np.zeros(scene.shape + (3, 3))
    A[mask] = planar(-np.pi / 2 + 0.01)
    error = solution_error(A, np.ones(scene.shape, bool), reference)
    assert error.max_theta == pytest.approx(0.02, abs=1e-9)
    assert error.max_zeta == pytest.approx(0.0, abs=1e-12)
    assert error.n_nodes == mask.sum()
    with pytest.raises(ReferenceError, match="share no trusted node"):
        solution_error(A, np.zeros(scene.shape, bool), reference)


def test_reference_matches_the_linearised_model_integrated_independently():
    """For the A-independent Nadler law, A = B / tr B with dB/dt = M B + B M^T + c tr(B) I
    (docs/model.md section 6): integrating B along the same streamlines, with no use of
    orientflow.tensors.rate, gives the reference's A."""
    from scipy.integrate import solve_ivp

    from orientflow.scenes.hopper import hopper_velocity

    scene = hopper(4.0)
    nodes = box(scene, (-12.0, 12.0), (30.0, 80.0))
    reference = reference_solution(scene, of.Nadler(), nodes=nodes, cache_dir=False)
    lam, psi = of.Nadler()(scene.r_g, np.eye(3) / 3)
    x_centre, z0 = scene.x.mean(), 1.712 + scene.y[-1]
    rows, cols = np.nonzero(reference.computed)
    assert rows.size >= 20
    for i, j in zip(rows[::3], cols[::3], strict=True):
        def streamline(y, x):
            u, v, _ = hopper_velocity(x - x_centre, z0 - y, 130.0, 10.0, 2.0, 10.0)
            return u / v

        foot = solve_ivp(streamline, (scene.y[i], 0.0), [scene.x[j]], rtol=1e-11,
                         atol=1e-11).y[0, -1]

        def linear(y, state):
            u, v, L = hopper_velocity(state[0] - x_centre, z0 - y, 130.0, 10.0, 2.0, 10.0)
            L = L.reshape(3, 3)
            D, W = 0.5 * (L + L.T), 0.5 * (L - L.T)
            B = state[1:].reshape(3, 3)
            dev = D - np.trace(D) / 3 * np.eye(3)
            M = W + lam * D
            c = psi * np.sqrt((dev * dev).sum()) / 3
            dB = M @ B + B @ M.T + c * np.trace(B) * np.eye(3)
            return np.concatenate([np.atleast_1d(u / v), (dB / v).ravel()]).ravel()

        start = np.concatenate([[foot], inlet_orientation(np.array([foot - x_centre]), 130.0,
                                                          (0.6, 0.25, 0.15), 0.15).ravel()])
        end = solve_ivp(linear, (0.0, scene.y[i]), start, rtol=1e-11, atol=1e-12,
                        method="DOP853").y[:, -1]
        B = end[1:].reshape(3, 3)
        np.testing.assert_allclose(B / np.trace(B), reference.A[i, j], atol=1e-8)
