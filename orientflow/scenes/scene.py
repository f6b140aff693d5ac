"""The input of a solve: grid, velocity, grain, inlet orientation, and optional extras."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from orientflow.errors import SceneError
from orientflow.gradients import estimate_noise, median
from orientflow.projections import MEASUREMENT_CONVENTIONS
from orientflow.tensors import REALISABILITY_TOLERANCE

# The thesis's analysis window: rows 5..110 and columns 25..55, 1-based inclusive (MATLAB),
# stored 0-based half-open as (row_start, row_stop, col_start, col_stop).
THESIS_WINDOW = (4, 110, 24, 55)


# Tolerances of the tensor checks, absolute: at least these, and PRECISION_ULPS units of
# the precision the data were stored in (float32: 7.6e-6; :func:`stored_tolerance`).  An
# inlet accepted within them is repaired to within the march's own test
# (orientflow.tensors.REALISABILITY_TOLERANCE), so the march never masks what was accepted.
SYMMETRY_TOLERANCE = 1e-6
TRACE_TOLERANCE = 1e-6
# Eigenvalues of A_inlet must lie in [-tol, 1 + tol] (docs/scene-format.md: in [0, 1]).
EIGENVALUE_TOLERANCE = 1e-6
PRECISION_ULPS = 64
# Largest grid a scene may have (nodes, ny * nx), in every format; file readers check it from
# the stored shapes before reading any data, so a small file cannot make them allocate
# gigabytes.
MAX_NODES = 4_000_000
# Longest scene name accepted; names label tables, logs and (sanitised) file names.
MAX_NAME_LENGTH = 200
# Measured Q: |Q|_F = sqrt(2 (Q11^2 + Q12^2)) is the 2D eigenvalue gap, in [0, 1]; noise can
# push single nodes above 1 (the packaged scenes' sigma of 0.02 reaches 1.04), so a node is
# refused only above MAX_MEASUREMENT_NORM: 1 + 5 sqrt(2) sigma for a noise sigma of 0.28 per
# component, far noisier than any usable measurement.  A field whose median is above
# 1 + MEDIAN_NORM_EXCESS is scaled wrong whatever its noise (noise moves the median little).
MAX_MEASUREMENT_NORM = 3.0
MEDIAN_NORM_EXCESS = 0.1
# Grid spacings (mm) and the largest speed (mm/s) a march can take: beyond these the
# characteristic's h u / v and the scheme's rates under- or overflow (a spacing of 1e-320 or
# v = 1e-310 once gave an IndexError deep in the march).  Both are far outside any granular
# flow in mm and mm/s, so a value outside is a unit mistake.
SPACING_RANGE_MM = (1e-6, 1e6)
SPEED_RANGE_MM_S = (1e-9, 1e9)


def stored_tolerance(dtype: Any, floor: float) -> float:
    """The absolute tolerance of a check on values stored as ``dtype``: ``floor``, or
    ``PRECISION_ULPS`` units of the dtype's precision if that is larger (float32: 7.6e-6,
    float16: 0.06)."""
    dtype = np.dtype(dtype)
    if dtype.kind != "f":
        return floor
    return max(floor, PRECISION_ULPS * float(np.finfo(dtype).eps))


def check_name(name: Any, where: str) -> str:
    """A scene name: printable text (no terminal escape codes, no newlines) of 1 to
    ``MAX_NAME_LENGTH`` characters."""
    if not isinstance(name, str) or not name.isprintable() or not 0 < len(name) <= \
            MAX_NAME_LENGTH:
        raise SceneError(f"{where}name must be printable text of 1 to {MAX_NAME_LENGTH} "
                         f"characters, got {name!r:.80}", field="name",
                         detail=f"must be printable text of 1 to {MAX_NAME_LENGTH} characters")
    return name


def printable_name(text: str, default: str = "imported") -> str:
    """``text`` made a valid scene name: non-printable characters (terminal escape codes,
    newlines) replaced by their backslash escapes, cut to ``MAX_NAME_LENGTH``."""
    return escaped(text)[:MAX_NAME_LENGTH] or default


def escaped(text: str) -> str:
    """``text`` with its non-printable characters (terminal escape codes, newlines) replaced
    by their backslash escapes, safe to print on a terminal."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(text))


def _nearest_realisable(A: np.ndarray) -> np.ndarray:
    """Symmetric trace-1 tensors ``(n, 3, 3)`` with eigenvalues clipped into [0, 1]: the
    repair of tensors accepted within a stored precision's tolerance."""
    sym = 0.5 * (A + np.swapaxes(A, -1, -2))
    values, vectors = np.linalg.eigh(sym)
    values = np.clip(values, 0.0, 1.0)
    values /= values.sum(axis=-1, keepdims=True)
    return np.einsum("...ij,...j,...kj->...ik", vectors, values, vectors)


