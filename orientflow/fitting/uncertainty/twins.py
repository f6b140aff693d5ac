"""Twin experiments: scenes measured from a known law (:func:`twin_scenes`), for checking
what a fit recovers."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from orientflow.fitting.uncertainty.replicates import model_Q, replicate_scenes
from orientflow.laws.base import Law
from orientflow.scenes.hopper import kinematic_hopper
from orientflow.scenes.scene import Scene


def twin_scenes(truth: Law, cases: Sequence[tuple[str, float, float]], *, noise: float = 0.02,
                seed: int = 0, nx: int = 16, ny: int = 24, spacing: float = 8.6,
                solve_options: dict[str, Any] | None = None) -> list[Scene]:
    """Coarse analytic hoppers measured from ``truth`` plus declared Gaussian noise: scenes
    whose generating parameters are known, for checking what a fit recovers.

    Args:
        truth: the law that makes the measurement (solved with ``solve_options``, default
            the ``solve`` default scheme, on the same grid: no discretisation mismatch).
        cases: ``(name, r_g, outlet_width_mm)`` per scene.
        noise: sd of the noise on Q11 and Q12 (Q22 = -Q11), as the packaged scenes'.
        seed: the noise is :func:`replicate_scenes` with ``seed = [seed, 0]``.
        nx, ny, spacing: the grid (nodes, mm); the whole grid is scored.

    Returns:
        One scene per case, its provenance holding ``truth`` and ``noise``.
    """
    scenes = [kinematic_hopper(nx=nx, ny=ny, spacing=spacing, r_g=r_g, outlet_width=width,
                               name=name) for name, r_g, width in cases]
    predicted = model_Q(scenes, truth, solve_options)
    noisy = replicate_scenes(scenes, predicted, [noise] * len(scenes), [seed, 0])
    for scene in noisy:
        scene.provenance = {**scene.provenance, "synthetic": True,
                            "truth": {"law": truth.name, "parameters": dict(truth.values)},
                            "noise": {"kind": "gaussian", "sigma": noise, "seed": seed}}
    return noisy
