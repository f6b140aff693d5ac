"""Reference solutions of analytic scenes, independent of the marching discretisation.

In steady flow the model (thesis eq. 2.12) is an ODE along each streamline (docs/model.md
section 3): with y as the parameter, ``dx/dy = u/v`` and ``dA/dy = F(A, L)/v``.  For a scene
made by :func:`orientflow.kinematic_hopper` the velocity and its gradient are known exactly
at every point (:func:`orientflow.scenes.hopper.hopper_velocity`) and so is the inlet
orientation as a function of X (:func:`orientflow.scenes.hopper.inlet_orientation`); the same
holds for the axisymmetric scenes of :func:`orientflow.kinematic_silo` and
:func:`orientflow.conical_hopper` (:mod:`orientflow.scenes.silo`), whose streamlines lie in
one meridional half-plane (no swirl), so that the model's components in (r, z, theta) obey the
same ODE with the hoop rate ``u/r`` in ``L33``.  The
reference value at a node is obtained by

1. tracing the streamline through the node backward to the inlet row ``y = y[0]``, and
2. integrating ``(x, A)`` forward from the foot of that streamline, with the inlet tensor
   interpolated exactly there, back down to the node,

both with ``scipy.integrate.solve_ivp`` (DOP853) at a tight tolerance.  No finite difference
and no grid value enters.  All streamlines of a batch share one ODE system: each node's y
interval ``[y0, y_node]`` is mapped to ``tau in [0, 1]``, so nodes of different rows
integrate together.  Batches are small because solve_ivp controls the RMS of the error over
the whole system, which would let one hard streamline hide among many easy ones.

Nodes whose own ``v`` is at or below the stagnation threshold (the driver's ``v_min`` rule),
and nodes whose streamline passes through such slow flow or leaves the grid's x range, are
excluded and counted in :class:`Reference`.  Results are cached to disk, keyed by the scene's
analytic parameters, the law, the nodes and the tolerances.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from orientflow.errors import ReferenceError
from orientflow.laws.base import Law
from orientflow.projections import principal_angle, wrap_axial
from orientflow.scenes.hopper import hopper_velocity, inlet_orientation
from orientflow.scenes.scene import Scene
from orientflow.scenes.silo import axisymmetric_inlet, cone_velocity, silo_velocity
from orientflow.tensors import rate, zeta

CACHE_ENV = "ORIENTFLOW_REFERENCE_CACHE"
_CACHE_VERSION = 2  # 2: the field is described by its generator functions


@dataclass
class Reference:
    """A reference orientation field on a scene's nodes.

    Attributes:
        A: ``(ny, nx, 3, 3)`` tensors; NaN where ``computed`` is False.
        computed: ``(ny, nx)`` nodes with a reference value.
        requested: ``(ny, nx)`` nodes that were asked for.
        excluded_stagnant: requested nodes with ``v <= v_min max(v)`` at the node.
        excluded_streamline: requested nodes whose streamline crosses slow flow
            (``v <= v_min max(v)``) or leaves the grid's x range on the way up.
        excluded_failed: requested nodes whose ODE solve failed.
        landing_error: ``(ny, nx)`` distance, mm, between the node and where the forward
            integration of the traced streamline lands (a measure of the trace's accuracy).
        rtol, atol: tolerances of both integrations.
        info: counts and timings, for reports.
    """

    A: np.ndarray
    computed: np.ndarray
    requested: np.ndarray
    excluded_stagnant: np.ndarray
    excluded_streamline: np.ndarray
    excluded_failed: np.ndarray
    landing_error: np.ndarray
    rtol: float
    atol: float
    info: dict = field(default_factory=dict)

    def summary(self) -> str:
        """One line: how many nodes were computed and why the others were excluded."""
        return (f"reference at {int(self.computed.sum())} of {int(self.requested.sum())} "
                f"requested nodes (rtol {self.rtol:.0e}); excluded: "
                f"{int(self.excluded_stagnant.sum())} stagnant, "
                f"{int(self.excluded_streamline.sum())} via slow flow or leaving the grid, "
                f"{int(self.excluded_failed.sum())} failed")


Velocity = tuple[np.ndarray, np.ndarray, np.ndarray]  # u, v (mm/s) and L (1/s) at points


@dataclass(frozen=True)
class _Field:
    """An analytic scene in the frame of its grid, x (mm; the radius of an axisymmetric
    scene) and y (mm, downward): its generator's exact velocity and inlet.

    Attributes:
        flow: the generator's velocity function ``flow(X, z, *flow_parameters) -> (u, v, L)``
            (:func:`hopper_velocity`, :func:`silo_velocity`, :func:`cone_velocity`), with
            ``X = x - x_centre`` and z the height above the outlet (or apex).
        flow_parameters: its parameters after ``(X, z)``.
        x_centre: x of the hopper's centre, mm (0: the axis of an axisymmetric scene).
        z_of_y0: z of ``y = 0``, mm.
        inlet_of: the generator's inlet ``inlet_of(X, size, eigenvalues, tilt)``
            (:func:`inlet_orientation`, :func:`axisymmetric_inlet`); ``inlet_size`` its
            width (hopper) or wall radius at the top row (axisymmetric), mm.
        inlet_eigenvalues, inlet_tilt: the inlet's eigenvalues and tilt (radians).
    """

    flow: Callable[..., Velocity]
    flow_parameters: tuple[float, ...]
    x_centre: float
    z_of_y0: float
    inlet_of: Callable[..., np.ndarray]
    inlet_size: float
    inlet_eigenvalues: tuple[float, float, float]
    inlet_tilt: float

    def velocity(self, x: np.ndarray, y: np.ndarray) -> Velocity:
        """``(u, v, L)`` at the points ``(x, y)`` (any broadcasting shapes)."""
        return self.flow(x - self.x_centre, self.z_of_y0 - y, *self.flow_parameters)

    def inlet(self, x: np.ndarray) -> np.ndarray:
        """The inlet tensors ``(n, 3, 3)`` at ``x`` ``(n,)``."""
        return self.inlet_of(x - self.x_centre, self.inlet_size, self.inlet_eigenvalues,
                             self.inlet_tilt)

    def description(self) -> dict[str, object]:
        """What identifies the field, JSON-ready (for the cache key)."""
        return {name: getattr(value, "__name__", value)
                for name, value in self.__dict__.items()}


ANALYTIC_GENERATORS = ("orientflow.kinematic_hopper", "orientflow.kinematic_silo",
                       "orientflow.conical_hopper")


def _analytic_field(scene: Scene) -> _Field:
    p = scene.provenance
    if p.get("generator") not in ANALYTIC_GENERATORS:
        raise ReferenceError(f"scene {scene.name!r} is not an analytic kinematic_hopper scene "
                             "nor an axisymmetric kinematic_silo or conical_hopper one "
                             f"(provenance generator {p.get('generator')!r}); a reference "
                             "needs the exact velocity field")
    if p.get("noise") or p.get("velocity_noise") or p.get("modified"):
        raise ReferenceError(f"scene {scene.name!r} was modified after generation "
                             "(noise or edits); its velocity is no longer the analytic field")
    first, second, third = (float(e) for e in p["inlet_eigenvalues"])
    eigenvalues, tilt = (first, second, third), float(p["inlet_tilt_rad"])
    last_row = float(scene.y[-1])
    if p["generator"] == "orientflow.kinematic_silo":
        radius = float(p["radius_mm"])
        return _Field(silo_velocity, (radius, float(p["orifice_radius_mm"]), float(p["B_mm"]),
                                      float(p["mean_velocity_mm_s"])),
                      0.0, float(p["height_above_orifice_mm"]) + last_row,
                      axisymmetric_inlet, radius, eigenvalues, tilt)
    if p["generator"] == "orientflow.conical_hopper":
        z_outlet = float(p["z_of_last_row_mm"])
        return _Field(cone_velocity, (float(np.radians(p["half_angle_deg"])),
                                      float(p["profile_width"]),
                                      float(p["outlet_velocity_mm_s"]) * z_outlet**2),
                      0.0, z_outlet + last_row, axisymmetric_inlet, float(p["top_radius_mm"]),
                      eigenvalues, tilt)
    width = float(p["width_mm"])
    return _Field(hopper_velocity, (width, float(p["outlet_width_mm"]), float(p["B_mm"]),
                                    float(p["mean_velocity_mm_s"])),
                  float(scene.x.mean()), float(p["height_above_outlet_mm"]) + last_row,
                  inlet_orientation, width, eigenvalues, tilt)


def default_cache_dir() -> Path:
    """``$ORIENTFLOW_REFERENCE_CACHE`` or ``~/.cache/orientflow/reference``."""
    env = os.environ.get(CACHE_ENV)
    return Path(env) if env else Path.home() / ".cache" / "orientflow" / "reference"


def _cache_key(scene: Scene, field_: _Field, law: Law, nodes: np.ndarray, rtol: float,
               atol: float, v_min: float) -> str:
    description = {
        "version": _CACHE_VERSION, "field": field_.description(), "x": [scene.x[0], scene.dx,
        scene.x.size], "y": [scene.y[0], scene.dy, scene.y.size], "r_g": scene.r_g,
        "law": [type(law).__module__, type(law).__qualname__, law.values],
        "rtol": rtol, "atol": atol, "v_min": v_min,
        "nodes": hashlib.sha1(np.packbits(nodes).tobytes()).hexdigest(),
    }
    text = json.dumps(description, sort_keys=True, default=float)
    return hashlib.sha1(text.encode()).hexdigest()[:20]


def _trace_back(field_: _Field, x_node: np.ndarray, y_node: np.ndarray, y0: float,
                v_threshold: float, rtol: float, atol: float):
    """Feet ``x(y0)`` of the streamlines through the nodes, and whether each stayed in flow.

    Returns ``(x_foot, ok, min_v)``; ``ok`` False where the solve failed.
    """
    span = y_node - y0

    def rhs(tau, x):
        y = y0 + tau * span
        u, v, _ = field_.velocity(x, y)
        return span * u / np.maximum(v, v_threshold)

    sol = solve_ivp(rhs, (1.0, 0.0), x_node, method="DOP853", rtol=rtol, atol=atol,
                    dense_output=True)
    if not sol.success:
        return np.full_like(x_node, np.nan), np.zeros(x_node.shape, bool), None
    # The slowest flow met on the way: sample the dense streamline densely in tau.
    taus = np.linspace(0.0, 1.0, 65)
    xs = sol.sol(taus)  # (n, 65)
    _, vs, _ = field_.velocity(xs, y0 + taus[None, :] * span[:, None])
    return sol.y[:, -1], np.ones(x_node.shape, bool), (vs.min(axis=1), xs.min(axis=1),
                                                      xs.max(axis=1))


def _integrate_forward(field_: _Field, law: Law, r_g: float, x_foot: np.ndarray,
                       y_node: np.ndarray, y0: float, rtol: float, atol: float):
    """``(A at the nodes (n, 3, 3), landing x (n,), success)`` from the streamline feet."""
    n = x_foot.size
    span = y_node - y0
    A0 = field_.inlet(x_foot).reshape(n, 9)

    def rhs(tau, state):
        state = state.reshape(n, 10)
        x, A = state[:, 0], state[:, 1:].reshape(n, 3, 3)
        y = y0 + tau * span
        u, v, L = field_.velocity(x, y)
        lam, psi = law(r_g, A)
        dA = rate(A, L, lam, psi) * (span / v)[:, None, None]
        return np.concatenate([(span * u / v)[:, None], dA.reshape(n, 9)], axis=1).ravel()

    start = np.concatenate([x_foot[:, None], A0], axis=1).ravel()
    sol = solve_ivp(rhs, (0.0, 1.0), start, method="DOP853", rtol=rtol, atol=atol)
    end = sol.y[:, -1].reshape(n, 10)
    A = end[:, 1:].reshape(n, 3, 3)
    return 0.5 * (A + np.swapaxes(A, -1, -2)), end[:, 0], bool(sol.success)


def reference_solution(
    scene: Scene,
    law: Law,
    *,
    nodes: np.ndarray | None = None,
    rtol: float = 1e-10,
    atol: float = 1e-12,
    v_min: float = 1e-3,
    batch: int = 64,
    cache_dir: str | Path | None | bool = None,
    progress: bool = False,
) -> Reference:
    """The streamline reference of an analytic scene (see the module docstring).

    Args:
        scene: a scene made by :func:`orientflow.kinematic_hopper`,
            :func:`orientflow.kinematic_silo` or :func:`orientflow.conical_hopper`
            (unmodified velocity).
        law: parameter law; may depend on A (it is evaluated on the integrated A).
        nodes: boolean ``(ny, nx)`` mask of the nodes wanted; default the analysis window.
        rtol, atol: tolerances of both ODE solves (A and x are O(1) and O(100) mm).
        v_min: stagnation threshold as a fraction of ``max(v)`` of the scene's grid, as in
            :func:`orientflow.solve`.
        batch: streamlines integrated together in one ODE system.
        cache_dir: directory of the disk cache; None uses :func:`default_cache_dir`,
            False disables caching.
        progress: print one line per batch to stderr.

    Returns:
        The :class:`Reference`.

    Raises:
        ReferenceError: the scene is not analytic, or ``nodes`` has the wrong shape.
    """
    field_ = _analytic_field(scene)
    ny, nx = scene.shape
    requested = scene.window_mask() if nodes is None else np.asarray(nodes, dtype=bool)
    if requested.shape != (ny, nx):
        raise ReferenceError(f"nodes must be a boolean mask of shape {(ny, nx)}, "
                             f"got {requested.shape}")
    rtol, atol = float(rtol), float(atol)
    path = None
    if cache_dir is not False:
        directory = (default_cache_dir() if cache_dir is None or cache_dir is True
                     else Path(cache_dir))
        key = _cache_key(scene, field_, law, requested, rtol, atol, v_min)
        path = directory / f"{scene.name}-{key}.npz"
        if path.exists():
            return _load(path)

    started = time.perf_counter()
    v_threshold = v_min * float(np.max(scene.v))
    stagnant = requested & (scene.v <= v_threshold)
    todo_rows, todo_cols = np.nonzero(requested & ~stagnant)
    A = np.full((ny, nx, 3, 3), np.nan)
    computed = np.zeros((ny, nx), bool)
    via_slow = np.zeros((ny, nx), bool)
    failed = np.zeros((ny, nx), bool)
    landing = np.full((ny, nx), np.nan)
    y0 = float(scene.y[0])
    x_low, x_high = float(scene.x[0]), float(scene.x[-1])

    inlet_row = todo_rows == 0
    A[0, todo_cols[inlet_row]] = field_.inlet(scene.x[todo_cols[inlet_row]])
    computed[0, todo_cols[inlet_row]] = True
    landing[0, todo_cols[inlet_row]] = 0.0
    todo_rows, todo_cols = todo_rows[~inlet_row], todo_cols[~inlet_row]

    n_batches = -(-todo_rows.size // batch)
    for b in range(n_batches):
        rows, cols = todo_rows[b * batch:(b + 1) * batch], todo_cols[b * batch:(b + 1) * batch]
        x_node, y_node = scene.x[cols], scene.y[rows]
        x_foot, ok, path_stats = _trace_back(field_, x_node, y_node, y0, v_threshold, rtol,
                                             atol)
        if path_stats is None:
            failed[rows, cols] = True
            continue
        min_v, min_x, max_x = path_stats
        slow = (min_v <= v_threshold) | (min_x < x_low - 1e-9) | (max_x > x_high + 1e-9)
        via_slow[rows[slow], cols[slow]] = True
        good = ~slow
        if not good.any():
            continue
        A_node, x_land, success = _integrate_forward(field_, law, scene.r_g, x_foot[good],
                                                     y_node[good], y0, rtol, atol)
        r, c = rows[good], cols[good]
        if not success or not np.all(np.isfinite(A_node)):
            failed[r, c] = True
            continue
        A[r, c] = A_node
        computed[r, c] = True
        landing[r, c] = np.abs(x_land - x_node[good])
        if progress:
            print(f"  reference {scene.name}: batch {b + 1}/{n_batches}", file=sys.stderr,
                  end="\r", flush=True)
    if progress and n_batches:
        print(file=sys.stderr)

    reference = Reference(
        A=A, computed=computed, requested=requested, excluded_stagnant=stagnant,
        excluded_streamline=via_slow, excluded_failed=failed, landing_error=landing,
        rtol=rtol, atol=atol,
        info={"seconds": time.perf_counter() - started, "n_requested": int(requested.sum()),
              "n_computed": int(computed.sum()), "n_stagnant": int(stagnant.sum()),
              "n_via_slow_flow": int(via_slow.sum()), "n_failed": int(failed.sum()),
              "max_landing_error_mm": float(np.nanmax(landing, initial=0.0))},
    )
    if path is not None:
        _save(path, reference)
    return reference


_ARRAYS = ("A", "computed", "requested", "excluded_stagnant", "excluded_streamline",
           "excluded_failed", "landing_error")


def _save(path: Path, reference: Reference) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    # A name of this process's own: two processes that compute the same reference at once
    # (the test suite's two workers share one cache folder) must not write into one file.
    temporary = path.with_name(f"{path.name}.{os.getpid()}.tmp.npz")
    np.savez_compressed(temporary, rtol=reference.rtol, atol=reference.atol,
                        info=json.dumps(reference.info),
                        **{name: getattr(reference, name) for name in _ARRAYS})
    os.replace(temporary, path)


def _load(path: Path) -> Reference:
    with np.load(path) as data:
        return Reference(**{name: data[name] for name in _ARRAYS}, rtol=float(data["rtol"]),
                         atol=float(data["atol"]), info=json.loads(str(data["info"])))


@dataclass(frozen=True)
class ErrorReport:
    """Error of a solution against a reference over the nodes both trust.

    Attributes:
        mean_frobenius, max_frobenius: mean and max of ``|A - A_ref|_F``.
        mean_theta, max_theta: in-plane principal angle error, radians, wrapped axially.
        mean_zeta, max_zeta: error of the ordering ``zeta`` (3D, thesis eq. 3.18).
        n_nodes: nodes compared (reference computed, solution valid, in ``nodes``).
    """

    mean_frobenius: float
    max_frobenius: float
    mean_theta: float
    max_theta: float
    mean_zeta: float
    max_zeta: float
    n_nodes: int


def solution_error(A: np.ndarray, valid: np.ndarray, reference: Reference,
                   nodes: np.ndarray | None = None) -> ErrorReport:
    """Compare ``A`` ``(ny, nx, 3, 3)`` with ``reference`` where both are trusted.

    Args:
        A: the solution's tensors.
        valid: ``(ny, nx)`` nodes where the solution is valid.
        reference: the reference.
        nodes: optional extra mask (e.g. the analysis window); default all requested nodes.

    Raises:
        ReferenceError: no node is shared.
    """
    mask = reference.computed & np.asarray(valid, bool)
    if nodes is not None:
        mask &= np.asarray(nodes, bool)
    if not mask.any():
        raise ReferenceError("the solution and the reference share no trusted node")
    model, exact = A[mask], reference.A[mask]
    frobenius = np.linalg.norm(model - exact, axis=(-2, -1))
    # The major in-plane principal axes (eq. 4.3 on the in-plane blocks), compared axially.
    d_theta = np.abs(wrap_axial(principal_angle(model[..., :2, :2])
                                - principal_angle(exact[..., :2, :2])))
    d_zeta = np.abs(zeta(model) - zeta(exact))
    return ErrorReport(float(frobenius.mean()), float(frobenius.max()), float(d_theta.mean()),
                       float(d_theta.max()), float(d_zeta.mean()), float(d_zeta.max()),
                       int(mask.sum()))


__all__ = ["CACHE_ENV", "ErrorReport", "Reference", "ReferenceError", "default_cache_dir",
           "reference_solution", "solution_error"]