# Downward velocity below -max(UPWARD_FLOW_TOLERANCE * max(v), UPWARD_FLOW_NOISE_SIGMAS *
# noise level) is upward flow, which a march from the top row down cannot represent; smaller
# negative values are noise in a stagnant zone and are handled by the solver's stagnation
# policy (held, marked invalid).  Five standard deviations: white noise on the ~10^4-10^5
# nodes of a PIV field reaches about 4-4.5 of them, so noise alone is never refused, while
# coherent upward flow above the noise is.
UPWARD_FLOW_TOLERANCE = 0.01
UPWARD_FLOW_NOISE_SIGMAS = 5.0
# What x means: "planar" (x horizontal, no third direction) or "axisymmetric" (x is the radius
# r >= 0 of a swirl-free flow about the vertical axis; docs/model.md section 10).
GEOMETRIES = ("planar", "axisymmetric")


def _numpy_json(value: Any) -> Any:
    if isinstance(value, np.ndarray | np.generic):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def _fail(where: str, name: str, detail: str) -> SceneError:
    return SceneError(f"{where}{name} {detail}", field=name, detail=detail)


def _uniform_spacing(coords: np.ndarray, name: str, where: str,
                     stored: Any = np.float64) -> float:
    """The spacing of strictly increasing, uniform coordinates (mm); steps may differ by
    1e-6 of the spacing, or by the precision the coordinates were stored in (``stored``: a
    float32 grid is uniform to about 1e-7 of its largest coordinate)."""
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
    if not SPACING_RANGE_MM[0] <= spacing <= SPACING_RANGE_MM[1]:
        raise _fail(where, name, f"has a spacing of {spacing:.3g} mm, outside the "
                                 f"{SPACING_RANGE_MM[0]:g} to {SPACING_RANGE_MM[1]:g} mm a "
                                 "march can take; are the coordinates in mm?")
    slack = 1e-6 * spacing
    if np.dtype(stored).kind == "f" and np.dtype(stored).itemsize < 8:
        slack = max(slack, 4 * float(np.finfo(stored).eps) * float(np.abs(coords).max()))
    if np.abs(steps - spacing).max() > slack:
        raise _fail(where, name, f"must be uniformly spaced (steps range "
                                 f"{steps.min():.6g} to {steps.max():.6g} mm)")
    return spacing


