"""Failure modes found by the stability stress matrix (benchmarks/stress_matrix.py), each
pinned with a small scene.  See docs/benchmarks.md, "Stability stress matrix (issue 6)"."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

import orientflow as of
from orientflow.reference import reference_solution

NEWTON_SCHEMES = ("implicit", "crank_nicolson")


def _noisy(scene: of.Scene, level: float, seed: int = 20261212) -> of.Scene:
    rng = np.random.default_rng(seed)
    return dataclasses.replace(
        scene, u=scene.u * (1 + level * rng.standard_normal(scene.shape)),
        v=scene.v * (1 + level * rng.standard_normal(scene.shape)), grad_exact=None,
        name=f"{scene.name}-noise{level:g}", provenance={**scene.provenance, "noise": level})


@pytest.mark.parametrize("r_g", [0.95, -0.95])
def test_backward_euler_newton_restarts_from_the_start_row_above_the_outlet(r_g):
    """Found: with r_g = +-0.95 Newton started at the extrapolated predictor on the last
    step (row 117 -> 118, 1.7 mm above a 10 mm outlet) ran off to |A| ~ 1e2 .. 1e5 and the
    march stopped; restarted from the start row's state it converges to a realisable A."""
    scene = of.kinematic_hopper(r_g=r_g)
    solution = of.solve(scene, of.Nadler(), "implicit", on_failure="raise")
    assert solution.diagnostics.failed_rows == []
    assert solution.diagnostics.realisability.ok
    # No node failed: the only invalid flowing nodes are those the dead zones feed.
    assert (~solution.valid & ~solution.stagnant).sum() == solution.diagnostics.dependent_nodes


def test_crank_nicolson_newton_stops_clearly_where_no_step_exists():
    """Found: Crank-Nicolson (not L-stable) has no converging Newton iteration on the last
    row for r_g = 0.95; it must stop with a message naming the rows and the column, and
    under on_failure="mask" hold those nodes, mark them invalid and return finite values."""
    scene = of.kinematic_hopper(r_g=0.95)
    try:
        solved = of.solve(scene, of.Nadler(), "crank_nicolson", on_failure="raise")
    except of.SolverError as error:
        message = str(error)
        assert "'crank_nicolson' failed stepping from row 117 to row 118" in message
        assert "at column" in message and "on_failure" in message
    else:  # a future Crank-Nicolson that can step there must return a realisable field
        assert solved.diagnostics.realisability.ok
    masked = of.solve(scene, of.Nadler(), "crank_nicolson", on_failure="mask")
    assert np.isfinite(masked.A).all()
    assert set(masked.diagnostics.failed_rows) <= {117, 118}
    # Above the failures only the nodes the dead zones feed are invalid, as with any scheme
    # (the dependence rule follows the velocity field's characteristics, not the scheme).
    reference = of.solve(scene, of.Nadler(), on_failure="raise")
    np.testing.assert_array_equal(masked.valid[:117], reference.valid[:117])


@pytest.mark.parametrize("scheme", sorted(of.SCHEMES))
def test_no_scheme_returns_non_finite_values_on_noisy_coarse_velocity(scheme):
    """Found: 20 % multiplicative noise on u and v makes the explicit and Newton schemes
    diverge (edge columns, where v is small and noisy); every scheme must still either
    finish or stop with SolverError, and under "mask" return only finite values."""
    scene = _noisy(of.kinematic_hopper(nx=20, ny=31, spacing=4 * 1.712), 0.2)
    masked = of.solve(scene, of.Nadler(), scheme, on_failure="mask")
    assert np.isfinite(masked.A).all()
    # Honest scores: whatever is left valid is realisable (failures are masked).
    assert masked.diagnostics.realisability.ok
    try:
        of.solve(scene, of.Nadler(), scheme, on_failure="raise")
    except of.SolverError as error:
        assert re.search(f"scheme {scheme!r} (failed stepping from row|returned a "
                         "non-realisable tensor (stepping from row|the inlet row))",
                         str(error))


@pytest.mark.parametrize("scheme", ["implicit_linear", "crank_nicolson_linear",
                                    "semi_lagrangian"])
