"""The semi-Lagrangian reaction step is exact for frozen coefficients at any step length.

One reaction step of the scheme (numpy and compiled paths) against the exact solution of
eq. 2.12 with constant ``(L, lam, psi)``: the 9x9 matrix exponential of the linear model on
the unnormalised ``B`` (``A = B / tr B``), by scipy.  The step length runs from
``|D'| t = 0.01`` to 100, far into the range where ``psi |D'| t`` is large and a split step
(relaxation, congruence, relaxation) collapses to ``I/3``.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

import orientflow as of
from orientflow.kinematics import PlanarRates
from orientflow.reference import reference_solution
from orientflow.schemes import kernels
from orientflow.schemes import semi_lagrangian as sl
from orientflow.schemes.spaces import GeneralSpace, PlanarSpace
from orientflow.tensors import zeta as ordering

PLANAR, GENERAL = PlanarSpace(), GeneralSpace()
DEV_T = np.geomspace(0.01, 100.0, 13)
# Flows (L, 1/s): simple shear, planar extension, a rotation-dominated flow, and an
# axisymmetric one with hoop rate L33 (compressible in the meridional plane).
FLOWS = {
    "simple shear": np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]),
    "extension": np.diag([0.7, -0.7, 0.0]),
    "rotation-dominated": np.array([[0.1, 1.0, 0.0], [-0.8, -0.1, 0.0], [0.0, 0.0, 0.0]]),
    "axisymmetric": np.array([[-0.2, 0.3, 0.0], [0.1, 0.5, 0.0], [0.0, 0.0, -0.3]]),
}
# (lam, psi): Nadler's law for rice and lentil, and a strongly aligning constant law.
PARAMETERS = [tuple(float(v) for v in of.Nadler()(r_g, None)) for r_g in (0.634, -0.475)]
PARAMETERS.append((0.95, 0.05))
# An isotropic, a general and a perfectly aligned (rank one) start, all planar.
STARTS = [np.eye(3) / 3.0, np.array([[0.5, 0.15, 0.0], [0.15, 0.3, 0.0], [0.0, 0.0, 0.2]]),
          np.diag([1.0, 0.0, 0.0])]


def _exact(A0: np.ndarray, L: np.ndarray, lam: float, psi: float, t: float) -> np.ndarray:
    """``A(t)`` from ``vec(B)``'s 9x9 operator ``M (x) I + I (x) M - c I + (c/3) vec(I)
    vec(I)^T`` (``M = W + lam D``, ``c = psi |D'|``), by scipy's expm, for starts ``A0``
    ``(k, 3, 3)``; ``(k, 3, 3)``."""
    D, W = 0.5 * (L + L.T), 0.5 * (L - L.T)
    M = W + lam * D
    c = psi * np.linalg.norm(D - np.trace(D) / 3.0 * np.eye(3))
    identity = np.eye(3)
    K = (np.kron(M, identity) + np.kron(identity, M) - c * np.eye(9)
         + (c / 3.0) * np.outer(identity.ravel(), identity.ravel()))
    B = (scipy.linalg.expm(K * t) @ A0.reshape(-1, 9).T).T.reshape(A0.shape)
    return B / np.trace(B, axis1=-2, axis2=-1)[:, None, None]


def _times(L: np.ndarray) -> np.ndarray:
    D = 0.5 * (L + L.T)
    return DEV_T / np.linalg.norm(D - np.trace(D) / 3.0 * np.eye(3))


def _numpy_step(A0: np.ndarray, L: np.ndarray, lam: float, psi: float, t: np.ndarray,
                planar: bool) -> np.ndarray:
    """One reaction step of length ``t`` ``(n,)`` from ``A0`` by the numpy path: ``(n, 3, 3)``.
    """
    D = 0.5 * (L + L.T)
    dev_t = np.linalg.norm(D - np.trace(D) / 3.0 * np.eye(3)) * t
    if planar:
        rates = PlanarRates.of(L)
        gradient_t = np.array([rates.d11, rates.d12, rates.d22, rates.d33, rates.w])
        K = sl.planar_operator(gradient_t[:, None] * t, lam, psi * dev_t)
        space = PLANAR
    else:
        K = sl.general_operator((L - D + lam * D) * t[:, None, None], psi * dev_t)
        space = GENERAL
    s = np.repeat(space.pack(A0)[:, None], t.size, axis=1)
    propagator = np.moveaxis(sl.exponential(K), 0, -1)
    return space.unpack(sl.react(s, propagator, planar, psi >= 0.0).T)


@pytest.mark.parametrize("flow", FLOWS)
def test_one_reaction_step_is_exact_at_any_step_length(flow):
    L = FLOWS[flow]
    t = _times(L)
    for lam, psi in PARAMETERS:
        exact_of_start = np.array([_exact(np.array(STARTS), L, lam, psi, time) for time in t])
        for A0, exact in zip(STARTS, np.swapaxes(exact_of_start, 0, 1), strict=True):
            for planar in (True, False):
                step = _numpy_step(A0, L, lam, psi, t, planar)
                # 1e-6 is the requirement; the exponential is accurate to about 1e-14
                # here (scaling and squaring at most 2^11 over these times), so 1e-10
                # leaves room for round-off and still fails any approximate step.
                error = np.abs(step - exact).max(axis=(-1, -2))
                assert error.max() <= 1e-10, (flow, lam, planar, DEV_T[error.argmax()])
                # zeta never collapses to 0 where the exact solution is ordered.
                np.testing.assert_allclose(ordering(step), ordering(exact), rtol=0,
                                           atol=1e-10)


@pytest.mark.skipif(not kernels.enabled(), reason="numba absent or disabled")
def test_compiled_reaction_step_is_the_numpy_step():
    from orientflow.schemes.kernels import semi_lagrangian as compiled

    assert compiled.EXPONENTIAL_NORM == sl.EXPONENTIAL_NORM
    assert compiled.MAX_SQUARINGS == sl.MAX_SQUARINGS
    work = np.empty((6, 4, 4))
    for L in FLOWS.values():
        t = _times(L)
        rates = PlanarRates.of(L)
        D = 0.5 * (L + L.T)
        dev_norm = np.linalg.norm(D - np.trace(D) / 3.0 * np.eye(3))
        for lam, psi in PARAMETERS:
            for A0 in STARTS:
                step = _numpy_step(A0, L, lam, psi, t, planar=True)
                s0, s1, s2, s3 = PLANAR.pack(A0)
                for k, time in enumerate(t):
                    ours = compiled.react(s0, s1, s2, s3, lam, psi, rates.d11 * time,
                                          rates.d12 * time, rates.d22 * time,
                                          rates.d33 * time, rates.w * time,
                                          dev_norm * time, work)
                    # Same arithmetic up to the order of sums: round-off, amplified by up
                    # to 11 squarings (1.2e-13 measured in the rotation-dominated flow).
                    np.testing.assert_allclose(ours, PLANAR.pack(step[k]), rtol=0,
                                               atol=1e-12)


def test_long_steps_reach_the_local_steady_state():
    """For ``|D'| t`` large the step returns the homogeneous steady state of the node's
    flow whatever it starts from (the split step returned ``I/3``)."""
    L = FLOWS["simple shear"]
    lam, psi = PARAMETERS[0]
    steady = of.homogeneous_steady_state(L, lam, psi)
    t = np.array([1e3, 1e6, 1e12])
    for A0 in STARTS:
        step = _numpy_step(A0, L, lam, psi, t, planar=True)
        np.testing.assert_allclose(step, np.broadcast_to(steady, step.shape), atol=1e-10)
    assert ordering(steady) > 0.6


def test_feet_beyond_the_row_extrapolate_linearly_and_stay_realisable():
    """A characteristic entering through a side edge has its foot beyond the row: the value
    there is the linear extrapolation of the end nodes (exact for linear data; the end
    node's value alone is not consistent), limited towards the end node to stay
    realisable."""
    x = np.arange(6.0)
    A = np.zeros((6, 3, 3))
    A[:, 0, 0], A[:, 1, 1], A[:, 2, 2] = 0.5 + 0.02 * x, 0.3 - 0.01 * x, 0.2 - 0.01 * x
    A[:, 0, 1] = A[:, 1, 0] = 0.01 * x
    s = PLANAR.pack(A).T
    xi = np.array([-0.7, -0.2, 5.4, 6.0])
    values = sl.interpolate_limited(s, xi, planar=True)
    expected = s[:, :1] + xi * (s[:, 1] - s[:, 0])[:, None]
    np.testing.assert_allclose(values, expected, rtol=0, atol=1e-14)
    # Far beyond an aligned end the linear value leaves the cone: the blend stays inside.
    aligned = np.zeros((6, 3, 3))
    aligned[:, 0, 0] = 1.0 - 0.1 * x
    aligned[:, 1, 1] = 0.1 * x
    s = PLANAR.pack(aligned).T
    values = sl.interpolate_limited(s, np.array([-3.0, -0.5]), planar=True)
    assert PLANAR.eigenvalue_range(np.ascontiguousarray(values.T))[0].min() >= -1e-12


def test_max_error_converges_on_every_column_of_a_window_with_inflow_edges():
    """A window 78 mm wide of a 130 mm hopper: u points into it at both side edges.  On
    every column, the max error over the nodes that the window's own inlet determines
    (the reference's trusted nodes: streamlines that stay in the window) falls at least at
    first order at each of two refinements.  (Nodes fed through the side edges depend on the
    inlet outside the window, which no scheme is given; benchmarks/semi_lagrangian.py
    --edges measures both.)"""
    geometry = {"width": 130.0, "outlet_width": 12.0, "B": 2.2, "window": None}
    nx, ny, spacing = 27, 21, 3.0
    law = of.Nadler()
    coarse = of.kinematic_hopper(nx=nx, ny=ny, spacing=spacing, **geometry)
    assert coarse.u[ny // 2, 0] > 0 > coarse.u[ny // 2, -1]  # inflow at both sides
    reference = reference_solution(coarse, law, nodes=np.ones(coarse.shape, bool),
                                   cache_dir=False)
    errors = []
    for r in (1, 2, 4):
        scene = of.kinematic_hopper(nx=(nx - 1) * r + 1, ny=(ny - 1) * r + 1,
                                    spacing=spacing / r, **geometry)
        solution = of.solve(scene, law, "semi_lagrangian", exact_gradient=True,
                            on_failure="mask")
        trusted = reference.computed & solution.valid[::r, ::r]
        error = np.linalg.norm(solution.A[::r, ::r] - reference.A, axis=(-1, -2))
        errors.append(np.where(trusted, error, 0.0).max(axis=0))
    columns = reference.computed[1:].any(axis=0)  # a trusted node below the inlet row
    assert columns[[1, 2, -3, -2]].all()
    errors_ = np.array(errors)[:, columns]
    orders = np.log2(errors_[:-1] / errors_[1:])
    # Measured: worst over the columns 1.35 and 1.75 (the columns next to the edges).
    assert orders.min() >= 1.0, orders


@pytest.mark.skipif(not kernels.enabled(), reason="numba absent or disabled")
def test_compiled_step_extrapolates_at_inflow_edges_as_the_numpy_step():
    scene = of.kinematic_hopper(width=130.0, outlet_width=12.0, B=2.2, height_above_outlet=40.0,
                                window=None, nx=27, ny=21, spacing=3.0)
    for law in (of.Nadler(), of.LinearZeta()):
        with kernels.forced(True):
            compiled = of.solve(scene, law, "semi_lagrangian", exact_gradient=True)
        with kernels.forced(False):
            numpy_path = of.solve(scene, law, "semi_lagrangian", exact_gradient=True)
        # The same arithmetic up to the order of sums (as tests/test_kernels.py).
        assert np.abs(compiled.A - numpy_path.A).max() <= 1e-12
