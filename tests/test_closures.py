"""Each closure against fiberoripy's on random realisable A and random symmetric D."""

import numpy as np
import pytest
from fiberoripy import closures as fiberoripy_closures

from orientflow.closures import CLOSURES, closure_named, closure_rate, fourth_moment, quadratic
from orientflow.tensors import rate, sym

FIBERORIPY = {"quadratic": "QUADRATIC", "linear": "LINEAR", "hybrid": "HYBRID", "ibof": "IBOF",
              "orf": "ORF"}


@pytest.mark.parametrize("name", sorted(CLOSURES))
def test_closure_matches_fiberoripy(name, random_A):
    rng = np.random.default_rng(3)
    A = random_A(rng, (50,))
    D = sym(rng.normal(size=(50, 3, 3)))
    reference = fiberoripy_closures.compute_closure(A, FIBERORIPY[name])
    mine = CLOSURES[name](A, D)
    # Both sum O(10) products of O(1) terms; IBOF's polynomial has coefficients up to 1e10
    # on invariants <= 1/3 and 1/27, which costs a few digits of cancellation.
    tolerance = 1e-9 if name == "ibof" else 1e-13
    np.testing.assert_allclose(mine, np.einsum("nijkl,nkl->nij", reference, D),
                               atol=tolerance)
    np.testing.assert_allclose(fourth_moment(CLOSURES[name], A), reference, atol=tolerance)


@pytest.mark.parametrize("name", sorted(CLOSURES))
def test_closures_are_exact_for_the_isotropic_state(name):
    # <p p (p.D p)> over the sphere is (tr D I + 2 D) / 15 for every closure but quadratic.
    D = sym(np.random.default_rng(0).normal(size=(3, 3)))
    A4_D = CLOSURES[name](np.eye(3) / 3, D)
    exact = (np.trace(D) * np.eye(3) + 2 * D) / 15
    if name == "quadratic":
        assert np.abs(A4_D - exact).max() > 0.01
    else:
        # IBOF and ORF are fits: exact only to their fits' accuracy at isotropy.
        np.testing.assert_allclose(A4_D, exact, atol=1e-13 if name in ("linear", "hybrid")
                                   else 2e-3)


def test_closure_rate_is_eq_2_12_for_the_quadratic_closure(random_A):
    rng = np.random.default_rng(1)
    A, L = random_A(rng, (4,)), rng.normal(size=(4, 3, 3))
    np.testing.assert_allclose(closure_rate(A, L, 0.7, 0.2, quadratic), rate(A, L, 0.7, 0.2),
                               atol=1e-15)
    ibof_rate = closure_rate(A, L, 0.7, 0.2, closure_named("ibof"))
    np.testing.assert_allclose(np.trace(ibof_rate, axis1=-2, axis2=-1), 0, atol=1e-9)
    with pytest.raises(ValueError, match="unknown closure"):
        closure_named("cubic")


# -- closures in the schemes --------------------------------------------------------------
LINEAR_FLOW_L = np.array([[0.05, 0.1, 0.0], [-0.02, -0.05, 0.0], [0.0, 0.0, 0.0]])


def _linear_flow_scene(A0: np.ndarray):
    """A linear velocity field (constant gradient) with a uniform inlet ``A0``: every node
    holds the homogeneous solution for its grain's travel time from the inlet."""
    import orientflow as of

    nx, ny = 41, 21
    x, y = np.arange(nx) * 1.0, np.linspace(0.0, 20.0, ny)
    X, Y = np.meshgrid(x, y)
    u = 0.05 * (X - 20.0) + 0.1 * Y
    v = 3.5 - 0.02 * (X - 20.0) - 0.05 * Y
    return of.Scene(x=x, y=y, u=u, v=v, r_g=0.5, A_inlet=np.broadcast_to(A0, (nx, 3, 3)),
                    name="linear_flow", grad_exact=np.broadcast_to(LINEAR_FLOW_L,
                                                                   (ny, nx, 3, 3)))


def _travel_time(x0: float, y0: float) -> float:
    import scipy.integrate

    def back(t, p):
        return -np.array([0.05 * (p[0] - 20.0) + 0.1 * p[1],
                          3.5 - 0.02 * (p[0] - 20.0) - 0.05 * p[1]])

    solution = scipy.integrate.solve_ivp(back, (0.0, 100.0), [x0, y0],
                                         events=lambda t, p: p[1], rtol=1e-12, atol=1e-12)
    return float(solution.t_events[0][0])


# Errors at one substep against the closed homogeneous solution (measured 1.4e-5 to 3.2e-3
# for IBOF, whose effect on A here is 0.093): first-order schemes within 4e-3, second-order
# ones within 1e-4, and halving the step divides the error by about 2**order.
@pytest.mark.parametrize("scheme", ["semi_lagrangian", "explicit", "heun", "implicit",
                                    "crank_nicolson", "implicit_linear",
                                    "crank_nicolson_linear"])
