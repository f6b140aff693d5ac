"""The per-node residuals behind a fit's objective, as maps over a scene's grid.

:meth:`orientflow.scores.Scores.residuals` gives two residuals per scored node: the angle and
ordering differences of Err, or the two components of the tensor difference of E_A.  The
local uncertainty differentiates them (:mod:`orientflow.fitting.uncertainty.local`) and a
least-squares fit minimises their squares; both evaluate them here, one (law, scene) at a
time, in a function the fit's worker processes can run.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from orientflow.laws.base import Law
from orientflow.projections import wrap_axial
from orientflow.scenes.scene import Scene
from orientflow.schemes.march import SolverError, solve
from orientflow.schemes.options import SolveOptions
from orientflow.scores import score


class ResidualTask(Protocol):
    """What :func:`scene_residual_map` needs of a fit's task (the objective's
    ``SceneTask``): its scenes, their solve options and scheme, and the objective's name."""

    scenes: list[Scene]
    solve_options: list[SolveOptions]
    objective: str
    scheme: Any


# The two residuals per node of each objective (Scores.residuals).
RESIDUAL_KINDS = {"err": ("angle / (2 pi)", "ordering"),
                  "e_a": ("(D11 - D22) / sqrt(2) / |T|", "sqrt(2) D12 / |T|")}


# -- residuals of one (law, scene); module level so the fit's worker processes can run it --
def scene_residual_map(task: ResidualTask, law: Law, index: int) -> np.ndarray | None:
    """Residual map ``(ny, nx, 2)`` of ``law`` on scene ``index`` of a fit's task (NaN off
    the scored nodes), or None when the solve fails or leaves the realisable set."""
    scene = task.scenes[index]
    try:
        with np.errstate(all="ignore"):
            solution = solve(scene, law, task.scheme, task.solve_options[index])
    except (SolverError, FloatingPointError, np.linalg.LinAlgError):
        return None
    realisability = solution.diagnostics.realisability
    if realisability is not None and not realisability.ok:
        return None
    with np.errstate(all="ignore"):
        scores = score(solution, scene)
    if scores is None:  # a fit's scenes have measurements
        return None
    out = np.full((*scene.shape, 2), np.nan)
    out[scores.scored] = scores.residuals(task.objective)
    return out


def residual_difference(objective: str, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a - b`` of residual arrays ``(..., 2)``; Err's angle part modulo the axial period."""
    d = a - b
    if objective == "err":
        d = d.copy()
        d[..., 0] = wrap_axial(2.0 * np.pi * d[..., 0]) / (2.0 * np.pi)
    return d
