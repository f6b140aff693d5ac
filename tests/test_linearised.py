"""The linearised (B = A tr B) theta schemes: operator, stencils, accuracy, realisability."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import orientflow as of
from orientflow.reference import reference_solution, solution_error
from orientflow.schemes.linearised import (
    CrankNicolsonLinear,
    LinearisedState,
    LinearisedTheta,
    planar_growth_bound,
    planar_operator,
    x_derivative_matrix,
)
from orientflow.schemes.spaces import GeneralSpace, PlanarSpace, RowCoefficients
from orientflow.tensors import rate


class _Problem:
    def __init__(self, space):
        self.space, self.nx, self.dx = space, 5, 1.0


def _state_for(space, planar: bool = False) -> LinearisedState:
    """The scheme's state on ``space``, with the generic operators unless ``planar``."""
    return replace(LinearisedTheta().init(_Problem(space), 1.0), planar=planar)


def test_operator_is_the_linearised_model():
    """For tr B = 1, Op(B) - tr(Op(B)) B is the model's rate F(B) (docs/model.md section 6)."""
    rng = np.random.default_rng(3)
    n = 6
    L = np.zeros((n, 3, 3))
    L[:, :2, :2] = rng.normal(size=(n, 2, 2))
    lam, psi = rng.uniform(-1, 1, n), rng.uniform(0, 1, n)
    space = PlanarSpace()
    A = space.unpack(space.pack(np.broadcast_to(np.diag([0.5, 0.3, 0.2]), (n, 3, 3))))
    A[:, 0, 1] = A[:, 1, 0] = 0.1
    s = space.pack(A)
    op = planar_operator(L, lam, psi)
    image = np.einsum("npq,nq->np", op, s)
    trace_rate = image @ np.array([1.0, 0.0, 1.0, 1.0])
    np.testing.assert_allclose(image - trace_rate[:, None] * s,
                               space.pack(rate(A, L, lam, psi)), atol=1e-13)
    # The explicit planar blocks equal the generic construction.
    row = RowCoefficients(L=L, u=np.zeros(n), inv_v=np.ones(n), flowing=np.ones(n, bool))
    np.testing.assert_allclose(planar_operator(L, lam, psi),
                               LinearisedTheta._generic_operator(_state_for(space),
                                                                 _Problem(space), row, lam, psi),
                               atol=1e-13)


def test_growth_bound_bounds_every_mode_and_the_shift_keeps_backward_euler_off_its_pole():
    rng = np.random.default_rng(4)
    n = 200
    L = np.zeros((n, 3, 3))
    L[:, :2, :2] = rng.normal(scale=5.0, size=(n, 2, 2))
    lam, psi = rng.uniform(-1, 1, n), rng.uniform(-0.5, 1.5, n)
    row = RowCoefficients(L=L, u=np.zeros(n), inv_v=np.full(n, 0.7), flowing=np.ones(n, bool))
    for space in (PlanarSpace(), GeneralSpace()):
        scheme = LinearisedTheta()
        state = _state_for(space, planar=isinstance(space, PlanarSpace))
        problem = _Problem(space)
        operator = scheme._generic_operator(state, problem, row, lam, psi)
        bound = scheme._growth_bound(state, row, lam, psi) * row.inv_v
        rates = np.linalg.eigvals(operator).real.max(axis=-1)
        assert np.all(rates <= bound + 1e-12)
        assert rates.max() > 1.0  # unshifted, h = 1 mm would pass backward Euler's pole
        s = space.pack(np.broadcast_to(np.diag([0.6, 0.3, 0.1]), (n, 3, 3)))
        for h in (0.1, 1.0, 10.0):
            sigma = scheme._shift(state, operator, s, row, h, lam, psi)
            shifted = operator + sigma[:, None, None] * np.eye(space.m)
            assert h * np.linalg.eigvals(shifted).real.max() <= 0.5 + 1e-9
    np.testing.assert_allclose(planar_growth_bound(L, lam, psi),
                               LinearisedTheta._growth_bound(
                                   _state_for(GeneralSpace()), row, lam, psi), atol=1e-12)


@pytest.mark.parametrize("order, degree", [(2, 2), (4, 4)])
def test_x_derivative_matrix_is_exact_for_polynomials(order, degree):
    x = np.linspace(0.0, 3.0, 13)
    dx = x[1] - x[0]
    matrix = x_derivative_matrix(x.size, dx, order)
    values = x**degree
    derivative = matrix @ values
    interior = slice(2, -2) if order == 4 else slice(None)
    np.testing.assert_allclose(derivative[interior], (degree * x ** (degree - 1))[interior],
                               rtol=1e-12, atol=1e-12)
    if order == 4:  # and the edge stencils stay second order: exact for quadratics
        np.testing.assert_allclose(matrix @ x**2, 2 * x, atol=1e-12)
    with pytest.raises(ValueError, match="x_order must be 2 or 4"):
        x_derivative_matrix(9, dx, 3)


def _coarse_hopper(**options) -> of.Scene:
    return of.kinematic_hopper(nx=39, ny=60, spacing=2 * 1.712, **options)


