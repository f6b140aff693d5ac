"""The steady march: convergence orders, agreement between schemes, stagnation, failure."""

import numpy as np
import pytest

from orientflow import (
    LinearZeta,
    Nadler,
    Scene,
    SolveOptions,
    SolverError,
    homogeneous,
    kinematic_hopper,
    solve,
)
from orientflow.kinematics import kinematics_of
from orientflow.schemes import SCHEMES, make_scheme
from orientflow.schemes.numpy_march import _Rows
from orientflow.schemes.problem import RowProblem
from orientflow.schemes.spaces import PlanarSpace

# A small hopper whose side walls are the grid's edge columns (u = 0 there, so the side
# boundaries are neither inflow nor extrapolated), 24 mm tall, ending 16 mm above the outlet
# where the field is smooth: the test bed of the convergence studies.
WIDTH, HEIGHT = 40.0, 24.0
MARCHING = {"explicit": 1, "implicit": 1, "crank_nicolson": 2, "heun": 2}


def small_hopper(h: float) -> Scene:
    return kinematic_hopper(width=WIDTH, outlet_width=8.0, nx=int(round(WIDTH / h)) + 1,
                            ny=int(round(HEIGHT / h)) + 1, spacing=h, height_above_outlet=16.0)


REFERENCE_SPACING = 0.125


@pytest.fixture(scope="module")
def reference():
    """Crank-Nicolson on a grid 16 times finer than the coarsest studied."""
    return solve(small_hopper(REFERENCE_SPACING), Nadler(), "crank_nicolson", check=False).A


def error_against(reference: np.ndarray, A: np.ndarray, h: float) -> float:
    stride = int(round(h / REFERENCE_SPACING))
    return float(np.abs(A - reference[::stride, ::stride]).max())


def test_every_marching_scheme_is_studied():
    assert set(MARCHING) <= set(SCHEMES)
    assert all(SCHEMES[name].order == order for name, order in MARCHING.items())


@pytest.mark.parametrize("name", list(MARCHING))
def test_error_falls_at_the_expected_order_under_grid_refinement(name, reference):
    spacings = (2.0, 1.0, 0.5)
    errors = np.array([error_against(reference, solve(small_hopper(h), Nadler(), name,
                                                      check=False).A, h) for h in spacings])
    orders = np.log2(errors[:-1] / errors[1:])
    print(f"{name}: errors {errors} at h = {spacings} mm, observed orders {orders}")
    expected = MARCHING[name]
    assert errors[-1] < 1e-2
    assert expected - 0.3 < orders[-1] < expected + 0.4


@pytest.mark.parametrize("name", list(MARCHING))
def test_error_falls_at_the_expected_order_with_substeps(name):
    scene = small_hopper(1.0)
    reference = solve(scene, Nadler(), "crank_nicolson", substeps=32, check=False).A
    substeps = (1, 2, 4)
    errors = np.array([np.abs(solve(scene, Nadler(), name, substeps=k, check=False).A
                              - reference).max() for k in substeps])
    orders = np.log2(errors[:-1] / errors[1:])
    print(f"{name}: y-errors {errors} with substeps {substeps}, observed orders {orders}")
    expected = MARCHING[name]
    assert expected - 0.25 < orders[-1] < expected + 0.35


def test_explicit_and_implicit_agree_within_their_first_order_error():
    gaps = []
    for h in (1.0, 0.5):
        scene = small_hopper(h)
        gaps.append(np.abs(solve(scene, Nadler(), "explicit").A
                           - solve(scene, Nadler(), "implicit").A).max())
    print(f"explicit - implicit: {gaps} at h = 1, 0.5 mm")
    # Both are first order with opposite leading errors: the gap is O(h) and halves.
    assert gaps[1] < 0.015
    assert 1.6 < gaps[0] / gaps[1] < 2.5


def test_fsolve_baseline_agrees_with_banded_newton_to_solver_tolerance():
    scene = small_hopper(4.0)  # 11 x 7 nodes: fsolve's dense Jacobian is slow
    for law in (Nadler(), LinearZeta()):
        newton = solve(scene, law, make_scheme("implicit", tol=1e-12))
        baseline = solve(scene, law, make_scheme("implicit_fsolve", tol=1e-12))
        assert baseline.diagnostics.newton_failures == 0
        assert np.abs(newton.A - baseline.A).max() < 1e-9


