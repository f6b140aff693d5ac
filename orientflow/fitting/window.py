"""The part of a scene a fit needs: the rows that can reach its analysis window
(:func:`fitting_scene`), prepared once per scene by the fit and by the inlet estimate."""

from __future__ import annotations

import dataclasses

import numpy as np

from orientflow.scenes.scene import Scene
from orientflow.schemes.numpy_march import solve_kinematics
from orientflow.schemes.options import SolveOptions


def _influencing_rows(scene: Scene) -> int:
    """Rows ``0 .. r1 - 1`` can change the scores: the window's rows and all above it (the
    march goes downward, so nothing below the window reaches it)."""
    return scene.window[1] if scene.window is not None else scene.shape[0]


def fitting_scene(scene: Scene, options: SolveOptions) -> tuple[Scene, SolveOptions]:
    """The part of ``scene`` a fit needs, and the solve options that solve it identically.

    The rows below the analysis window cannot reach it, so they are cut off once, here.
    The scene's kinematics (velocity gradient, smoothed velocity and noise level, as the
    gradient estimator of ``options`` makes them from all rows, or exact; or the
    options' own ``kinematics``) are computed once, here, and handed to every solve in the
    returned options (``kinematics``), so no evaluation of a fit computes them again; a cut
    scene gets the whole scene's, cut (:meth:`~orientflow.kinematics.Kinematics.top_rows`),
    and ``v_min`` rescaled to the whole scene's largest velocity, so that the kept rows solve
    exactly as in the whole scene.
    """
    whole = solve_kinematics(scene, options)
    rows = _influencing_rows(scene)
    if rows >= scene.shape[0]:
        return scene, dataclasses.replace(options, kinematics=whole)
    cut = scene.top_rows(rows)
    kept = whole.top_rows(rows)
    v_min = (float(options.v_min) * float(np.max(scene.v if whole.v is None else whole.v))
             / float(np.max(cut.v if kept.v is None else kept.v)))
    return cut, dataclasses.replace(options, kinematics=kept, v_min=v_min)
