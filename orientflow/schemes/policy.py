"""The failure policy of a march: what the driver does when a step goes wrong.

Under ``on_failure`` (:class:`~orientflow.schemes.options.SolveOptions`), after every step:

- A flowing node whose new state diverged (non-finite or beyond ``divergence_bound``) or
  whose nonlinear solve did not converge is a failure: ``"raise"`` stops naming the row and
  column; ``"mask"`` holds it at the value above, marks it invalid and counts it.
- A flowing node whose new state is not realisable (eigenvalue outside [0, 1], trace not
  1, to ``REALISABILITY_TOLERANCE``) is a failure in the same way.
- Dependence: every node carries the share of its value that comes from untrusted nodes
  (failed or stagnant nodes have share 1): a flowing node takes the share at its departure
  point ``x_j - h u_j / v_j`` on the row above, interpolated linearly between the two nodes
  around it (:func:`~orientflow.schemes.characteristics.carried_share`).  A node whose
  share exceeds :data:`~orientflow.schemes.kernels.DEPENDENCE_SHARE` is
  marked invalid and counted, under either policy (it is not a failure of the step: its
  value is the march's, computed from data that cannot be trusted).  The share follows the
  characteristics downstream and accumulates where a characteristic runs along an untrusted
  zone for many steps, taking a little of it at each (beside a dead zone); it spreads
  sideways only as linear interpolation diffuses (a width of about ``sqrt(rows)`` nodes),
  not with the width of a scheme's stencil.  (Rounding the share to 0 or 1 at each step,
  the rule "the node nearest the foot is invalid", misses the accumulation; marking a node
  whenever either node around its foot is invalid swallows a third or more of a packaged
  scene: docs/model.md section 3.2.)

The numpy march and the compiled march (which hands a suspect row back) both call it, so
both apply the same rules with the same messages.
"""

from __future__ import annotations

import numpy as np

from orientflow.errors import SolverError
from orientflow.schemes.characteristics import carried_share, departure_points, midpoint_guess
from orientflow.schemes.kernels import DEPENDENCE_SHARE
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
                       row: int, substep: int = 0, inherited: np.ndarray | None = None,
                       held: np.ndarray | None = None) -> np.ndarray:
        """``(nx,)`` flowing nodes of ``s_new`` that are not realisable, held at ``s_old``.

        Nodes in ``inherited`` (already marked dependent) are held too but counted as
        dependent: they carry a failure from upstream (e.g. a non-realisable inlet node);
        they are marked in ``held`` ``(nx,)`` if given.
        """
        outside = self.problem.space.non_realisable(s_new, REALISABILITY_TOLERANCE) & flowing
        if not outside.any():
            return outside
        if inherited is not None and not self.raise_:
            s_new[outside & inherited] = s_old[outside & inherited]
            if held is not None:
                held |= outside & inherited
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

    def carried(self, share_old: np.ndarray, row_old: RowCoefficients,
                row_new: RowCoefficients, h: float) -> np.ndarray:
        """``(nx,)`` untrusted shares at the departure points of the new row's nodes, from
        the start state's shares ``share_old`` ``(nx,)``."""
        if not share_old.any():
            return np.zeros_like(share_old)
        courant = h / self.problem.dx
        u_v_new = row_new.u * row_new.inv_v
        foot = departure_points(row_old.u * row_old.inv_v, u_v_new,
                                midpoint_guess(u_v_new, courant), courant, clamp=False)
        return carried_share(share_old, foot)

    def inlet(self, s: np.ndarray) -> np.ndarray:
        """Inlet nodes that are not realisable (e.g. the thesis lift's A33 < 0) fall under the
        policy like any other (raise naming the column, or marked with what they feed);
        returns the untrusted shares ``(nx,)`` of the inlet state (1 at its invalid nodes,
        else 0), which the first step starts from."""
        self.failed[0] |= self.non_realisable(s, s, flowing=~self.stagnant[0], row=0)
        return (self.failed[0] | self.stagnant[0]).astype(float)

    def step(self, i: int, k: int, s: np.ndarray, s_new: np.ndarray, flowing: np.ndarray,
             share: np.ndarray, row_old: RowCoefficients, row_new: RowCoefficients,
             converged: bool = True, message: str = "", column: int = -1
             ) -> tuple[np.ndarray, np.ndarray]:
        """The policy after one step from grid row ``i`` (substep ``k``): ``(s_new,
        share_new)`` with diverged nodes held (or raised), non-realisable nodes held (or
        raised), and the untrusted shares ``(nx,)`` of the new state: 1 where failed, held or
        not flowing, else the share carried from ``share`` (the start state's) along the
        characteristics; the nodes whose share exceeds ``DEPENDENCE_SHARE`` are dependent
        (counted here, marked failed by :meth:`row`)."""
        diagnostics, divergence_bound, nx = self.diagnostics, self.divergence_bound, s.shape[0]
        largest = float(np.abs(s_new).max())
        # NaN fails the comparison, so only a suspect row pays for the per-node check (and
        # the usual row none of the masks of failures: a row costs tens of numpy calls, each
        # about a microsecond on the thesis grid, which is what this march is made of).
        failed_here = None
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
        share_new = self.carried(share, row_old, row_new, self.h)
        candidates = flowing if failed_here is None else flowing & ~failed_here
        dependent = (share_new > DEPENDENCE_SHARE) & candidates
        self.diagnostics.dependent_nodes += int(dependent.sum())
        held = np.zeros(nx, dtype=bool)  # dependent and not realisable: held, share 1
        untrusted = self.non_realisable(s_new, s, candidates, row=i + 1, substep=k,
                                        inherited=dependent, held=held)
        if failed_here is not None:
            untrusted |= failed_here
        untrusted |= held
        untrusted |= ~flowing
        return s_new, np.where(untrusted, 1.0, share_new)

    def row(self, i: int, share: np.ndarray) -> np.ndarray:
        """Mark the dependent flowing nodes of grid row ``i + 1`` (untrusted ``share``
        ``(nx,)`` above ``DEPENDENCE_SHARE``) failed; returns the shares the next step
        starts from (1 at the nodes marked failed before, which feed too)."""
        share = np.where(self.failed[i + 1], 1.0, share)
        self.failed[i + 1] |= (share > DEPENDENCE_SHARE) & ~self.stagnant[i + 1]
        return share
