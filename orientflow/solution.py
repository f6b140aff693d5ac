"""The output of a solve: the orientation field, where it can be trusted, and diagnostics."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from orientflow.tensors import Realisability


@dataclass
class Diagnostics:
    """How a solve went.

    Attributes:
        wall_time_s: time spent marching, s.
        scheme, substeps, space: what was run ("planar" carries 4 components, "general" 6).
        closure: the closure of ``A4 : D`` the model used (``SolveOptions.closure``).
        newton_iterations: nonlinear iterations summed over all steps (fsolve: evaluations).
        newton_iterations_max: the most any one step needed.
        newton_failures: steps whose nonlinear solve did not converge.
        diverged_nodes: nodes that became non-finite or left the divergence bound.
        non_realisable_nodes: flowing nodes a step returned non-realisable (eigenvalue
            outside [0, 1] or trace not 1, to 1e-8); under ``on_failure="mask"`` held at
            the value above and invalid.
        dependent_nodes: flowing nodes marked invalid because their characteristic comes
            from an invalid node (see :func:`orientflow.schemes.march.solve`).
        failed_rows: grid rows where a step failed (newton or divergence).
        max_courant: largest ``|u/v| h/dx`` over the flowing grid nodes (h = dy / substeps).
        gradient: how the velocity and its gradient were estimated: ``method`` (the
            estimator, or ``exact``) and its settings (``auto`` adds ``chosen``,
            ``sigma_nodes``, ``noise_fraction``).
        velocity_noise_mm_s: the noise level of the scene's ``u, v`` (standard deviation per
            component, mm/s), estimated from the field (orientflow.gradients.estimate_noise).
        velocity_noise_fraction: the same as a fraction of the largest speed.
        stagnant_threshold_mm_s: nodes with ``v`` at or below it are stagnant:
            ``max(v_min max(v), stagnant_noise * velocity_noise_mm_s)``.
        n_stagnant: nodes with ``v <= stagnant_threshold_mm_s`` (held at the value above,
            invalid).
        n_stagnant_below_noise: of those, the ones stagnant only by the noise rule.
        n_invalid: nodes with ``valid == False`` (stagnant or failed).
        realisability: check of A over the valid nodes.
    """

    wall_time_s: float = 0.0
    scheme: str = ""
    closure: str = "quadratic"
    substeps: int = 1
    space: str = ""
    newton_iterations: int = 0
    newton_iterations_max: int = 0
    newton_failures: int = 0
    diverged_nodes: int = 0
    non_realisable_nodes: int = 0
    dependent_nodes: int = 0
    failed_rows: list[int] = field(default_factory=list)
    max_courant: float = 0.0
    gradient: dict[str, float | str] = field(default_factory=dict)
    velocity_noise_mm_s: float = 0.0
    velocity_noise_fraction: float = 0.0
    stagnant_threshold_mm_s: float = 0.0
    n_stagnant: int = 0
    n_stagnant_below_noise: int = 0
    n_invalid: int = 0
    realisability: Realisability | None = None

    @property
    def n_masked(self) -> int:
        """Flowing nodes the failure policy marked invalid (failed, or dependent on one)."""
        return self.n_invalid - self.n_stagnant

    @property
    def had_failures(self) -> bool:
        """Whether a step failed anywhere (non-realisable, diverged, or a nonlinear solve
        that did not converge); without one, every dependent node descends from a stagnant
        node, the only other source of invalid nodes."""
        return bool(self.non_realisable_nodes or self.diverged_nodes or self.newton_failures)

    def masked_summary(self, in_window: int | None = None) -> str:
        """One sentence on the nodes masked by the failure policy, naming the rule that made
        each invalid, or "" if there are none.

        Args:
            in_window: how many of them lie inside the scene's analysis window (None:
                unknown); the others would not have been scored anyway.
        """
        if self.n_masked <= 0:
            return ""
        source = ("a failed or stagnant node" if self.had_failures else
                  f"a stagnant node, where v <= {self.stagnant_threshold_mm_s:.3g} mm/s")
        causes = [f"{count} {what}" for count, what in (
            (self.non_realisable_nodes, "non-realisable (an eigenvalue outside [0, 1])"),
            (self.diverged_nodes, "diverged (non-finite or beyond the divergence bound)"),
            (self.newton_failures, "in rows whose nonlinear solve failed"),
            (self.dependent_nodes, f"on a characteristic from {source}")) if count]
        rows = self.failed_rows[:10]
        extra = len(self.failed_rows) - len(rows)
        more = f" (and {extra} more rows)" if extra > 0 else ""
        where = f"; failures in rows {rows}{more}" if rows else ""
        detail = f"{self.n_masked} flowing node(s) masked" + (
            f" ({'; '.join(causes)})" if causes else "")
        if in_window == 0:
            return f"{detail}, all outside the analysis window, so the scores are unchanged{where}"
        scored = ("left out of the scores" if in_window is None else
                  f"{in_window} of them inside the analysis window and left out of the scores")
        remedy = ("; on_failure='raise' stops at the first failed step and names it"
                  if self.had_failures else
                  "; a lower stagnant_noise or v_min (solve options) counts fewer nodes "
                  "stagnant")
        return f"{detail}, {scored}{where}{remedy}"

    def scalars(self) -> dict[str, float | int | str]:
        """Flat scalar summary for logs and artifacts."""
        out = {k: v for k, v in asdict(self).items()
               if k not in ("realisability", "failed_rows", "gradient")}
        out["n_failed_rows"] = len(self.failed_rows)
        out.update({f"gradient_{k}": v for k, v in self.gradient.items()})
        if self.realisability is not None:
            r = self.realisability
            out.update(n_non_realisable=r.n_failing, min_eigenvalue=r.min_eigenvalue,
                       max_eigenvalue=r.max_eigenvalue, max_trace_error=r.max_trace_error)
        return out


@dataclass
class Solution:
    """An orientation field on a scene's grid.

    Attributes:
        A: orientation tensors ``(ny, nx, 3, 3)``.
        valid: ``(ny, nx)``; False at stagnant nodes (held, see ``stagnant``) and where the
            scheme failed under ``on_failure="mask"``.  Scores use valid nodes only.
        stagnant: ``(ny, nx)`` nodes with ``v`` at or below the stagnation threshold
            (``v_min max(v)`` or the velocity noise level, whichever is larger).
        diagnostics: see :class:`Diagnostics`.
        scene_name, law, scheme: what produced it.
    """

    A: np.ndarray
    valid: np.ndarray
    stagnant: np.ndarray
    diagnostics: Diagnostics
    scene_name: str = ""
    law: str = ""
    scheme: str = ""
