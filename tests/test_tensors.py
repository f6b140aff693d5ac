"""The tensor kernel: eq. 2.12's rate, zeta and the realisability check."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from orientflow import check_realisable, rate, zeta
from orientflow.tensors import ISOTROPIC

finite = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)


@settings(max_examples=60, deadline=None)
@given(X=arrays(float, (4, 3, 3), elements=finite), L=arrays(float, (4, 3, 3), elements=finite),
       lam=st.floats(-1.0, 1.0), psi=st.floats(0.0, 2.0))
def test_rate_preserves_symmetry_and_unit_trace(X, L, lam, psi):
    A = X @ np.swapaxes(X, -1, -2) + 1e-3 * np.eye(3)
    A /= np.trace(A, axis1=-2, axis2=-1)[:, None, None]
    dA = rate(A, L, lam, psi)
    scale = 1.0 + np.abs(L).max()
    assert np.abs(dA - np.swapaxes(dA, -1, -2)).max() <= 1e-12 * scale
    assert np.abs(np.trace(dA, axis1=-2, axis2=-1)).max() <= 1e-12 * scale


def test_rate_matches_the_written_out_equation_in_simple_shear():
    # L = [[0, g, 0], ...]: D12 = W12 = g/2, |D'| = g/sqrt(2).
    g, lam, psi = 2.0, 0.6, 0.3
    A = np.array([[0.5, 0.1, 0.0], [0.1, 0.3, 0.0], [0.0, 0.0, 0.2]])
    L = np.zeros((3, 3))
    L[0, 1] = g
    D = np.array([[0, g / 2, 0], [g / 2, 0, 0], [0, 0, 0]])
    W = np.array([[0, g / 2, 0], [-g / 2, 0, 0], [0, 0, 0]])
    A_dot_D = 2 * 0.1 * g / 2
    expected = (W @ A - A @ W + lam * (D @ A + A @ D - 2 * A_dot_D * A)
                - psi * g / np.sqrt(2) * (A - np.eye(3) / 3))
    np.testing.assert_allclose(rate(A, L, lam, psi), expected, atol=1e-15)
    # dA11/dt = 2 W12 A12 + lam (2 D12 A12 - 2 (A:D) A11) - psi |D'| (A11 - 1/3)
    assert np.isclose(rate(A, L, lam, psi)[0, 0],
                      0.2 + lam * (0.2 - 2 * 0.2 * 0.5) - psi * np.sqrt(2) * (0.5 - 1 / 3))


def test_rate_broadcasts_per_node_parameters():
    rng = np.random.default_rng(3)
    A = np.broadcast_to(ISOTROPIC, (5, 3, 3)) + 0.0
    L = rng.normal(size=(5, 3, 3))
    lam = np.linspace(-0.5, 0.5, 5)
    dA = rate(A, L, lam, 0.2)
    for k in range(5):
        np.testing.assert_allclose(dA[k], rate(A[k], L[k], lam[k], 0.2), atol=1e-15)


def test_zeta_equals_the_eigenvalue_formula(random_A):
    A = random_A(np.random.default_rng(1), (50,))
    a = np.linalg.eigvalsh(A)
    by_eigenvalues = np.sqrt(((a[:, 0] - a[:, 1]) ** 2 + (a[:, 1] - a[:, 2]) ** 2
                              + (a[:, 2] - a[:, 0]) ** 2) / 2)
    np.testing.assert_allclose(zeta(A), by_eigenvalues, atol=1e-14)
    assert zeta(ISOTROPIC) == 0.0
    assert np.isclose(zeta(np.diag([1.0, 0.0, 0.0])), 1.0)


def test_check_realisable_counts_failures_and_their_size(random_A):
    A = random_A(np.random.default_rng(2), (10,))
    assert check_realisable(A).ok
    bad = A.copy()
    bad[3] = np.diag([1.2, -0.1, -0.1])          # trace 1, eigenvalues out of [0, 1]
    bad[7, 0, 1] += 0.01                        # not symmetric
    bad[8] = np.nan
    report = check_realisable(bad)
    assert report.n_nodes == 10 and report.n_failing == 3
    assert np.flatnonzero(report.failing).tolist() == [3, 7, 8]
    assert np.isclose(report.min_eigenvalue, -0.1) and np.isclose(report.max_eigenvalue, 1.2)
    assert np.isclose(report.max_asymmetry, 0.01)
    assert "3 of 10" in str(report)


def test_planar_eigenvalue_shortcut_equals_lapack(random_A):
    A = random_A(np.random.default_rng(4), (200,))
    planar = A.copy()
    planar[:, 0:2, 2] = planar[:, 2, 0:2] = 0.0
    planar /= np.trace(planar, axis1=-2, axis2=-1)[:, None, None]
    general = planar.copy()
    general[0, 0, 2] = general[0, 2, 0] = 1e-300  # forces the LAPACK path for the whole batch
    a, b = check_realisable(planar), check_realisable(general)
    assert np.isclose(a.min_eigenvalue, np.linalg.eigvalsh(planar).min(), atol=1e-14)
    assert np.isclose(a.max_eigenvalue, np.linalg.eigvalsh(planar).max(), atol=1e-14)
    assert np.isclose(a.min_eigenvalue, b.min_eigenvalue, atol=1e-14)


def test_planar_check_flags_what_the_general_check_flags(random_A):
    A = random_A(np.random.default_rng(6), (6,))
    A[:, 0:2, 2] = A[:, 2, 0:2] = 0.0
    A /= np.trace(A, axis1=-2, axis2=-1)[:, None, None]
    A[1, 0, 1] += 0.02                          # asymmetric
    A[2] = np.diag([0.7, 0.4, -0.1])            # negative eigenvalue
    A[4, 0, 0] += 0.1                           # trace 1.1
    planar = check_realisable(A)
    general = A.copy()
    general[0, 0, 2] = general[0, 2, 0] = 1e-300
    reference = check_realisable(general)
    assert np.flatnonzero(planar.failing).tolist() == [1, 2, 4]
    np.testing.assert_array_equal(planar.failing, reference.failing)
    assert np.isclose(planar.max_asymmetry, 0.02) and np.isclose(planar.min_eigenvalue, -0.1)
    assert np.isclose(planar.max_trace_error, 0.1)
