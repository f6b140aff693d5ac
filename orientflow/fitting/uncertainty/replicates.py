"""Replicates of a measurement: what a law predicts on a scene (:func:`model_Q`), the noise
of the measurement about it (:func:`noise_sigma`), and scenes measured as prediction plus
fresh seeded noise (:func:`replicate_scenes`)."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np

from orientflow.laws.base import Law
from orientflow.projections import from_symmetry_axis, project_2d, traceless_form
from orientflow.scenes.scene import Scene
from orientflow.schemes.march import solve
from orientflow.schemes.options import solve_arguments


def replicate_scenes(scenes: Sequence[Scene], model_Q: Sequence[np.ndarray],
                     sigma: Sequence[float], seed: Sequence[int]) -> list[Scene]:
    """The scenes with measurement ``model_Q + noise``: independent Gaussian noise of sd
    ``sigma[s]`` on Q11 and Q12 (Q22 = -Q11), from ``numpy.random.default_rng(seed)``, as the
    packaged scenes' generator adds it."""
    rng = np.random.default_rng(list(seed))
    out = []
    for scene, Q, sd in zip(scenes, model_Q, sigma, strict=True):
        noise = sd * rng.standard_normal((*scene.shape, 2))
        measurement = np.array(Q, dtype=float, copy=True)
        measurement[..., 0, 0] += noise[..., 0]
        measurement[..., 1, 1] -= noise[..., 0]
        measurement[..., 0, 1] += noise[..., 1]
        measurement[..., 1, 0] += noise[..., 1]
        out.append(dataclasses.replace(scene, measurement=measurement))
    return out



def model_Q(scenes: Sequence[Scene], law: Law, solve_options: dict[str, Any] | None = None
            ) -> list[np.ndarray]:
    """The measurement ``law`` predicts on each scene: Q ``(ny, nx, 2, 2)`` in the scene's
    stored convention (what a noise-free measurement would have held)."""
    scheme, chosen = solve_arguments(solve_options)
    options = dataclasses.replace(chosen, on_failure="mask")
    out = []
    for scene in scenes:
        A = solve(scene, law, scheme, options).A
        out.append(from_symmetry_axis(traceless_form(project_2d(A)), scene.r_g,
                                      scene.measurement_convention))
    return out


def noise_sigma(scenes: Sequence[Scene], predicted: Sequence[np.ndarray]) -> list[float]:
    """Per scene, the sd of the measurement noise on Q11 and Q12: the declared one
    (``provenance["noise"]`` of kind ``"gaussian"``) or else the root mean square of
    ``measurement - predicted`` over the window's measured nodes (which includes any model
    error, so replicates are then noisier than the measurement noise alone)."""
    out = []
    for scene, Q in zip(scenes, predicted, strict=True):
        declared = (scene.provenance or {}).get("noise") or {}
        if declared.get("kind") == "gaussian" and declared.get("sigma") is not None:
            out.append(float(declared["sigma"]))
            continue
        mask = scene.window_mask()
        if scene.measurement_valid is not None:
            mask &= scene.measurement_valid
        d = (scene.measurement - Q)[mask]
        d = d[np.isfinite(d).all(axis=(-1, -2))]
        out.append(float(np.sqrt(np.mean(d[:, 0, 0] ** 2 + d[:, 0, 1] ** 2) / 2.0)))
    return out

