"""The per-node residuals behind a fit's objective, as maps over a scene's grid.

:meth:`orientflow.scores.Scores.residuals` gives two residuals per scored node: the angle and
ordering differences of Err, or the two components of the tensor difference of E_A.  The
local uncertainty differentiates them (:mod:`orientflow.fitting.uncertainty.local`) and a
least-squares fit minimises their squares; both get them from the fit's batched evaluations
(:meth:`orientflow.fitting.FitObjective.residual_maps`, ``evaluate_residuals``).
"""

from __future__ import annotations

import numpy as np

from orientflow.projections import wrap_axial

# The two residuals per node of each objective (Scores.residuals).
RESIDUAL_KINDS = {"err": ("angle / (2 pi)", "ordering"),
                  "e_a": ("(D11 - D22) / sqrt(2) / |T|", "sqrt(2) D12 / |T|")}


def residual_difference(objective: str, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a - b`` of residual arrays ``(..., 2)``; Err's angle part modulo the axial period."""
    d = a - b
    if objective == "err":
        d = d.copy()
        d[..., 0] = wrap_axial(2.0 * np.pi * d[..., 0]) / (2.0 * np.pi)
    return d
