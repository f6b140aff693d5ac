"""The failure policy of a march: what the driver does when a step goes wrong.

Under ``on_failure`` (:class:`~orientflow.schemes.options.SolveOptions`), after every step:

- A flowing node whose new state diverged (non-finite or beyond ``divergence_bound``) or
  whose nonlinear solve did not converge is a failure: ``"raise"`` stops naming the row and
  column; ``"mask"`` holds it at the value above, marks it invalid and counts it.
- A flowing node whose new state is not realisable (eigenvalue outside [0, 1], trace not
  1, to ``REALISABILITY_TOLERANCE``) is a failure in the same way.
- Dependence: a flowing node whose departure point ``x_j - h u_j / v_j`` on the row above
  is nearest to an invalid node (failed, itself dependent, or stagnant) is marked invalid
  and counted, under either policy (it is not a failure of the step: its value is the
  march's, computed from data that cannot be trusted).  The nearest node is the one the
  characteristic through the node comes from (:mod:`orientflow.schemes.characteristics`),
  so the mark follows the characteristics downstream, as far as they carry the untrusted
  value, and does not spread sideways with the width of a scheme's stencil.

The numpy march and the compiled march (which hands a suspect row back) both call it, so
both apply the same rules with the same messages.
"""

from __future__ import annotations

import numpy as np

from orientflow.errors import SolverError
from orientflow.schemes.characteristics import departure_points, midpoint_guess
from orientflow.schemes.options import SolveOptions
from orientflow.schemes.problem import RowProblem
from orientflow.schemes.spaces import RowCoefficients
from orientflow.solution import Diagnostics
from orientflow.tensors import REALISABILITY_TOLERANCE


