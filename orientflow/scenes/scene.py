"""The input of a solve: grid, velocity, grain, inlet orientation, and optional extras."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from orientflow.errors import SceneError
from orientflow.gradients import DEFAULT_GRADIENT, estimate_noise, make_estimator
from orientflow.kinematics import Kinematics
from orientflow.projections import MEASUREMENT_CONVENTIONS

# The thesis's analysis window: rows 5..110 and columns 25..55, 1-based inclusive (MATLAB),
# stored 0-based half-open as (row_start, row_stop, col_start, col_stop).
THESIS_WINDOW = (4, 110, 24, 55)


# Tolerances of the tensor checks: absolute, loose enough for data stored in float32.
SYMMETRY_TOLERANCE = 1e-6
TRACE_TOLERANCE = 1e-6
# Eigenvalues of A_inlet must lie in [-tol, 1 + tol] (docs/scene-format.md: in [0, 1]).
EIGENVALUE_TOLERANCE = 1e-6
# Downward velocity below -max(UPWARD_FLOW_TOLERANCE * max(v), UPWARD_FLOW_NOISE_SIGMAS *
# noise level) is upward flow, which a march from the top row down cannot represent; smaller
# negative values are noise in a stagnant zone and are handled by the solver's stagnation
# policy (held, marked invalid).  Five standard deviations: white noise on the ~10^4-10^5
# nodes of a PIV field reaches about 4-4.5 of them, so noise alone is never refused, while
# coherent upward flow above the noise is.
UPWARD_FLOW_TOLERANCE = 0.01
UPWARD_FLOW_NOISE_SIGMAS = 5.0


def _fail(where: str, name: str, detail: str) -> SceneError:
    return SceneError(f"{where}{name} {detail}", field=name, detail=detail)


def _uniform_spacing(coords: np.ndarray, name: str, where: str) -> float:
    if coords.ndim != 1 or coords.size < 3:
        raise _fail(where, name, f"must be a 1-D array of at least 3 node coordinates, "
                                 f"got shape {coords.shape}")
    if not np.all(np.isfinite(coords)):
        raise _fail(where, name, f"has {np.count_nonzero(~np.isfinite(coords))} non-finite "
                                 "values")
    steps = np.diff(coords)
    if np.any(steps <= 0):
        raise _fail(where, name, "must be strictly increasing (monotonic), but decreases or "
                                 f"repeats after node {int(np.argmax(steps <= 0))}")
    spacing = float(steps.mean())
    if np.abs(steps - spacing).max() > 1e-6 * spacing:
        raise _fail(where, name, f"must be uniformly spaced (steps range "
                                 f"{steps.min():.6g} to {steps.max():.6g} mm)")
    return spacing


@dataclass(eq=False)
class Scene:
    """Everything one solve needs, and what one score compares against.

    Required (keyword construction):
        x: node x coordinates, shape ``(nx,)``, mm, uniformly spaced, increasing to the right.
        y: node y coordinates, shape ``(ny,)``, mm, uniformly spaced, increasing downward;
            row 0 is the inlet row.
        u, v: velocity components, shape ``(ny, nx)``, mm/s; v > 0 is downward flow.
        r_g: grain shape ratio ``(l - d)/(l + d)`` in (-1, 1); prolate > 0, oblate < 0.
        A_inlet: orientation tensors of the inlet row, shape ``(nx, 3, 3)``.
        name: identifier used in run directories and tables.

    Optional:
        grad_exact: exact velocity gradient ``(ny, nx, 3, 3)`` in 1/s, for testing.
        measurement: measured 2D traceless tensors Q ``(ny, nx, 2, 2)`` in the experiment's
            convention (science.md section 4); without it a run solves and does not score.
        window: analysis window ``(row_start, row_stop, col_start, col_stop)``, 0-based,
            half-open; None means the whole grid.
        grain: metadata, e.g. ``{"material": "jasmine rice", "minor_mm": 1.5, ...}``.
        provenance: where the scene came from (generator, truth law, noise, seed, ...).
        measurement_convention: which grain axis the measured Q describes:
            ``"symmetry_axis"`` (like the model's A), ``"long_axis"`` (the grains' long axes;
            for oblate grains the model's tensor is turned by 90 degrees before comparing) or
            ``"spectral"`` (Fourier spectral tensor, perpendicular to the long axes); see
            :mod:`orientflow.projections`.
        measurement_valid: boolean ``(ny, nx)``, False where nothing was measured (those
            nodes are not scored; their Q must still be finite, e.g. 0); None means all.
        validation: arrays kept apart for validation only, never used by a solve or a
            score, e.g. a synthetic scene's clean velocity and 3D truth (name -> array,
            each with leading shape ``(ny, nx)`` or ``(nx,)``; see docs/scene-format.md).

    Validation (raising :class:`SceneError` naming the input and what is wrong): shapes,
    finite values, strictly increasing uniform x and y, ``A_inlet`` symmetric with trace 1,
    ``measurement`` symmetric and traceless, some downward flow and no upward flow beyond
    ``max(UPWARD_FLOW_TOLERANCE * max(v), UPWARD_FLOW_NOISE_SIGMAS * noise)`` (the median
    estimate of the noise level, which local upward flow cannot inflate),
    window inside the grid, r_g in (-1, 1).

    Derived on construction:
        dx, dy: the grid spacings, mm.
        velocity_noise: the noise level of ``u, v`` estimated from their high-frequency
            residual (:func:`orientflow.gradients.estimate_noise`), mm/s per component.
    """

    x: np.ndarray
    y: np.ndarray
    u: np.ndarray
    v: np.ndarray
    r_g: float
    A_inlet: np.ndarray
    name: str = "scene"
    grad_exact: np.ndarray | None = None
    measurement: np.ndarray | None = None
    window: tuple[int, int, int, int] | None = None
    grain: dict[str, Any] = field(default_factory=dict)
    provenance: dict[str, Any] = field(default_factory=dict)
    measurement_convention: str = "symmetry_axis"
    measurement_valid: np.ndarray | None = None
    validation: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        where = f"scene {self.name!r}: "
        self.x = np.asarray(self.x, dtype=float)
        self.y = np.asarray(self.y, dtype=float)
        self.dx = _uniform_spacing(self.x, "x", where)
        self.dy = _uniform_spacing(self.y, "y", where)
        shape = (self.y.size, self.x.size)
        self.u = self._array("u", self.u, shape)
        self.v = self._array("v", self.v, shape)
        self.velocity_noise = estimate_noise(self.u, self.v)
        self.A_inlet = self._array("A_inlet", self.A_inlet, (self.x.size, 3, 3))
        self._check_tensors("A_inlet", self.A_inlet, trace=1.0)
        self._check_realisable("A_inlet", self.A_inlet)
        self._check_flow()
        if self.grad_exact is not None:
            self.grad_exact = self._array("grad_exact", self.grad_exact, (*shape, 3, 3))
        if self.measurement is not None:
            self.measurement = self._array("measurement", self.measurement, (*shape, 2, 2))
            self._check_tensors("measurement", self.measurement, trace=0.0)
        if self.measurement_valid is not None:
            if self.measurement is None:
                raise _fail(where, "measurement_valid", "is given but the scene has no "
                                                        "measurement")
            mask = np.asarray(self.measurement_valid)
            if mask.shape != shape or mask.dtype.kind not in "bui":
                raise _fail(where, "measurement_valid", f"must be a boolean array of shape "
                                                        f"{shape}, got {mask.dtype} {mask.shape}")
            if mask.dtype.kind != "b" and not np.isin(mask, (0, 1)).all():
                raise _fail(where, "measurement_valid", "must hold only 0/1 or False/True")
            self.measurement_valid = mask.astype(bool)
        if self.measurement_convention not in MEASUREMENT_CONVENTIONS:
            raise _fail(where, "measurement_convention",
                        f"must be one of {MEASUREMENT_CONVENTIONS}, got "
                        f"{self.measurement_convention!r}")
        if isinstance(self.r_g, (bool, np.bool_)) or not (
                isinstance(self.r_g, (int, float, np.integer, np.floating))
                and -1.0 < float(self.r_g) < 1.0):
            raise _fail(where, "r_g", f"must be a number in (-1, 1), got {self.r_g!r}")
        self.r_g = float(self.r_g)
        if self.window is not None:
            try:
                integral = len(self.window) == 4 and all(float(k) == int(k) for k in self.window)
            except (TypeError, ValueError):
                integral = False
            if not integral:
                raise _fail(where, "window", f"must be 4 integers (row_start, row_stop, "
                                             f"col_start, col_stop), got {self.window!r}")
            r0, r1, c0, c1 = (int(k) for k in self.window)
            if not (0 <= r0 < r1 <= shape[0] and 0 <= c0 < c1 <= shape[1]):
                raise _fail(where, "window", f"{tuple(self.window)} (rows r0:r1, columns c0:c1, "
                                             f"0-based half-open) lies outside the "
                                             f"{shape[0]} x {shape[1]} grid")
            self.window = (r0, r1, c0, c1)
        self.validation = {str(k): self._array(f"validation/{k}", v, np.shape(v))
                           for k, v in (self.validation or {}).items()}
        self._kinematics: dict[tuple, Kinematics] = {}

    def _array(self, name: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
        where = f"scene {self.name!r}: "
        try:
            array = np.asarray(value, dtype=float)
        except (TypeError, ValueError) as error:
            raise _fail(where, name, f"must be numeric, got {type(value).__name__} "
                                     f"({error})") from None
        if array.shape != shape:
            raise _fail(where, name, f"must have shape {shape}, got {array.shape}")
        if not np.all(np.isfinite(array)):
            count = np.count_nonzero(~np.isfinite(array))
            first = np.unravel_index(int(np.argmax(~np.isfinite(array))), array.shape)
            raise _fail(where, name, f"has {count} non-finite values (NaN or inf), the first "
                                     f"at index {tuple(int(k) for k in first)}")
        return array

    def _check_tensors(self, name: str, tensors: np.ndarray, trace: float) -> None:
        where = f"scene {self.name!r}: "
        asymmetry = np.abs(tensors - np.swapaxes(tensors, -1, -2)).max(axis=(-1, -2))
        if asymmetry.max() > SYMMETRY_TOLERANCE:
            node = np.unravel_index(int(np.argmax(asymmetry)), asymmetry.shape)
            raise _fail(where, name, f"must hold symmetric tensors, but "
                                     f"{int((asymmetry > SYMMETRY_TOLERANCE).sum())} are not "
                                     f"(largest |T - T^T| entry {asymmetry.max():.3g} at node "
                                     f"{tuple(int(k) for k in node)})")
        trace_error = np.abs(np.trace(tensors, axis1=-2, axis2=-1) - trace)
        if trace_error.max() > TRACE_TOLERANCE:
            node = np.unravel_index(int(np.argmax(trace_error)), trace_error.shape)
            what = "trace 1" if trace == 1.0 else "trace 0 (Q11 = -Q22)"
            raise _fail(where, name, f"must hold tensors of {what}, but "
                                     f"{int((trace_error > TRACE_TOLERANCE).sum())} do not "
                                     f"(largest error {trace_error.max():.3g} at node "
                                     f"{tuple(int(k) for k in node)})")

    def _check_realisable(self, name: str, tensors: np.ndarray) -> None:
        """Eigenvalues of the (symmetric, trace-1) orientation tensors in [0, 1]."""
        eigenvalues = np.linalg.eigvalsh(0.5 * (tensors + np.swapaxes(tensors, -1, -2)))
        smallest, largest = eigenvalues[..., 0], eigenvalues[..., -1]
        failing = (smallest < -EIGENVALUE_TOLERANCE) | (largest > 1.0 + EIGENVALUE_TOLERANCE)
        if failing.any():
            node = int(np.argmax(failing))
            raise _fail(f"scene {self.name!r}: ", name,
                        f"must hold realisable orientation tensors (eigenvalues in [0, 1]), "
                        f"but {int(failing.sum())} do not (eigenvalues "
                        f"{np.round(eigenvalues[node], 6).tolist()} at node {node})")

    def _check_flow(self) -> None:
        where = f"scene {self.name!r}: "
        v_max = float(self.v.max())
        if v_max <= 0.0:
            raise _fail(where, "v", f"must be positive (downward) somewhere, but its largest "
                                    f"value is {v_max:.6g} mm/s: nothing flows")
        # The median estimate: a patch of upward flow must not inflate the level that would
        # excuse it.
        noise = estimate_noise(self.u, self.v, quantile=0.5)
        tolerance = max(UPWARD_FLOW_TOLERANCE * v_max, UPWARD_FLOW_NOISE_SIGMAS * noise)
        upward = self.v < -tolerance
        if upward.any():
            node = np.unravel_index(int(np.argmax(upward)), upward.shape)
            raise _fail(where, "v", f"has {int(upward.sum())} nodes of upward flow (v below "
                                    f"-{tolerance:.4g} mm/s, the larger of "
                                    f"{UPWARD_FLOW_TOLERANCE:g} max(v) and "
                                    f"{UPWARD_FLOW_NOISE_SIGMAS:g} times the estimated noise "
                                    f"level {noise:.3g} mm/s), the first at "
                                    f"(row, column) {tuple(int(k) for k in node)}, which a march "
                                    "from the top row down cannot represent; check the sign "
                                    "convention (v > 0 is downward)")

    @property
    def shape(self) -> tuple[int, int]:
        """``(ny, nx)``."""
        return self.v.shape

    def kinematics(self, exact: bool = False, gradient: Any = DEFAULT_GRADIENT) -> Kinematics:
        """Velocity gradients and the velocity the march uses, computed once per scene and
        estimator, and cached.

        Args:
            exact: use ``grad_exact`` (and the raw ``u, v``) instead of estimating.
            gradient: the gradient estimator, a name in
                :data:`orientflow.gradients.GRADIENT_ESTIMATORS` or an instance (None:
                plain finite differences); ignored with ``exact``.  The default is
                :func:`orientflow.solve`'s.
        """
        key = self._kinematics_key(exact, gradient)
        if key not in self._kinematics:
            if exact:
                if self.grad_exact is None:
                    raise SceneError(f"scene {self.name!r} has no exact velocity gradient")
                self._kinematics[key] = Kinematics(self.grad_exact, self.u, self.v,
                                                   self.velocity_noise, {"method": "exact"})
            else:
                self._kinematics[key] = Kinematics.from_velocity(
                    self.u, self.v, self.dx, self.dy, key[1], self.velocity_noise)
        return self._kinematics[key]

    @staticmethod
    def _kinematics_key(exact: bool, gradient: Any) -> tuple:
        return (bool(exact), None if exact else make_estimator(gradient))

    def top_rows(self, rows: int, exact: bool = False,
                 gradient: Any = DEFAULT_GRADIENT) -> Scene:
        """The scene's rows ``0 .. rows - 1``, carrying the kinematics of the whole scene.

        The velocity, its gradient and the noise level are estimated on the whole scene
        (with ``exact`` and ``gradient`` as :meth:`kinematics` takes them) and cut, so a
        march of the returned scene with the same options gives exactly the rows of the
        march of the whole scene, provided ``v_min`` is rescaled to the whole field's
        largest ``v`` (see :func:`orientflow.fitting.fitting_scene`).
        """
        whole = self.kinematics(exact=exact, gradient=gradient)
        crop = {name: getattr(self, name)[:rows] for name in (
            "u", "v", "grad_exact", "measurement", "measurement_valid")
            if getattr(self, name, None) is not None}
        # Validation arrays are the whole scene's: a cut scene carries none.
        cut = dataclasses.replace(self, y=self.y[:rows], validation={}, **crop)
        cut._kinematics[self._kinematics_key(exact, gradient)] = Kinematics(
            whole.L[:rows], None if whole.u is None else whole.u[:rows],
            None if whole.v is None else whole.v[:rows], whole.noise_level,
            dict(whole.settings))
        return cut

    def subgrid(self, rows: slice = slice(None), columns: slice = slice(None),
                name: str | None = None) -> Scene:
        """The scene on the nodes ``[rows, columns]`` (slices with positive steps).

        Cropping and coarsening (e.g. ``rows=slice(None, None, 2)``) keep every field's
        values at the kept nodes.  The kept rows must start at row 0, because the inlet
        orientation is known only there.  The window keeps the kept nodes inside the old
        window (None if none are).
        """
        row_index = np.arange(self.shape[0])[rows]
        col_index = np.arange(self.shape[1])[columns]
        if row_index.size < 3 or col_index.size < 3 or row_index[0] != 0:
            raise SceneError(f"scene {self.name!r}: a subgrid needs at least 3 rows and 3 "
                             "columns and must start at the inlet row 0", field="subgrid")
        if np.any(np.diff(row_index) <= 0) or np.any(np.diff(col_index) <= 0):
            raise SceneError(f"scene {self.name!r}: subgrid slices need positive steps",
                             field="subgrid")
        window = None
        if self.window is not None:
            r0, r1, c0, c1 = self.window
            kept_rows = np.flatnonzero((row_index >= r0) & (row_index < r1))
            kept_cols = np.flatnonzero((col_index >= c0) & (col_index < c1))
            if kept_rows.size and kept_cols.size:
                window = (int(kept_rows[0]), int(kept_rows[-1]) + 1, int(kept_cols[0]),
                          int(kept_cols[-1]) + 1)
        grid = np.ix_(row_index, col_index)

        def pick(array: np.ndarray | None) -> np.ndarray | None:
            return None if array is None else array[grid]

        validation = {}
        for key, array in self.validation.items():
            if array.shape[:2] == self.shape:
                validation[key] = array[grid]
            elif array.shape[:1] == (self.shape[1],):
                validation[key] = array[col_index]

        return Scene(
            x=self.x[col_index], y=self.y[row_index], u=self.u[grid], v=self.v[grid],
            r_g=self.r_g, A_inlet=self.A_inlet[col_index], name=name or f"{self.name}_subgrid",
            grad_exact=pick(self.grad_exact), measurement=pick(self.measurement),
            window=window, grain=dict(self.grain),
            provenance={**self.provenance, "subgrid": {"rows": [int(k) for k in row_index],
                                                       "columns": [int(k) for k in col_index]}},
            measurement_convention=self.measurement_convention,
            measurement_valid=pick(self.measurement_valid), validation=validation,
        )

    def window_mask(self) -> np.ndarray:
        """Boolean ``(ny, nx)`` mask of the analysis window (all True without a window)."""
        mask = np.zeros(self.shape, dtype=bool)
        r0, r1, c0, c1 = self.window or (0, self.shape[0], 0, self.shape[1])
        mask[r0:r1, c0:c1] = True
        return mask