def test_every_scheme_marches_the_closed_model_at_its_order(scheme, fixed_law):
    import orientflow as of
    from orientflow.homogeneous import homogeneous
    from orientflow.schemes.registry import make_scheme

    A0 = np.array([[0.5, 0.1, 0.0], [0.1, 0.3, 0.0], [0.0, 0.0, 0.2]])
    scene, law, column = _linear_flow_scene(A0), fixed_law(lam=0.9, psi=0.05), 30
    exact = homogeneous(A0, LINEAR_FLOW_L, law, 0.5,
                        np.array([0.0, _travel_time(30.0, 20.0)]), closure="ibof")[-1]
    errors = [np.abs(of.solve(scene, law, scheme, substeps=k, exact_gradient=True,
                              closure="ibof", compiled=False).A[-1, column] - exact).max()
              for k in (1, 2)]
    order = make_scheme(scheme).order
    assert errors[0] < (4e-3 if order == 1 else 1e-4), errors
    assert np.log2(errors[0] / errors[1]) > order - 0.2, errors


def test_closed_general_space_and_compiled_request_take_the_numpy_closed_march(fixed_law):
    import orientflow as of
    from orientflow.homogeneous import homogeneous

    # An out-of-plane inlet: the general space (6 components).
    A0 = np.array([[0.5, 0.1, 0.05], [0.1, 0.3, 0.0], [0.05, 0.0, 0.2]])
    scene, law = _linear_flow_scene(A0), fixed_law(lam=0.9, psi=0.05)
    exact = homogeneous(A0, LINEAR_FLOW_L, law, 0.5,
                        np.array([0.0, _travel_time(30.0, 20.0)]), closure="hybrid")[-1]
    for scheme in ("semi_lagrangian", "crank_nicolson"):
        solution = of.solve(scene, law, scheme, exact_gradient=True, closure="hybrid")
        assert solution.diagnostics.space == "general"
        assert solution.diagnostics.closure == "hybrid"
        # Measured 1.8e-5 and 4.6e-5 at one substep.
        assert np.abs(solution.A[-1, 30] - exact).max() < 1e-4
    planar = _linear_flow_scene(np.diag([0.5, 0.3, 0.2]))
    # compiled=True is "compiled where a kernel exists": the closed march is numpy's.
    compiled, numpy_march = (of.solve(planar, law, exact_gradient=True, closure="ibof",
                                      compiled=flag).A for flag in (True, False))
    np.testing.assert_array_equal(compiled, numpy_march)


def test_the_quadratic_closure_is_the_quadratic_space_itself_and_names_are_checked():
    from orientflow.errors import ConfigError
    from orientflow.schemes.closure_space import ClosedPlanarSpace, with_closure
    from orientflow.schemes.options import SolveOptions
    from orientflow.schemes.spaces import PlanarSpace

    space = PlanarSpace()
    assert with_closure(space, "quadratic") is space
    assert isinstance(with_closure(space, "orf"), ClosedPlanarSpace)
    assert isinstance(with_closure(space, "orf"), PlanarSpace)
    with pytest.raises(ConfigError, match=r"solve.closure must be one of \['quadratic'"):
        SolveOptions(closure="linear")


def test_the_closure_group_sets_the_solve_option_and_compare_labels_runs_by_it():
    from pathlib import Path

    from orientflow import app
    from orientflow.experiment.build import solve_options
    from orientflow.runs.dimensions import describe, dimensions, varying_dimensions
    from orientflow.runs.read import _blank_row, _rows_of_summary

    cfg, choices = app.compose_config(["closure=ibof"])
    assert cfg.solve.closure == "ibof" and choices["closure"] == "ibof"
    assert app.compose_config([])[0].solve.closure == "quadratic"
    assert solve_options(cfg, None)["closure"] == "ibof"
    rows = []
    for closure in ("quadratic", "hybrid", "ibof"):
        summary = {"attrs": {"status": "completed", "choice_closure": closure,
                             "choice_law": "nadler", "choice_scheme": "semi_lagrangian"},
                   "fit": None, "scenes": [{"name": "rice_10mm",
                                            "diagnostics": {"closure": closure}}]}
        rows += _rows_of_summary(_blank_row(Path(closure)), summary)
    assert [row["closure"] for row in rows] == ["quadratic", "hybrid", "ibof"]
    varying = varying_dimensions(rows, dimensions(rows))
    assert varying == ["closure"]
    assert [describe(row, varying) for row in rows] == [
        "closure=quadratic", "closure=hybrid", "closure=ibof"]
    # A result from before closures were a choice used the quadratic closure.
    old = _rows_of_summary(_blank_row(Path("old")), {"attrs": {"status": "completed"},
                                                     "fit": None, "scenes": [{}]})
    assert old[0]["closure"] == "quadratic"