@pytest.mark.parametrize("name", list(MARCHING))
@pytest.mark.parametrize("law", [Nadler(), LinearZeta()], ids=["nadler", "linear_zeta"])
def test_planar_and_general_state_spaces_give_the_same_answer(name, law):
    scene = small_hopper(2.0)
    planar = solve(scene, law, name, space="planar")
    general = solve(scene, law, name, space="general")
    assert planar.diagnostics.space == "planar" and general.diagnostics.space == "general"
    assert np.abs(planar.A - general.A).max() < 1e-9
    assert np.all(general.A[..., 0:2, 2] == 0.0)


def test_stagnant_corners_and_outlet_rows_are_masked_not_nan():
    # The thesis hopper at a third of the resolution, down to 1.7 mm above the outlet.
    scene = kinematic_hopper(nx=27, ny=40, spacing=5.136, height_above_outlet=1.712)
    for name, substeps in (("implicit", 1), ("explicit", 1), ("crank_nicolson", 1),
                           ("implicit", 3), ("heun", 2)):
        solution = solve(scene, Nadler(), name, substeps=substeps)
        stagnant = solution.stagnant
        assert np.all(np.isfinite(solution.A))
        assert np.array_equal(stagnant, scene.v <= 1e-3 * scene.v.max())
        assert solution.diagnostics.n_stagnant == stagnant.sum() == 172
        assert stagnant[-1, 0] and stagnant[-1, -1] and not stagnant[-1, 13]
        # Invalid: the stagnant nodes and the flowing ones that take more than 5 % of their
        # value from them (docs/model.md section 3.2; counted at every substep); nothing
        # failed.
        dependent = ~solution.valid & ~stagnant
        assert solution.diagnostics.dependent_nodes >= dependent.sum() > 0
        assert solution.diagnostics.failed_rows == []
        assert solution.diagnostics.n_invalid == 172 + dependent.sum()
        # Policy: a stagnant node holds the value of the node above it.
        rows, cols = np.nonzero(stagnant)
        np.testing.assert_array_equal(solution.A[rows, cols], solution.A[rows - 1, cols])
        assert solution.diagnostics.realisability.ok


def test_v_min_is_relative_to_the_largest_velocity():
    scene = kinematic_hopper(nx=27, ny=40, spacing=5.136, height_above_outlet=1.712)
    loose = solve(scene, Nadler(), v_min=0.05)
    assert loose.diagnostics.n_stagnant == int((scene.v <= 0.05 * scene.v.max()).sum()) > 172


def _advection_scene() -> Scene:
    """Uniform flow with u = 5 v (Courant 5), no shear: FTCS in y amplifies every row."""
    nx, ny = 16, 30
    x, y = np.arange(nx) * 1.0, np.arange(ny) * 1.0
    rng = np.random.default_rng(0)
    angle = 0.3 * rng.standard_normal(nx)
    A = np.zeros((nx, 3, 3))
    A[:, 0, 0], A[:, 1, 1] = 0.4 + 0.16 * np.cos(2 * angle), 0.4 - 0.16 * np.cos(2 * angle)
    A[:, 0, 1] = A[:, 1, 0] = 0.16 * np.sin(2 * angle)
    A[:, 2, 2] = 0.2
    return Scene(x=x, y=y, u=np.full((ny, nx), 5.0), v=np.ones((ny, nx)), r_g=0.634,
                 A_inlet=A, name="ftcs_unstable")


def test_a_diverging_explicit_march_names_its_row_and_column():
    # FTCS leaves the realisable set before it diverges: the first non-realisable tensor
    # stops the march.
    with pytest.raises(SolverError, match=r"row (\d+) to row \d+ .* at column \d+ of scene "
                                          r"'ftcs_unstable'") as failure:
        solve(_advection_scene(), Nadler(), "explicit", on_failure="raise")
    assert "non-realisable" in str(failure.value) and "eigenvalues in [-" in str(failure.value)


def test_a_diverging_explicit_march_can_mask_instead():
    solution = solve(_advection_scene(), Nadler(), "explicit", on_failure="mask")
    assert np.all(np.isfinite(solution.A))
    diagnostics = solution.diagnostics
    assert diagnostics.non_realisable_nodes + diagnostics.diverged_nodes > 0
    assert diagnostics.failed_rows
    assert diagnostics.n_invalid == int((~solution.valid).sum()) > 0
    assert np.abs(solution.A).max() <= 10.0
    failed = ~solution.valid
    assert not failed[0].any() and failed[diagnostics.failed_rows[0]].any()
    # What is left valid is realisable: the masked nodes are the non-realisable ones and
    # those downstream of them.
    assert diagnostics.realisability.ok


