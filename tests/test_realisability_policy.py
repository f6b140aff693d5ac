"""Honest scores (issue 9, item 4): non-realisable nodes and the nodes that depend on them
fall under ``on_failure``, are counted in the diagnostics and reach the log and result."""

from __future__ import annotations

import numpy as np
import pytest

import orientflow as of
from orientflow.schemes.base import Scheme
from orientflow.schemes.semi_lagrangian import SemiLagrangian

NX, NY = 12, 10
BROKEN_ROW, BROKEN_COLUMN = 3, 4


class _BreaksOneNode(Scheme[int]):
    """The semi-Lagrangian step, with one node of one row made non-realisable; its state is
    the number of the row the last step landed on."""

    name = "breaks_one_node"

    def __init__(self) -> None:
        self.inner = SemiLagrangian()

    def prepare(self, problem, row, h):
        return self.inner.prepare(problem, row, h)

    def init(self, problem, h):
        return 0

    def step(self, problem, s_old, old, new, h, state):
        result, _ = self.inner.step(problem, s_old, old, new, h, None)
        if state + 1 == BROKEN_ROW:
            result.s[BROKEN_COLUMN] = [0.7, 0.6, 0.4, -0.1]  # A33 < 0 and det < 0
        return result, state + 1


def _uniform_flow(u_over_v: float, nx: int = NX, ny: int = NY) -> of.Scene:
    """Uniform flow, dx = dy = 1 mm, so the Courant number is ``u_over_v``."""
    x, y = np.arange(nx) * 1.0, np.arange(ny) * 1.0
    A = np.zeros((nx, 3, 3))
    A[:, 0, 0], A[:, 1, 1], A[:, 2, 2] = 0.5, 0.3, 0.2
    return of.Scene(x=x, y=y, u=np.full((ny, nx), u_over_v * 2.0), v=np.full((ny, nx), 2.0),
                    r_g=0.5, A_inlet=A, name="uniform")


def test_a_non_realisable_node_stops_the_march_naming_row_and_column():
    with pytest.raises(of.SolverError, match=(
            rf"'breaks_one_node' returned a non-realisable tensor stepping from row "
            rf"{BROKEN_ROW - 1} to row {BROKEN_ROW} \(substep 1 of 1\) at column "
            rf"{BROKEN_COLUMN} of scene 'uniform': 1 node\(s\) not realisable")):
        of.solve(_uniform_flow(0.0), of.Nadler(), _BreaksOneNode(), on_failure="raise")


@pytest.mark.parametrize("courant", [0.0, 1.0, -1.0])
def test_masked_failures_and_what_depends_on_them_follow_the_characteristic(courant):
    solution = of.solve(_uniform_flow(courant), of.Nadler(), _BreaksOneNode(),
                        on_failure="mask")
    d = solution.diagnostics
    assert d.non_realisable_nodes == 1 and d.failed_rows == [BROKEN_ROW]
    # Held at the value above, so every returned tensor is realisable.
    assert of.check_realisable(solution.A).ok
    # Downstream of the failure along dx/dy = u/v (one column per row at |Courant| 1),
    # never sideways, until the characteristic leaves the row.
    expected = [(row, BROKEN_COLUMN + int(courant) * (row - BROKEN_ROW))
                for row in range(BROKEN_ROW, NY)]
    expected = [(row, column) for row, column in expected if 0 <= column < NX]
    np.testing.assert_array_equal(np.argwhere(~solution.valid), expected)
    assert d.dependent_nodes == len(expected) - 1
    assert d.n_masked == d.n_invalid == len(expected)
    assert d.scalars()["non_realisable_nodes"] == 1
    assert d.scalars()["dependent_nodes"] == len(expected) - 1
    summary = d.masked_summary()
    assert summary.startswith(f"{len(expected)} flowing node(s) masked")
    assert "1 non-realisable" in summary and f"rows [{BROKEN_ROW}]" in summary