def check_measurement_norm(Q: np.ndarray, valid: np.ndarray | None, where: str) -> None:
    """Measured ``Q`` ``(ny, nx, 2, 2)``: |Q|_F of the measured nodes (``valid``, None: all)
    at most ``MAX_MEASUREMENT_NORM`` (noise), and their median at most
    ``1 + MEDIAN_NORM_EXCESS``; above, Q is scaled (degrees, percent, a tensor not divided
    by its trace) and refused with that hint."""
    norm = np.sqrt(2.0) * np.hypot(Q[..., 0, 0], Q[..., 0, 1])
    measured = np.ones(norm.shape, dtype=bool) if valid is None else np.asarray(valid, bool)
    if not measured.any():
        return
    norm = np.where(measured, norm, 0.0)
    worst = np.unravel_index(int(np.argmax(norm)), norm.shape)
    largest, middle = float(norm[worst]), median(norm[measured])
    if largest > MAX_MEASUREMENT_NORM or middle > 1.0 + MEDIAN_NORM_EXCESS:
        raise _fail(where, "measurement",
                    f"must have |Q|_F = sqrt(2 (Q11^2 + Q12^2)) at most 1 (the 2D eigenvalue "
                    f"gap; noise may reach a little above), but it reaches {largest:.4g} at "
                    f"(row, column) {tuple(int(k) for k in worst)} with a median of "
                    f"{middle:.4g}; Q looks scaled (angles in degrees, a percentage, or a "
                    "tensor not divided by its trace?): divide it by the scale")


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
        geometry: ``"planar"`` (default) or ``"axisymmetric"``: x is then the radius r
            (mm, all >= 0; a first column at exactly 0 is the axis), u the radial velocity,
            and the kinematics carry the hoop rate ``u / r`` (:mod:`orientflow.kinematics`).
        grad_exact: exact velocity gradient ``(ny, nx, 3, 3)`` in 1/s, for testing.
        measurement: measured 2D traceless tensors Q ``(ny, nx, 2, 2)`` in the experiment's
            convention (docs/model.md section 4); without it a run solves and does not score.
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
    geometry: str = "planar"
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
        check_name(self.name, where)
        for key in ("grain", "provenance"):
            self._check_metadata(key)
        x_stored, y_stored = (self._stored_dtype(key, value)
                              for key, value in (("x", self.x), ("y", self.y)))
        self.x = self._array("x", self.x, np.shape(self.x))
        self.y = self._array("y", self.y, np.shape(self.y))
        self.dx = _uniform_spacing(self.x, "x", where, x_stored)
        self.dy = _uniform_spacing(self.y, "y", where, y_stored)
        if x_stored.itemsize < 8 or y_stored.itemsize < 8:
            # Uniform within its stored precision: the march assumes exact spacing.
            self.x = self.x[0] + self.dx * np.arange(self.x.size)
            self.y = self.y[0] + self.dy * np.arange(self.y.size)
        self._check_geometry(where)
        shape = (self.y.size, self.x.size)
        if shape[0] * shape[1] > MAX_NODES:
            raise _fail(where, "v", f"is on a grid of {shape[1]} x {shape[0]} nodes, more "
                                    f"than the {MAX_NODES} orientflow solves")
        self.u = self._array("u", self.u, shape)
        self.v = self._array("v", self.v, shape)
        self._check_speeds(where)
        self.velocity_noise = estimate_noise(self.u, self.v)
        inlet_stored = self._stored_dtype("A_inlet", self.A_inlet)
        self.A_inlet = self._array("A_inlet", self.A_inlet, (self.x.size, 3, 3))
        self._check_tensors("A_inlet", self.A_inlet, trace=1.0, stored=inlet_stored)
        self.A_inlet = self._check_realisable("A_inlet", self.A_inlet, stored=inlet_stored)
        self._check_flow()
        if self.grad_exact is not None:
            self.grad_exact = self._array("grad_exact", self.grad_exact, (*shape, 3, 3))
        if self.measurement is not None:
            measured_stored = self._stored_dtype("measurement", self.measurement)
            self.measurement = self._array("measurement", self.measurement, (*shape, 2, 2))
            self._check_tensors("measurement", self.measurement, trace=0.0,
                                stored=measured_stored)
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
        if self.measurement is not None:
            check_measurement_norm(self.measurement, self.measurement_valid, where)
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
        self.validation = {str(k): self._array(f"validation/{k}", v, np.shape(v),
                                               allow_bool=True)
                           for k, v in (self.validation or {}).items()}

    def _check_geometry(self, where: str) -> None:
        if self.geometry not in GEOMETRIES:
            raise _fail(where, "geometry", f"must be one of {GEOMETRIES}, got "
                                           f"{self.geometry!r}")
        if self.geometry == "axisymmetric":
            # A first node within round-off of the axis is the axis (float32 files).
            if abs(self.x[0]) <= 1e-6 * self.dx:
                self.x = self.x - self.x[0]
            if self.x[0] < 0.0:
                raise _fail(where, "x", f"is the radius in an axisymmetric scene and must be "
                                        f">= 0, but starts at {self.x[0]:.6g} mm")

    @property
    def radius(self) -> np.ndarray | None:
        """The columns' distance from the axis ``(nx,)``, mm; None in planar geometry."""
        return self.x if self.geometry == "axisymmetric" else None

    def _stored_dtype(self, name: str, value: Any) -> np.dtype:
        """The dtype ``value`` was given in (float32 data gets tolerances of its precision)."""
        dtype = getattr(value, "dtype", None)
        return np.dtype(dtype) if dtype is not None else np.dtype(np.float64)

    def _check_metadata(self, key: str) -> None:
        """``grain`` and ``provenance`` are dicts that JSON can hold (numpy values allowed):
        refused here, before any solve, rather than when the result is written."""
        value = getattr(self, key)
        if not isinstance(value, dict):
            raise _fail(f"scene {self.name!r}: ", key, f"must be a dict, got "
                                                       f"{type(value).__name__}")
        try:
            json.dumps(value, default=_numpy_json)
        except (TypeError, ValueError, RecursionError) as error:
            raise _fail(f"scene {self.name!r}: ", key, f"must hold only JSON values (text, "
                                                       f"numbers, lists, dicts): {error}"
                        ) from None

    def _check_speeds(self, where: str) -> None:
        """The largest speed at most, and the largest downward speed (the march's step is
        ``h u / v``) at least, what ``SPEED_RANGE_MM_S`` allows; no downward flow at all is
        :meth:`_check_flow`'s to refuse."""
        u_largest, v_largest = float(np.abs(self.u).max()), float(np.abs(self.v).max())
        largest = max(u_largest, v_largest)
        downward = float(self.v.max())
        for what, speed in (("largest", largest), ("largest downward", downward)):
            if 0.0 < speed and not SPEED_RANGE_MM_S[0] <= speed <= SPEED_RANGE_MM_S[1]:
                holder = "u" if what == "largest" and u_largest > v_largest else "v"
                raise _fail(where, holder, f"has a {what} speed of {speed:.3g} mm/s, outside the "
                                        f"{SPEED_RANGE_MM_S[0]:g} to {SPEED_RANGE_MM_S[1]:g} "
                                        "mm/s a march can take; is the velocity in mm/s?")

    def _array(self, name: str, value: Any, shape: tuple[int, ...],
               allow_bool: bool = False) -> np.ndarray:
        where = f"scene {self.name!r}: "
        if not allow_bool and np.asarray(value).dtype.kind == "b":
            raise _fail(where, name, "must be numbers, got booleans (True/False)")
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

    def _check_tensors(self, name: str, tensors: np.ndarray, trace: float,
                       stored: Any = np.float64) -> None:
        where = f"scene {self.name!r}: "
        symmetry_tolerance = stored_tolerance(stored, SYMMETRY_TOLERANCE)
        trace_tolerance = stored_tolerance(stored, TRACE_TOLERANCE)
        asymmetry = np.abs(tensors - np.swapaxes(tensors, -1, -2)).max(axis=(-1, -2))
        if asymmetry.max() > symmetry_tolerance:
            node = np.unravel_index(int(np.argmax(asymmetry)), asymmetry.shape)
            raise _fail(where, name, f"must hold symmetric tensors, but "
                                     f"{int((asymmetry > symmetry_tolerance).sum())} are not "
                                     f"(largest |T - T^T| entry {asymmetry.max():.3g} at node "
                                     f"{tuple(int(k) for k in node)})")
        trace_error = np.abs(np.trace(tensors, axis1=-2, axis2=-1) - trace)
        if trace_error.max() > trace_tolerance:
            node = np.unravel_index(int(np.argmax(trace_error)), trace_error.shape)
            what = "trace 1" if trace == 1.0 else "trace 0 (Q11 = -Q22)"
            raise _fail(where, name, f"must hold tensors of {what}, but "
                                     f"{int((trace_error > trace_tolerance).sum())} do not "
                                     f"(largest error {trace_error.max():.3g} at node "
                                     f"{tuple(int(k) for k in node)})")

    def _check_realisable(self, name: str, tensors: np.ndarray, stored: Any = np.float64
                          ) -> np.ndarray:
        """Eigenvalues of the (symmetric, trace-1) orientation tensors in [0, 1], within the
        tolerance of their stored precision.  Returns the tensors, those accepted but beyond
        the march's ``REALISABILITY_TOLERANCE`` repaired in a copy (symmetrised, eigenvalues
        clipped, trace normalised: changes within the stored precision)."""
        tolerance = stored_tolerance(stored, EIGENVALUE_TOLERANCE)
        eigenvalues = np.linalg.eigvalsh(0.5 * (tensors + np.swapaxes(tensors, -1, -2)))
        smallest, largest = eigenvalues[..., 0], eigenvalues[..., -1]
        failing = (smallest < -tolerance) | (largest > 1.0 + tolerance)
        if failing.any():
            node = int(np.argmax(failing))
            raise _fail(f"scene {self.name!r}: ", name,
                        f"must hold realisable orientation tensors (eigenvalues in [0, 1]), "
                        f"but {int(failing.sum())} do not (eigenvalues "
                        f"{np.round(eigenvalues[node], 6).tolist()} at node {node})")
        loose = ((smallest < -REALISABILITY_TOLERANCE) | (largest > 1 + REALISABILITY_TOLERANCE)
                 | (np.abs(np.trace(tensors, axis1=-2, axis2=-1) - 1.0) > REALISABILITY_TOLERANCE)
                 | (np.abs(tensors - np.swapaxes(tensors, -1, -2)).max(axis=(-1, -2))
                    > REALISABILITY_TOLERANCE))
        if loose.any():
            tensors = tensors.copy()
            tensors[loose] = _nearest_realisable(tensors[loose])
        return tensors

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

    def top_rows(self, rows: int) -> Scene:
        """The scene's rows ``0 .. rows - 1`` (its validation arrays, which are the whole
        scene's, dropped).

        A march of the cut scene gives exactly the rows of the march of the whole scene when
        it is handed the whole scene's kinematics cut the same way
        (:meth:`orientflow.kinematics.Kinematics.top_rows`, as
        :attr:`~orientflow.schemes.options.SolveOptions.kinematics`) and ``v_min`` is
        rescaled to the whole field's largest ``v``: see
        :func:`orientflow.fitting.window.fitting_scene`, which does both.
        """
        crop = {name: getattr(self, name)[:rows] for name in (
            "u", "v", "grad_exact", "measurement", "measurement_valid")
            if getattr(self, name, None) is not None}
        return dataclasses.replace(self, y=self.y[:rows], validation={}, **crop)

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
            geometry=self.geometry,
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