def _row_problem(law, h=1.0):
    scene = small_hopper(h)
    space = PlanarSpace()
    problem = RowProblem(space, law, scene.r_g, scene.shape[1], scene.dx)
    rows = _Rows(kinematics_of(scene).L, scene.u, scene.v, 1e-3 * scene.v.max(), problem, 1)
    old, new = rows.steps(10)
    s_old = solve(scene, law, "implicit").A[10]
    return problem, space.pack(s_old), old, new, scene.dy


def test_linear_zeta_jacobian_matches_finite_differences_of_the_row():
    problem, s, _, new, _ = _row_problem(LinearZeta())
    row, _ = new
    G, local = problem.G_and_jacobian(s, *new)
    n = s.size
    identity = np.eye(problem.m)
    columns = [problem.solve(np.broadcast_to(identity, local.shape), np.zeros(problem.nx),
                             e.reshape(s.shape))[0] for e in np.eye(n)]
    assert np.allclose(np.array(columns).reshape(n, n), np.eye(n))  # solve() is consistent
    band = problem.band(local, -row.u * row.inv_v)
    full = np.zeros((n, n))
    for c in range(n):
        for r in range(max(0, c - problem.ku), min(n, c + problem.kl + 1)):
            full[r, c] = band[problem.kl + problem.ku + r - c, c]
    step = 1e-6
    numeric = np.empty((n, n))
    for k in range(n):
        shifted = s.copy().ravel()
        shifted[k] += step
        numeric[:, k] = ((problem.G(shifted.reshape(s.shape), *new) - G) / step).ravel()
    assert np.abs(full - numeric).max() < 1e-4 * np.abs(numeric).max()


def test_linear_zeta_newton_converges_quadratically():
    problem, s_old, old, new, h = _row_problem(LinearZeta())
    row, _ = new
    s = s_old + h * problem.G(s_old, *old)
    updates = []
    for _ in range(4):
        slope, jacobian = problem.G_and_jacobian(s, *new)
        update, info = problem.solve(np.eye(problem.m) - h * jacobian, h * row.u * row.inv_v,
                                     s - s_old - h * slope)
        assert info == 0
        s = s - update
        updates.append(np.abs(update).max())
    print(f"linear-zeta Newton updates {updates}")
    assert updates[2] < 1e-9
    assert updates[1] < 10 * updates[0] ** 2 and updates[2] < 10 * updates[1] ** 2 + 1e-14


def test_linear_zeta_solve_converges_on_the_thesis_grid():
    solution = solve(kinematic_hopper(), LinearZeta(), "implicit")
    diagnostics = solution.diagnostics
    assert diagnostics.newton_failures == 0 and diagnostics.realisability.ok
    assert diagnostics.newton_iterations < 4 * 118 and diagnostics.newton_iterations_max <= 8


def test_diagnostics_and_solution_shape():
    scene = small_hopper(2.0)
    solution = solve(scene, Nadler(), "implicit")
    ny, nx = scene.shape
    assert solution.A.shape == (ny, nx, 3, 3) and solution.valid.shape == (ny, nx)
    np.testing.assert_allclose(solution.A[0], scene.A_inlet, atol=1e-15)
    d = solution.diagnostics
    assert d.scheme == "implicit" and d.space == "planar" and d.wall_time_s > 0
    assert ny - 1 <= d.newton_iterations <= 4 * (ny - 1)
    courant = np.abs(scene.u / scene.v).max() * scene.dy / scene.dx
    assert np.isclose(d.max_courant, courant)
    assert solve(scene, Nadler(), "explicit").diagnostics.newton_iterations == 0
    scalars = d.scalars()
    assert scalars["n_non_realisable"] == 0 and scalars["n_failed_rows"] == 0


def test_unknown_scheme_and_options_are_named():
    scene = small_hopper(4.0)
    with pytest.raises(ValueError, match="unknown scheme 'rk9'"):
        solve(scene, Nadler(), "rk9")
    with pytest.raises(ValueError, match="on_failure"):
        solve(scene, Nadler(), on_failure="ignore")
    with pytest.raises(ValueError, match="substeps"):
        solve(scene, Nadler(), substeps=0)


def test_an_unknown_solve_option_is_refused_in_one_sentence():
    """A misspelt option used to be handed to the scheme and ignored (substeps stayed 1)."""
    with pytest.raises(ValueError, match=r"^'substepz' is not a solve option; SolveOptions "
                                         r"takes substeps, [^\n]*$"):
        solve(small_hopper(4.0), Nadler(), "semi_lagrangian", substepz=4)
    with pytest.raises(ValueError, match="'x_order' is not a solve option"):
        solve(small_hopper(4.0), Nadler(), "crank_nicolson_linear", x_order=4)
    with pytest.raises(ValueError, match=r"^solve.v_min must be < 1, got 2.0$"):
        SolveOptions(v_min=2.0)
    with pytest.raises(ValueError, match=r"^solve.gradient must be one of"):
        SolveOptions(gradient="gausian")