@pytest.mark.parametrize("law", [of.Nadler(), of.LinearZeta()], ids=["nadler", "linear_zeta"])
def test_crank_nicolson_linear_agrees_with_newton_crank_nicolson(law):
    """Same x stencils, both second order in y: their gap shrinks 4-fold per halved step.

    The rows just above the outlet are left out: there the Crank-Nicolson fallback (an
    L-stable step) is first order by design.
    """
    scene = _coarse_hopper()
    gaps = []
    for substeps in (1, 2, 4):
        linear = of.solve(scene, law, "crank_nicolson_linear", substeps=substeps)
        newton = of.solve(scene, law, "crank_nicolson", substeps=substeps)
        both = linear.valid & newton.valid
        both[-8:], both[:, :8], both[:, -8:] = False, False, False
        gaps.append(np.abs(linear.A - newton.A)[both].mean())
        trace = np.trace(linear.A, axis1=-2, axis2=-1)[linear.valid]
        assert np.abs(trace - 1).max() < 1e-12
    # Measured 1.4e-4, 3.7e-5, 1.0e-5 for both laws.
    assert gaps[0] < 3e-4
    assert gaps[0] / gaps[1] > 3.3 and gaps[1] / gaps[2] > 3.3


def test_implicit_linear_is_first_order_in_y():
    scene = _coarse_hopper()
    nodes = scene.window_mask() & (np.arange(scene.shape[0]) % 4 == 0)[:, None]
    finest = of.solve(scene, of.Nadler(), "crank_nicolson_linear", substeps=8).A
    differences = [np.abs(of.solve(scene, of.Nadler(), "implicit_linear", substeps=k).A
                          - finest)[nodes].mean() for k in (2, 4, 8)]
    ratios = differences[0] / differences[1], differences[1] / differences[2]
    assert all(1.6 < r < 2.4 for r in ratios), ratios


def test_fourth_order_x_stencil_beats_the_second_order_one_against_the_reference():
    scene = of.kinematic_hopper()  # thesis grid
    nodes = scene.window_mask() & (np.arange(scene.shape[0]) % 5 == 0)[:, None]
    reference = reference_solution(scene, of.Nadler(), nodes=nodes, cache_dir=False)
    errors = {order: solution_error(*_solved(scene, order), reference).mean_frobenius
              for order in (2, 4)}
    # Measured 1.3e-3 (second order) and 8.6e-4 (fourth order) over the whole window.
    assert errors[4] < 1e-3 < errors[2]
    assert errors[4] < 0.75 * errors[2]


def _solved(scene, order):
    solution = of.solve(scene, of.Nadler(), CrankNicolsonLinear(x_order=order))
    return solution.A, solution.valid


@pytest.mark.slow
def test_linearised_schemes_stay_realisable_above_the_outlet():
    """Regression: unshifted backward Euler in B flipped the sign of B on the rows just above
    the 10 mm outlet (min eigenvalue -0.33 at row 118) and Crank-Nicolson in B did so with
    the fourth-order stencil; the shift and the fallback keep every tensor realisable."""
    scene = of.kinematic_hopper(outlet_width=10.0)
    for law in (of.Nadler(), of.LinearZeta()):
        for name, options in (("implicit_linear", {}), ("crank_nicolson_linear", {}),
                              ("crank_nicolson_linear", {"x_order": 4})):
            for substeps in (1, 2):
                solution = of.solve(scene, law, of.schemes.make_scheme(name, **options),
                                    substeps=substeps)
                assert solution.diagnostics.realisability.ok, (law, name, options, substeps)
                # The outlet row's 16 flowing nodes less those the dead zones beside the
                # outlet feed (the dependence rule): 10 and 8 valid with 1 and 2 substeps.
                flowing = (~solution.stagnant[-1]).sum()
                assert solution.valid[-1].sum() > 0.4 * flowing


def test_bad_options_are_refused():
    with pytest.raises(ValueError, match="x_order must be 2 or 4"):
        of.solve(_coarse_hopper(), of.Nadler(), CrankNicolsonLinear(x_order=6))


def test_implicit_linear_matches_newton_backward_euler_to_second_order_for_nadler():
    """With the trace-rate shift the linear step agrees with backward Euler on A up to a
    gap that shrinks as h^2 for an A-independent law (2.1e-4, 4.7e-5, 1.2e-5 at 1, 2, 4
    substeps); for linear-zeta, whose (lam, psi) it freezes at the start of a step, the gap
    is first order (4.5e-4, 2.2e-4, 1.1e-4)."""
    scene = _coarse_hopper()
    for law, lowest_ratio, largest_gap in ((of.Nadler(), 3.5, 3e-4),
                                           (of.LinearZeta(), 1.8, 6e-4)):
        gaps = []
        for substeps in (1, 2, 4):
            linear = of.solve(scene, law, "implicit_linear", substeps=substeps)
            newton = of.solve(scene, law, "implicit", substeps=substeps)
            both = linear.valid & newton.valid
            both[-8:], both[:, :8], both[:, -8:] = False, False, False
            gaps.append(np.abs(linear.A - newton.A)[both].mean())
        assert gaps[0] < largest_gap
        assert gaps[0] / gaps[1] > lowest_ratio and gaps[1] / gaps[2] > lowest_ratio
