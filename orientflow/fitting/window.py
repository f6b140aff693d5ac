"""The part of a scene a fit needs: the rows that can reach its analysis window
(:func:`fitting_scene`), prepared once per scene by the fit and by the inlet estimate."""

from __future__ import annotations

from typing import Any

import numpy as np

from orientflow.gradients import DEFAULT_GRADIENT
from orientflow.scenes.scene import Scene


def _influencing_rows(scene: Scene) -> int:
    """Rows ``0 .. r1 - 1`` can change the scores: the window's rows and all above it (the
    march goes downward, so nothing below the window reaches it)."""
    return scene.window[1] if scene.window is not None else scene.shape[0]


def fitting_scene(scene: Scene, solve_options: dict[str, Any]) -> tuple[Scene,
                                                                        dict[str, Any]]:
    """The part of ``scene`` a fit needs, and the solve options that solve it identically.

    The rows below the analysis window cannot reach it, so they are cut off once, here.  So
    that the kept rows solve exactly as in the full scene, the cut scene carries the full
    scene's kinematics (velocity gradient, smoothed velocity and noise level, as the gradient
    estimator of ``solve_options`` makes them from all rows, or exact; see
    :meth:`~orientflow.scenes.scene.Scene.top_rows`), and ``v_min`` is rescaled to the full
    scene's largest velocity.
    """
    rows = _influencing_rows(scene)
    if rows >= scene.shape[0]:
        return scene, dict(solve_options)
    exact = bool(solve_options.get("exact_gradient", False))
    gradient = solve_options.get("gradient", DEFAULT_GRADIENT)
    cut = scene.top_rows(rows, exact=exact, gradient=gradient)
    whole = scene.kinematics(exact=exact, gradient=gradient)
    options = dict(solve_options)
    cut_v = cut.kinematics(exact=exact, gradient=gradient).v
    options["v_min"] = (float(solve_options.get("v_min", 1e-3))
                        * float(np.max(scene.v if whole.v is None else whole.v))
                        / float(np.max(cut_v if whole.v is not None and cut_v is not None
                                       else cut.v)))
    return cut, options