class FailurePolicy:
    """The per-step tests of one march (see the module docstring).

    Attributes:
        failed: ``(ny, nx)`` nodes marked failed so far (the compiled march replaces it by
            a view into its stack of all problems' masks).
        stagnant: ``(ny, nx)`` stagnant nodes (held, invalid, never failed).
    """

    def __init__(self, options: SolveOptions, scheme: str, scene: str, problem: RowProblem,
                 diagnostics: Diagnostics, h: float, stagnant: np.ndarray,
                 failed: np.ndarray) -> None:
        self.raise_ = options.on_failure == "raise"
        self.substeps, self.divergence_bound = options.substeps, float(options.divergence_bound)
        self.scheme, self.scene = scheme, scene
        self.problem, self.diagnostics, self.h = problem, diagnostics, h
        self.stagnant, self.failed = stagnant, failed

    def non_realisable(self, s_new: np.ndarray, s_old: np.ndarray, flowing: np.ndarray,
                       row: int, substep: int = 0, inherited: np.ndarray | None = None
                       ) -> np.ndarray:
        """``(nx,)`` flowing nodes of ``s_new`` that are not realisable, held at ``s_old``.

        Nodes in ``inherited`` (already marked dependent) are held too but counted as
        dependent: they carry a failure from upstream (e.g. a non-realisable inlet node).
        """
        outside = self.problem.space.non_realisable(s_new, REALISABILITY_TOLERANCE) & flowing
        if not outside.any():
            return outside
        if inherited is not None and not self.raise_:
            s_new[outside & inherited] = s_old[outside & inherited]
            outside &= ~inherited
            if not outside.any():
                return outside
        column = int(np.argmax(outside))
        smallest, largest = self.problem.space.eigenvalue_range(s_new[column:column + 1])
        what = (f"{int(outside.sum())} node(s) not realisable, first at column {column} "
                f"(eigenvalues in [{smallest[0]:.3g}, {largest[0]:.3g}])")
        psi = np.broadcast_to(self.problem.parameters(s_old)[1], outside.shape)[column]
        why = (f"; the law gives psi = {psi:.3g} < 0 there, which drives the model itself "
               "out of the realisable set" if psi < 0 else "")
        if self.raise_:
            where = ("the inlet row" if row == 0 else
                     f"stepping from row {row - 1} to row {row} (substep {substep + 1} of "
                     f"{self.substeps})")
            # The realisable scheme helps only where the law keeps psi >= 0; below that the
            # law itself leaves the realisable set.
            remedy = ("a law with psi >= 0 (thesis eq. 3.20) or " if psi < 0 else
                      "scheme='semi_lagrangian' (realisable by construction for psi >= 0) or "
                      if self.scheme != "semi_lagrangian" else "")
            raise SolverError(
                f"scheme {self.scheme!r} returned a non-realisable tensor {where} at column "
                f"{column} of scene {self.scene!r}: {what}{why}; use {remedy}"
                "on_failure='mask'")
        self.diagnostics.non_realisable_nodes += int(outside.sum())
        if row not in self.diagnostics.failed_rows:
            self.diagnostics.failed_rows.append(row)
        if s_new is not s_old:
            s_new[outside] = s_old[outside]
        return outside

    def dependent(self, invalid_old: np.ndarray, row_old: RowCoefficients,
                  row_new: RowCoefficients, h: float, candidates: np.ndarray) -> np.ndarray:
        """``(nx,)`` candidate nodes whose departure point is nearest an invalid old node."""
        if not invalid_old.any():
            return np.zeros_like(candidates)
        courant = h / self.problem.dx
        u_v_new = row_new.u * row_new.inv_v
        foot = departure_points(row_old.u * row_old.inv_v, u_v_new,
                                midpoint_guess(u_v_new, courant), courant)
        nearest = np.rint(foot).astype(np.intp)
        dependent = invalid_old[nearest] & candidates
        self.diagnostics.dependent_nodes += int(dependent.sum())
        return dependent

    def inlet(self, s: np.ndarray) -> np.ndarray:
        """Inlet nodes that are not realisable (e.g. the thesis lift's A33 < 0) fall under the
        policy like any other (raise naming the column, or marked with what they feed);
        returns the invalid nodes ``(nx,)`` of the inlet state, which the first step starts
        from."""
        self.failed[0] |= self.non_realisable(s, s, flowing=~self.stagnant[0], row=0)
        return self.failed[0] | self.stagnant[0]

    def step(self, i: int, k: int, s: np.ndarray, s_new: np.ndarray, flowing: np.ndarray,
             invalid: np.ndarray, row_old: RowCoefficients, row_new: RowCoefficients,
             converged: bool = True, message: str = "", column: int = -1
             ) -> tuple[np.ndarray, np.ndarray]:
        """The policy after one step from grid row ``i`` (substep ``k``): ``(s_new,
        invalid)`` with diverged nodes held (or raised), non-realisable nodes held (or
        raised), and the invalid nodes of the new state: failed, dependent (their
        characteristic comes from an invalid node of ``invalid``) or not flowing."""
        diagnostics, divergence_bound, nx = self.diagnostics, self.divergence_bound, s.shape[0]
        largest = float(np.abs(s_new).max())
        # NaN fails the comparison, so only a suspect row pays for the per-node check.
        failed_here = np.zeros(nx, dtype=bool)
        if not (converged and largest <= divergence_bound):
            bad = ~np.all(np.isfinite(s_new), axis=1) | (
                np.abs(np.nan_to_num(s_new, nan=np.inf)).max(axis=1) > divergence_bound)
            if bad.any():
                column = int(np.argmax(bad))
                what = (f"values diverged (non-finite or beyond {divergence_bound:g}) at "
                        f"{int(bad.sum())} node(s), first at column {column}")
            else:
                what = f"{message}, worst at column {column}"
            if self.raise_:
                raise SolverError(
                    f"scheme {self.scheme!r} failed stepping from row {i} to row "
                    f"{i + 1} (substep {k + 1} of {self.substeps}) at column {column} of "
                    f"scene {self.scene!r}: {what}; try scheme='semi_lagrangian', more "
                    "substeps, or on_failure='mask'")
            diagnostics.newton_failures += int(not converged)
            diagnostics.diverged_nodes += int(bad.sum())
            if i + 1 not in diagnostics.failed_rows:
                diagnostics.failed_rows.append(i + 1)
            hold = bad if converged else np.ones(nx, dtype=bool)
            s_new[hold] = s[hold]
            failed_here = hold & flowing
        dependent = self.dependent(invalid, row_old, row_new, self.h, flowing & ~failed_here)
        failed_here |= self.non_realisable(s_new, s, flowing & ~failed_here, row=i + 1,
                                           substep=k, inherited=dependent)
        failed_here |= dependent
        return s_new, failed_here | ~flowing

    def row(self, i: int, invalid: np.ndarray) -> np.ndarray:
        """Mark the invalid flowing nodes of grid row ``i + 1`` failed; returns the invalid
        nodes the next step starts from (those marked before the march feed too)."""
        self.failed[i + 1] |= invalid & ~self.stagnant[i + 1]
        return invalid | self.failed[i + 1]