def test_a_non_realisable_inlet_falls_under_the_policy():
    scene = _uniform_flow(0.0)
    scene.A_inlet[5] = np.diag([0.7, 0.4, -0.1])  # the thesis lift does this when Q11 < 0
    with pytest.raises(of.SolverError, match=r"non-realisable tensor the inlet row at "
                                             r"column 5 of scene 'uniform'"):
        of.solve(scene, of.Nadler(), on_failure="raise")
    solution = of.solve(scene, of.Nadler(), on_failure="mask")
    assert solution.diagnostics.non_realisable_nodes == 1
    # The inlet node and its (vertical) characteristic are invalid, nothing else.
    np.testing.assert_array_equal(np.argwhere(~solution.valid)[:, 1], np.full(NY, 5))
    assert of.check_realisable(solution.A[solution.valid]).ok


def test_negative_psi_is_named_and_masked():
    """psi < 0 drives the model itself out of the cone: no scheme can be realisable there;
    the message says so, and under "mask" the scores see only realisable tensors."""
    law = of.LinearZeta(lam_a=1.0, lam_b=1.0, psi_a=-5.0, psi_b=-5.0, psi_c=-5.0)
    scene = of.kinematic_hopper(nx=20, ny=31, spacing=4 * 1.712)
    with pytest.raises(of.SolverError, match=r"the law gives psi = -[\d.]+ < 0 there, which "
                                             r"drives the model itself out of the realisable"):
        of.solve(scene, law, on_failure="raise")
    solution = of.solve(scene, law, on_failure="mask")
    d = solution.diagnostics
    assert d.scheme == "semi_lagrangian"
    assert d.non_realisable_nodes > 0 and d.realisability.ok
    assert np.isfinite(solution.A).all()
    assert d.n_masked == int((~solution.valid & ~solution.stagnant).sum())


def test_stagnant_nodes_feed_dependence_only_through_the_characteristic():
    """A stagnant block: nodes whose characteristic comes out of it are marked, a node
    merely next to it is not."""
    scene = _uniform_flow(1.0, nx=14, ny=8)
    v = scene.v.copy()
    v[2:4, 3:6] = 0.0  # stagnant (held at the value above, invalid)
    scene = of.Scene(x=scene.x, y=scene.y, u=scene.u, v=v, r_g=0.5, A_inlet=scene.A_inlet,
                     name="stagnant_block")
    solution = of.solve(scene, of.Nadler(), on_failure="raise", gradient=None,
                        stagnant_noise=0.0)
    dependent = ~solution.valid & ~solution.stagnant
    assert solution.diagnostics.dependent_nodes == dependent.sum() > 0
    # The flow moves one column right per row: the mark starts where a characteristic
    # leaves the block and then moves with the flow, keeping its width; nothing left of the
    # block (upstream) is touched.
    assert dependent[4, 4:7].all()
    for row in range(4, 7):
        np.testing.assert_array_equal(dependent[row + 1, 1:], dependent[row, :-1])
    assert solution.valid[:, :3].all()


@pytest.mark.slow
def test_app_logs_and_records_the_masked_nodes(tmp_path, caplog):
    """The warning and the counts reach the log, result.h5 and orientflow-compare."""
    from orientflow import artifacts, compare
    from orientflow.app import compose_config, run

    # solve.compiled=true: the inlet estimate's single solves take the compiled march, whose
    # rows pass the same realisability policy (auto mode's numpy march cost most of the run).
    cfg, choices = compose_config(["law=linear_zeta", "law.psi_a=-5", "law.psi_b=-5",
                                   "law.psi_c=-5", "output=minimal", "solve.compiled=true"])
    with caplog.at_level("INFO"):
        path = run(cfg, tmp_path, choices)
    summary = artifacts.read_summary(path)
    (scene,) = summary["scenes"]
    assert scene["diagnostics"]["non_realisable_nodes"] > 0
    warnings = [str(w) for w in summary["attrs"]["warnings"]]
    assert any("non-realisable" in w and "masked" in w for w in warnings), warnings
    assert any("non-realisable and" in r.getMessage() for r in caplog.records)
    (row,) = compare.rows_of_run(tmp_path)
    assert row["non_realisable"] == scene["diagnostics"]["non_realisable_nodes"] > 0
    assert row["masked"] >= row["non_realisable"]