def _simple_shear_scene(A0: np.ndarray, gamma_dot: float = 0.5, v0: float = 2.0) -> Scene:
    """u = gamma_dot y, v = v0 (so L12 = du/dy = gamma_dot, no x-dependence) with a uniform
    inlet: the steady field depends on y only and is the homogeneous simple-shear solution
    at the travel time t = y / v0."""
    nx, ny = 5, 13
    x, y = np.arange(nx) * 1.0, np.arange(ny) * 1.0
    u = np.broadcast_to(gamma_dot * y[:, None], (ny, nx))
    return Scene(x=x, y=y, u=u, v=np.full((ny, nx), v0), r_g=0.634,
                 A_inlet=np.broadcast_to(A0, (nx, 3, 3)), name="simple_shear")


@pytest.mark.parametrize("name", list(MARCHING))
def test_the_march_in_simple_shear_converges_to_the_homogeneous_solution(name, random_A):
    """An exact end-to-end reference, in 3D: the inlet has out-of-plane shear (A13, A23), so
    the general space is used, and the error falls at the scheme's order with substeps."""
    A0 = random_A(np.random.default_rng(8))
    scene = _simple_shear_scene(A0)
    L = np.zeros((3, 3))
    L[0, 1] = 0.5
    exact = homogeneous(A0, L, Nadler(), scene.r_g, scene.y / 2.0)
    errors = []
    for substeps in (1, 2, 4):
        solution = solve(scene, Nadler(), name, substeps=substeps)
        assert solution.diagnostics.space == "general"
        errors.append(np.abs(solution.A - exact[:, None]).max())
    errors = np.array(errors)
    orders = np.log2(errors[:-1] / errors[1:])
    print(f"{name} vs homogeneous simple shear: errors {errors}, orders {orders}")
    assert np.abs(exact[-1] - A0).max() > 0.1  # six time units of shear change A a lot
    assert MARCHING[name] - 0.2 < orders[-1] < MARCHING[name] + 0.3


def test_general_space_newton_agrees_with_fsolve_in_3d(random_A):
    A0 = random_A(np.random.default_rng(9))
    scene = _simple_shear_scene(A0)
    for law in (Nadler(), LinearZeta()):
        newton = solve(scene, law, make_scheme("implicit", tol=1e-12))
        baseline = solve(scene, law, make_scheme("implicit_fsolve", tol=1e-12))
        assert newton.diagnostics.space == "general"
        assert np.abs(newton.A - baseline.A).max() < 1e-10
        assert np.abs(newton.A[-1, :, 0, 2]).max() > 1e-3  # out-of-plane shear is carried


def test_preparing_rows_in_chunks_changes_nothing(monkeypatch):
    from orientflow.schemes import numpy_march

    scene = small_hopper(2.0)  # 13 rows
    whole = solve(scene, LinearZeta(), "implicit")
    monkeypatch.setattr(numpy_march, "_CHUNK_ROWS", 5)
    chunked = solve(scene, LinearZeta(), "implicit")
    np.testing.assert_array_equal(whole.A, chunked.A)
    assert whole.diagnostics.newton_iterations == chunked.diagnostics.newton_iterations


def test_courant_limit_is_a_failure_under_the_failure_policy():
    scene = kinematic_hopper()
    law = Nadler()
    free = solve(scene, law, "explicit")
    # The largest Courant numbers lie beside the dead zones, on nodes the dependence rule
    # already masks (docs/model.md section 3.2): half of the maximum flags none of the valid
    # nodes, 0.3 of it flags 16 (measured).
    limit = 0.3 * free.diagnostics.max_courant
    with pytest.raises(SolverError, match=r"Courant number .* at row \d+, column \d+ "):
        solve(scene, law, "explicit", max_courant=limit, on_failure="raise")
    masked = solve(scene, law, "explicit", max_courant=limit, on_failure="mask")
    beyond = masked.valid != free.valid
    assert beyond.any() and not masked.valid[beyond].any()
    assert np.array_equal(masked.A, free.A)  # only flagged: the march itself is unchanged
    # Substeps shrink the step and so the Courant number by the same factor.
    half = 0.5 * free.diagnostics.max_courant
    halved = solve(scene, law, "explicit", substeps=2, max_courant=half * 1.01)
    assert halved.diagnostics.max_courant == pytest.approx(half, rel=1e-12)
