"""How far a solution is from a scene's measurement: Err (thesis 3.3) and E_A (eq. 4.5).

Both sides are compared in one representation, the 2D trace-1 tensor: the model through
eq. 4.1 (``A[:2, :2] + A33 I / 2``), the measurement through eq. 4.2 (``Q / sqrt(2) + I/2``)
after turning it into the symmetry-axis convention of the model (see
:mod:`orientflow.projections`; for oblate grains measured by their long axis this is a
90-degree turn).  The angle is the axial principal angle (eq. 4.3) and the ordering zeta is
the 2D eigenvalue gap of each 2D tensor.

E_A depends on which 2D form of the tensors it compares (``representation``):

* ``"T"`` (default): the trace-1 forms above, ``E_A = mean |T_exp - T_model|_F / |T_exp|_F``.
  ``|T_exp|_F >= 1/sqrt(2)`` for every trace-1 2x2 tensor, so every node weighs about the
  same and the score is bounded (at most 2 per node).
* ``"Q"``: the traceless forms ``Q = sqrt(2) (T - I/2)``, ``E_A = mean |Q_exp - Q_model|_F /
  |Q_exp|_F``.  The numerator is ``sqrt(2)`` times T's, but the denominator ``|Q_exp|_F`` is
  the measured ordering, which goes to 0 at nearly isotropic nodes: there the ratio explodes
  (thousands of percent at a single noisy node), so a few nodes decide the score and a fit.

Err is the same in both (angles and orderings do not depend on the form).  The choice is
recorded as ``Scores.representation`` in every result.

At an isotropic 2D tensor (gap 0) the angle is undefined and :func:`principal_angle` gives 0,
so Err's angle term is arbitrary at such nodes (as in the thesis's Err); E_A has no such
discontinuity.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from orientflow.errors import SceneError
from orientflow.projections import (
    ordering_2d,
    principal_angle,
    project_2d,
    to_symmetry_axis,
    visual_form,
    wrap_axial,
)
from orientflow.scenes.scene import Scene
from orientflow.solution import Solution

REPRESENTATIONS = {
    "T": ("2D trace-1 T: model eq. 4.1, measurement eq. 4.2 in the symmetry-axis convention, "
          "E_A = mean |T_exp - T_model|_F / |T_exp|_F; theta = axial principal angle eq. 4.3 "
          "(radians), d_theta wrapped into [-pi/2, pi/2); zeta = 2D eigenvalue gap"),
    "Q": ("2D traceless Q = sqrt(2) (T - I/2) of model eq. 4.1 and measurement (symmetry-axis "
          "convention), E_A = mean |Q_exp - Q_model|_F / |Q_exp|_F; theta = axial principal "
          "angle eq. 4.3 (radians), d_theta wrapped into [-pi/2, pi/2); zeta = 2D eigenvalue "
          "gap"),
}
DEFAULT_REPRESENTATION = "T"
REPRESENTATION = REPRESENTATIONS[DEFAULT_REPRESENTATION]


@dataclass
class Scores:
    """Scores of one solution against one scene's measurement.

    Attributes:
        err: thesis 3.3, ``sum_nodes |d_theta| / (2 pi) + |d_zeta|`` (dimensionless).
        e_a: eq. 4.5, ``mean_nodes |T_exp - T_model|_F / |T_exp|_F`` (a fraction; x100 for %).
        n_nodes: nodes scored: inside the analysis window, valid in the solution and measured.
        err_theta, err_zeta: the two parts of ``err`` (``err = err_theta + err_zeta``).
        representation: the 2D form E_A compared, ``"T"`` (trace-1, default) or ``"Q"``
            (traceless); recorded in artifacts with its description.
        convention: the measurement's convention as stored in the scene.
        err_map, e_a_map: per-node terms of err and e_a, ``(ny, nx)``, NaN off the scored nodes.
        theta_model, theta_measured: principal angles, ``(ny, nx)`` radians, symmetry-axis
            convention, every node.
        zeta_model, zeta_measured: 2D orderings, ``(ny, nx)``, every node.
        scored: boolean ``(ny, nx)`` mask of the scored nodes.
        scene_name: the scene scored against.
        e_a_residual: ``(ny, nx, 2)`` the signed difference behind ``e_a_map``:
            ``((D11 - D22) / sqrt(2), sqrt(2) D12) / |T_exp|_F`` with ``D = T_exp - T_model``,
            whose norm is ``e_a_map`` at every node (both tensors have trace 1).
    """

    err: float
    e_a: float
    n_nodes: int
    err_theta: float
    err_zeta: float
    representation: str
    convention: str
    err_map: np.ndarray = field(repr=False)
    e_a_map: np.ndarray = field(repr=False)
    theta_model: np.ndarray = field(repr=False)
    theta_measured: np.ndarray = field(repr=False)
    zeta_model: np.ndarray = field(repr=False)
    zeta_measured: np.ndarray = field(repr=False)
    scored: np.ndarray = field(repr=False)
    scene_name: str = ""
    e_a_residual: np.ndarray | None = field(default=None, repr=False)

    def residuals(self, objective: str) -> np.ndarray:
        """The signed per-node differences behind ``objective``, ``(n_nodes, 2)``, scored
        nodes in row-major order.

        ``"err"``: ``(wrap(theta_model - theta_measured) / (2 pi), zeta_model -
        zeta_measured)``, whose absolute values sum to ``err``; ``"e_a"``: the rows of
        :attr:`e_a_residual`, whose norms average to ``e_a``.  The objectives are not
        changed: these are the terms they are made of, with their signs.
        """
        if objective == "err":
            theta = wrap_axial(self.theta_model - self.theta_measured) / (2.0 * np.pi)
            return np.stack([theta[self.scored], (self.zeta_model - self.zeta_measured)[
                self.scored]], axis=-1)
        if objective == "e_a":
            if self.e_a_residual is None:
                raise ValueError("residuals: these scores were made without the E_A residual")
            return self.e_a_residual[self.scored]
        raise ValueError(f"residuals: objective must be 'err' or 'e_a', got {objective!r}")

    @property
    def representation_description(self) -> str:
        return REPRESENTATIONS[self.representation]

    def scalars(self) -> dict[str, float | int | str]:
        """Flat scalar summary for logs and artifacts."""
        return {"err": self.err, "e_a": self.e_a, "e_a_percent": 100.0 * self.e_a,
                "err_theta": self.err_theta, "err_zeta": self.err_zeta,
                "n_nodes": self.n_nodes, "representation": self.representation,
                "representation_description": self.representation_description,
                "measurement_convention": self.convention}


def score(solution: Solution, scene: Scene,
          representation: str = DEFAULT_REPRESENTATION) -> Scores | None:
    """Err and E_A of ``solution`` against ``scene.measurement`` over the analysis window.

    Scored nodes are those inside ``scene.window`` where ``solution.valid`` is True and,
    if the scene has a ``measurement_valid`` mask, the node was measured.

    Args:
        solution: a solution on the scene's grid, A of shape ``(ny, nx, 3, 3)``.
        scene: the scene solved, with ``measurement`` Q of shape ``(ny, nx, 2, 2)``.
        representation: the 2D form E_A compares, ``"T"`` (trace-1, default) or ``"Q"``
            (traceless); see the module docstring for why T is the default.

    Returns:
        :class:`Scores`, or None when the scene has no measurement.

    Raises:
        ValueError: the solution's grid differs from the scene's, or no node is left to score.
    """
    if representation not in REPRESENTATIONS:
        raise ValueError(f"score representation must be one of {sorted(REPRESENTATIONS)}, "
                         f"got {representation!r}")
    if scene.measurement is None:
        return None
    if solution.A.shape[:2] != scene.shape:
        raise ValueError(f"solution of shape {solution.A.shape[:2]} does not fit scene "
                         f"{scene.name!r} of shape {scene.shape}")
    convention = scene.measurement_convention
    T_measured = measured_form(scene)
    T_model = project_2d(solution.A)
    scored = scored_nodes(scene, solution.valid) & np.isfinite(T_model).all(axis=(-1, -2))
    if not scored.any():
        raise SceneError(f"no node of scene {scene.name!r} is left to score: the analysis "
                         "window holds no valid, measured node")

    terms = _NodeTerms(T_model, T_measured, representation)
    theta_model, theta_measured = terms.theta_model, terms.theta_measured
    zeta_model, zeta_measured = terms.zeta_model, terms.zeta_measured
    theta_term, zeta_term, relative = terms.theta_term, terms.zeta_term, terms.relative
    # The difference of two trace-1 tensors is traceless, so its two components below have
    # the Frobenius norm of the whole: the residual's norm is the node's relative error.
    difference = terms.difference
    with np.errstate(divide="ignore", invalid="ignore"):
        e_a_residual = np.stack([(difference[..., 0, 0] - difference[..., 1, 1]) / np.sqrt(2.0),
                                 np.sqrt(2.0) * difference[..., 0, 1]], axis=-1) / terms.scale[
                                     ..., None]
    err_map = np.where(scored, theta_term + zeta_term, np.nan)
    e_a_map = np.where(scored, relative, np.nan)
    err_theta, err_zeta = float(theta_term[scored].sum()), float(zeta_term[scored].sum())
    return Scores(
        err=err_theta + err_zeta, e_a=float(relative[scored].mean()),
        n_nodes=int(scored.sum()), err_theta=err_theta, err_zeta=err_zeta,
        representation=representation, convention=convention,
        err_map=err_map, e_a_map=e_a_map, theta_model=theta_model,
        theta_measured=theta_measured, zeta_model=zeta_model, zeta_measured=zeta_measured,
        scored=scored, scene_name=scene.name, e_a_residual=e_a_residual,
    )


def scored_nodes(scene: Scene, valid: np.ndarray) -> np.ndarray:
    """The nodes a score counts, boolean ``(ny, nx)``: inside the analysis window, ``valid``
    in the solution and, where the scene has a ``measurement_valid`` mask, measured
    (:func:`score` also leaves out a model form that is not finite)."""
    nodes = scene.window_mask() & valid
    if scene.measurement_valid is not None:
        nodes &= scene.measurement_valid
    return nodes


def measured_form(scene: Scene) -> np.ndarray:
    """The 2D trace-1 form of ``scene.measurement`` in the symmetry-axis convention (eq. 4.2),
    ``(ny, nx, 2, 2)``: the measured side of every score."""
    if scene.measurement is None:
        raise ValueError(f"scene {scene.name!r} has no measurement to score against")
    return visual_form(to_symmetry_axis(scene.measurement, scene.r_g,
                                        scene.measurement_convention))


class _NodeTerms:
    """The per-node terms of Err and E_A of model forms ``T_model`` against measured forms
    ``T_measured`` (2D trace-1, ``(..., 2, 2)``, broadcast against each other): the angles,
    orderings, Err's two terms, E_A's difference and its scale (by ``representation``), and
    E_A's relative error.  One place for the arithmetic of :func:`score` and
    :class:`NodeObjective`."""

    def __init__(self, T_model: np.ndarray, T_measured: np.ndarray, representation: str,
                 need_angles: bool = True) -> None:
        self.zeta_model, self.zeta_measured = ordering_2d(T_model), ordering_2d(T_measured)
        if need_angles:
            self.theta_model = principal_angle(T_model)
            self.theta_measured = principal_angle(T_measured)
            self.theta_term = (np.abs(wrap_axial(self.theta_model - self.theta_measured))
                               / (2.0 * np.pi))
            self.zeta_term = np.abs(self.zeta_model - self.zeta_measured)
        self.difference = T_measured - T_model
        if representation == "T":
            # |T_exp|_F >= 1/sqrt(2) for any trace-1 2x2 tensor, so the ratio is always
            # defined.
            self.scale = np.linalg.norm(T_measured, axis=(-2, -1))
        else:
            # |Q_exp - Q_model| = sqrt(2) |T_exp - T_model| and |Q_exp|_F = the measured
            # ordering; an exactly isotropic measured node has no relative error (inf, left
            # in: it is the defect of this form, visible in the score).
            self.scale = self.zeta_measured / np.sqrt(2.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            self.relative = np.linalg.norm(self.difference, axis=(-2, -1)) / self.scale


class NodeObjective:
    """Err or E_A of many model forms on one fixed set of a scene's nodes, at once.

    For a search over something that changes the solution but not which nodes are scored
    (the inlet fraction's estimate): the measured side is taken once, and :meth:`values`
    gives the objective of a stack of model forms, equal to :func:`score`'s to round-off.

    Args:
        scene: the scene with its measurement.
        nodes: boolean ``(ny, nx)`` mask of the scored nodes (as :func:`score` makes it).
        objective: ``"e_a"`` or ``"err"``.
        representation: the 2D form of E_A (``"T"`` or ``"Q"``).
    """

    def __init__(self, scene: Scene, nodes: np.ndarray, objective: str,
                 representation: str = DEFAULT_REPRESENTATION) -> None:
        if objective not in ("e_a", "err"):
            raise ValueError(f"objective must be 'e_a' or 'err', got {objective!r}")
        if representation not in REPRESENTATIONS:
            raise ValueError(f"score representation must be one of {sorted(REPRESENTATIONS)}, "
                             f"got {representation!r}")
        self.nodes, self.objective, self.representation = nodes, objective, representation
        self.T_measured = measured_form(scene)[nodes]
        self.measured = components(self.T_measured)
        self.scale = _NodeTerms(self.T_measured, self.T_measured, representation,
                                need_angles=False).scale

    def values(self, forms: np.ndarray) -> np.ndarray:
        """The objective of model forms ``(..., n, 3)`` (:func:`components`) on the ``n``
        nodes of ``nodes`` (row-major order), ``(...)``."""
        if self.objective == "e_a":
            # |D|_F of a symmetric 2x2 D from its three components: the node's relative
            # error as score() computes it, up to the order of the sum (round-off).
            d11, d12, d22 = np.moveaxis(self.measured - forms, -1, 0)
            return (np.sqrt(d11 * d11 + 2.0 * (d12 * d12) + d22 * d22)
                    / self.scale).mean(axis=-1)
        T_model = np.stack([forms[..., 0], forms[..., 1], forms[..., 1], forms[..., 2]],
                           axis=-1).reshape(*forms.shape[:-1], 2, 2)
        terms = _NodeTerms(T_model, self.T_measured, self.representation)
        return terms.theta_term.sum(axis=-1) + terms.zeta_term.sum(axis=-1)


def components(T: np.ndarray) -> np.ndarray:
    """``(T11, T12, T22)`` of symmetric 2D tensors ``(..., 2, 2)``, ``(..., 3)``."""
    return np.stack([T[..., 0, 0], T[..., 0, 1], T[..., 1, 1]], axis=-1)


@dataclass
class ManyScores:
    """Scores over several scenes.

    Attributes:
        per_scene: one entry per scene in input order; None for a scene without measurement.
        names: the scenes' names, same order.
        err_sum: sum of err over the scored scenes (the thesis's multi-scene objective).
        err_mean: mean of err over the scored scenes.
        e_a_mean: mean of e_a over the scored scenes (each scene weighs the same).
        n_scored: scenes with a measurement.
    """

    per_scene: list[Scores | None]
    names: list[str]
    err_sum: float
    err_mean: float
    e_a_mean: float
    n_scored: int

    def scalars(self) -> dict[str, float | int]:
        """Flat scalar summary: the aggregates and ``err/<scene>``, ``e_a/<scene>``."""
        out: dict[str, float | int] = {"err_sum": self.err_sum, "err_mean": self.err_mean,
                                       "e_a_mean": self.e_a_mean, "n_scored": self.n_scored}
        for name, scores in zip(self.names, self.per_scene, strict=True):
            if scores is not None:
                out[f"err/{name}"] = scores.err
                out[f"e_a/{name}"] = scores.e_a
        return out


def score_many(solutions: Sequence[Solution], scenes: Sequence[Scene],
               representation: str = DEFAULT_REPRESENTATION) -> ManyScores:
    """:func:`score` each solution against its scene (paired in order) and aggregate.

    Scenes without a measurement give None and are left out of the aggregates, which are
    NaN when no scene is scored.
    """
    if len(solutions) != len(scenes):
        raise ValueError(f"score_many needs one solution per scene, got {len(solutions)} "
                         f"solutions for {len(scenes)} scenes")
    per_scene = [score(sol, scene, representation)
                 for sol, scene in zip(solutions, scenes, strict=True)]
    done = [s for s in per_scene if s is not None]
    errs = np.array([s.err for s in done])
    e_as = np.array([s.e_a for s in done])
    return ManyScores(
        per_scene=per_scene, names=[scene.name for scene in scenes],
        err_sum=float(errs.sum()) if done else float("nan"),
        err_mean=float(errs.mean()) if done else float("nan"),
        e_a_mean=float(e_as.mean()) if done else float("nan"), n_scored=len(done),
    )