def test_linearised_schemes_finish_on_twenty_percent_noise(scheme):
    """Found: on the thesis grid with 20 % noise only the linearised schemes (and the
    semi-Lagrangian one) finish; Crank-Nicolson returns a few non-realisable tensors, which
    are masked; the others leave every node valid that is not stagnant."""
    scene = _noisy(of.kinematic_hopper(), 0.2)
    policy = "mask" if scheme == "crank_nicolson_linear" else "raise"
    # The raw noisy field of the original finding (the default estimator would smooth it).
    solution = of.solve(scene, of.Nadler(), scheme, on_failure=policy, gradient=None,
                        stagnant_noise=0.0)
    diagnostics = solution.diagnostics
    if scheme == "crank_nicolson_linear":
        assert 0 < diagnostics.non_realisable_nodes < 20
        # With what depends on them and on the stagnant nodes: 832 flowing nodes beside
        # 7018 valid ones (more than 5 % of their value from invalid ones; the nearest-node
        # rule before marked 149; docs/model.md section 3.2).
        assert (~solution.valid & ~solution.stagnant).sum() < 0.15 * solution.valid.sum()
    else:
        # Nothing fails; the invalid flowing nodes are those that take more than 5 % of
        # their value from stagnant nodes (noise makes some edge nodes stagnant): 436
        # beside 7414 valid nodes (the nearest-node rule before marked 40; docs/model.md
        # section 3.2).
        assert diagnostics.failed_rows == [] and diagnostics.non_realisable_nodes == 0
        assert (~solution.valid & ~solution.stagnant).sum() == diagnostics.dependent_nodes
        assert diagnostics.dependent_nodes < 0.1 * solution.valid.sum()
    assert np.isfinite(solution.A).all()
    assert diagnostics.realisability.ok
    trace = np.trace(solution.A, axis1=-2, axis2=-1)[solution.valid]
    assert np.abs(trace - 1).max() < 1e-12


def test_explicit_schemes_report_the_non_realisable_tensors_they_return():
    """Found: Heun (and forward Euler) return finite but non-realisable tensors without
    tripping the divergence bound (B = 10 mm: min eigenvalue -6).  They fall under the
    failure policy: "raise" stops naming the row and column, "mask" holds them, counts them
    and leaves only realisable tensors valid."""
    scene = of.kinematic_hopper(B=10.0)
    with pytest.raises(of.SolverError, match=r"'heun' returned a non-realisable tensor "
                                             r"stepping from row 116 to row 117 .* at column"):
        of.solve(scene, of.Nadler(), "heun", on_failure="raise")
    heun = of.solve(scene, of.Nadler(), "heun", on_failure="mask")
    diagnostics = heun.diagnostics
    assert diagnostics.realisability.ok
    assert diagnostics.non_realisable_nodes > 0 and 117 in diagnostics.failed_rows
    assert diagnostics.scalars()["non_realisable_nodes"] == diagnostics.non_realisable_nodes
    assert (~heun.valid & ~heun.stagnant).sum() >= diagnostics.non_realisable_nodes
    implicit = of.solve(scene, of.Nadler(), "implicit")
    assert implicit.diagnostics.realisability.ok
    assert implicit.diagnostics.non_realisable_nodes == 0


def test_negative_psi_at_the_law_bounds_is_the_model_not_the_solver():
    """Found: LinearZeta with its parameters at the lower bounds (psi < 0: anti-relaxation)
    gives negative eigenvalues in every scheme; the exact streamline solution has them
    too, so they are the model's, not a discretisation failure."""
    law = of.LinearZeta(**{k: p.lower for k, p in of.LinearZeta.parameters.items()})
    scene = of.kinematic_hopper(nx=20, ny=31, spacing=4 * 1.712)
    nodes = np.zeros(scene.shape, bool)
    nodes[-8:-1, 8:12] = True
    reference = reference_solution(scene, law, nodes=nodes, cache_dir=False)
    exact = reference.A[reference.computed]
    assert reference.computed.sum() >= 20
    assert np.linalg.eigvalsh(exact)[:, 0].min() < -0.05


@pytest.mark.parametrize("x_order", [2, 4])
def test_crank_nicolson_linear_falls_back_even_where_the_model_is_not_realisable(x_order):
    """Found while tuning: exempting already non-realisable nodes (psi < 0) from the
    Crank-Nicolson fallback test let the march diverge at rows 112-114; with the fallback
    on any negative eigenvalue it finishes."""
    law = of.LinearZeta(lam_a=5.0, lam_b=5.0, psi_a=-5.0, psi_b=-5.0, psi_c=-5.0)
    solution = of.solve(of.kinematic_hopper(), law, of.schemes.make_scheme(
        "crank_nicolson_linear", x_order=x_order), on_failure="mask")
    assert solution.diagnostics.diverged_nodes == 0
    assert np.isfinite(solution.A).all()
    # The fallback ran on most steps: more solves than steps.
    assert solution.diagnostics.newton_iterations > 1.5 * 118
    # The model's own non-realisable tensors are masked, and named under "raise".
    assert solution.diagnostics.non_realisable_nodes > 0 and solution.diagnostics.realisability.ok
    with pytest.raises(of.SolverError, match=r"psi = -[\d.]+ < 0 there"):
        of.solve(of.kinematic_hopper(), law, of.schemes.make_scheme(
            "crank_nicolson_linear", x_order=x_order), on_failure="raise")
