"""Scenes from the files real users have: MATLAB ``.mat``, NumPy ``.npz``, plain arrays.

Every importer ends in :func:`from_arrays`, which takes the measured Q components and the
velocity on one grid and builds a validated :class:`Scene`; the inlet row comes from the
measurement's first row through a lift (:mod:`orientflow.projections`) unless given.
Variables in a file are found by their orientflow name (``x, y, u, v, Q11, Q12`` and the
optional ``r_g, A_inlet, measurement_valid, window, convention, name``) or through a
``mapping`` from orientflow name to the file's variable name, given as a dict or as the path
of a small YAML file holding that dict.
"""

from __future__ import annotations

import inspect
import logging
import os
import struct
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from orientflow.errors import OrientflowError, reason, require_file
from orientflow.projections import (
    DEFAULT_LIFT,
    MEASUREMENT_CONVENTIONS,
    UNIAXIAL_FRACTION,
    lift,
    to_symmetry_axis,
)
from orientflow.scenes.scene import (
    MAX_NODES,
    Scene,
    SceneError,
    check_measurement_norm,
    printable_name,
)

log = logging.getLogger(__name__)

VARIABLES = ("x", "y", "u", "v", "Q11", "Q12")
OPTIONAL_VARIABLES = ("r_g", "A_inlet", "measurement_valid", "window", "convention", "name")


def _grid_vector(values: np.ndarray, name: str, axis: int, where: str) -> np.ndarray:
    """A 1-D coordinate vector from a vector or a meshgrid array (constant along the other axis)."""
    values = _real_array(values, name, where)
    if values.ndim == 2 and 1 in values.shape:
        values = values.ravel()
    if values.ndim == 1:
        return values
    if values.ndim == 2:
        vector = values[0, :] if axis == 1 else values[:, 0]
        constant = values - (vector[None, :] if axis == 1 else vector[:, None])
        if np.abs(constant).max(initial=0.0) > 1e-9 * max(np.abs(vector).max(initial=1.0), 1.0):
            raise SceneError(f"{where}: {name} is a 2-D array but not a meshgrid (it varies "
                             f"along axis {1 - axis}); give a 1-D vector of node coordinates",
                             field=name)
        return vector
    raise SceneError(f"{where}: {name} must be a 1-D vector or a 2-D meshgrid, got shape "
                     f"{values.shape}", field=name)


# Errors the readers of third-party formats (zipfile, zlib, numpy's .npy reader, scipy's
# MATLAB reader) raise on a damaged or hostile file; each becomes one SceneError.
READER_ERRORS = (OSError, ValueError, TypeError, KeyError, IndexError, EOFError,
                 AttributeError, NotImplementedError, OverflowError, MemoryError,
                 UnicodeDecodeError, zipfile.BadZipFile, zlib.error, struct.error)
# Largest uncompressed size of an .npz archive's members read, bytes (a zip bomb of a few
# kilobytes would otherwise decompress to gigabytes).
MAX_ARCHIVE_BYTES = 2 * 1024**3
# Most values one variable of a file may hold, checked from its header before it is read:
# a 3 x 3 tensor on each of the MAX_NODES nodes (an int8 array of 40000 x 30000 would
# otherwise be read, then converted to 9.6 GB of floats).
MAX_VARIABLE_VALUES = 9 * MAX_NODES


def _check_variable_size(name: str, shape: tuple[int, ...], where: str) -> None:
    size = int(np.prod(shape, dtype=np.int64)) if len(shape) else 1
    if size > MAX_VARIABLE_VALUES:
        raise SceneError(f"{where}: variable {name!r} holds {size} values (shape "
                         f"{tuple(int(k) for k in shape)}), more than the "
                         f"{MAX_VARIABLE_VALUES} orientflow reads (at most {MAX_NODES} nodes)",
                         field=name)


def _npy_shape(zipped: zipfile.ZipFile, member: str) -> tuple[int, ...]:
    """The shape of an .npz member from its .npy header, without reading its data."""
    with zipped.open(member) as handle:
        version = np.lib.format.read_magic(handle)
        if version == (1, 0):
            shape, _, _ = np.lib.format.read_array_header_1_0(handle)
        elif version == (2, 0):
            shape, _, _ = np.lib.format.read_array_header_2_0(handle)
        else:
            raise ValueError(f"unsupported .npy format version {version}")
    return tuple(shape)


def _real_array(value: Any, name: str, where: str, allow_bool: bool = False) -> np.ndarray:
    """``value`` as a float array (float32 kept as it is, so the scene's checks use its
    precision), or a SceneError naming the variable; booleans only where ``allow_bool``."""
    array = np.asarray(value)
    if array.dtype.kind == "c":
        raise SceneError(f"{where}: {name} must be real, got complex values", field=name)
    if array.dtype.kind == "b" and not allow_bool:
        raise SceneError(f"{where}: {name} must be numbers, got booleans (True/False)",
                         field=name)
    if array.dtype.kind not in "fiub":
        raise SceneError(f"{where}: {name} must be a numeric array, got dtype {array.dtype}",
                         field=name)
    return array if array.dtype.kind == "f" else array.astype(float)


def from_arrays(
    x: np.ndarray,
    y: np.ndarray,
    u: np.ndarray,
    v: np.ndarray,
    Q11: np.ndarray,
    Q12: np.ndarray,
    r_g: float,
    *,
    convention: str,
    name: str = "imported",
    window: tuple[int, int, int, int] | None = None,
    window_matlab: tuple[int, int, int, int] | None = None,
    A_inlet: np.ndarray | None = None,
    lift_method: str = DEFAULT_LIFT,
    lift_fraction: float = UNIAXIAL_FRACTION,
    out_of_plane: float = 1.0 / 3.0,
    measurement_valid: np.ndarray | None = None,
    missing: str = "refuse",
    layout: str = "yx",
    y_axis: str = "down",
    grain: dict[str, Any] | None = None,
    provenance: dict[str, Any] | None = None,
    where: str = "imported arrays",
    geometry: str = "planar",
) -> Scene:
    """A scene from gridded velocity and measured Q components.

    Args:
        x: node x coordinates, mm, ``(nx,)`` or a meshgrid ``(ny, nx)``; increasing, uniform.
        y: node y coordinates, mm, ``(ny,)`` or a meshgrid; increasing in the direction of
            ``y_axis``; the first row is the inlet (top) row.
        u, v: velocity, mm/s, ``(ny, nx)`` (see ``layout``).
        Q11, Q12: the measured traceless tensor's components, ``(ny, nx)``; ``Q22 = -Q11``.
        r_g: grain shape ratio in (-1, 1); prolate > 0, oblate < 0.
        convention: which axis Q describes: ``"symmetry_axis"``, ``"long_axis"`` or
            ``"spectral"`` (see :mod:`orientflow.projections`); required, because the
            spectral convention is 90 degrees off the long-axis one.
        name: the scene's name.
        window: analysis window, 0-based half-open ``(row_start, row_stop, col_start,
            col_stop)``; or ``window_matlab``: 1-based inclusive ``(row_first, row_last,
            col_first, col_last)`` as in MATLAB (thesis: ``(5, 110, 25, 55)``).
        A_inlet: inlet tensors ``(nx, 3, 3)``; by default the lift of the first measured row.
        lift_method, lift_fraction, out_of_plane: the lift of the inlet row (see
            :mod:`orientflow.projections` and docs/lifts.md): ``"round_trip"`` (default;
            realisable and projecting back to the measured row exactly, out-of-plane share
            ``A33 = lift_fraction * 2 lambda_min(T)``), ``"fixed_share"`` (``A33 =
            out_of_plane``, in-plane part scaled, does not round-trip) or ``"thesis"``
            (eq. 3.16; non-realisable wherever Q11 < 0).  What the lift reports (method,
            options, nodes clipped because ``|Q|_F > 1``, non-realisable nodes) is stored in
            ``provenance["inlet_lift"]`` and logged when not zero.
        measurement_valid: boolean ``(ny, nx)``, False where nothing was measured.
        missing: what NaN in Q means: ``"refuse"`` (an error) or ``"mask"`` (not measured:
            stored as 0 and marked False in ``measurement_valid``; not allowed in row 0
            unless ``A_inlet`` is given).
        layout: ``"yx"`` if arrays are indexed ``[row=y, column=x]`` (MATLAB meshgrid and
            image order), ``"xy"`` if ``[x, y]`` (they are transposed).
        y_axis: ``"down"`` if y and v point downward (orientflow's frame), ``"up"`` if they
            point upward; then y and v change sign and so does Q12 (a reflection).
        grain, provenance: metadata stored in the scene.
        where: how error messages name the source (importers pass the file name).
        geometry: ``"planar"`` or ``"axisymmetric"`` (x is then the radius, >= 0; see
            :class:`~orientflow.scenes.scene.Scene`).

    Raises:
        SceneError: one message naming the input and what is wrong.
    """
    if convention not in MEASUREMENT_CONVENTIONS:
        raise SceneError(f"{where}: convention must be stated as one of "
                         f"{MEASUREMENT_CONVENTIONS}, got {convention!r}", field="convention")
    for option, value, allowed in (("layout", layout, ("yx", "xy")),
                                   ("y_axis", y_axis, ("down", "up")),
                                   ("missing", missing, ("refuse", "mask"))):
        if value not in allowed:
            raise SceneError(f"{where}: {option} must be one of {allowed}, got {value!r}",
                             field=option)
    for option, share in (("lift_fraction", lift_fraction), ("out_of_plane", out_of_plane)):
        # Checked even when A_inlet is given (then unused): a wrong option is the user's slip.
        if not (isinstance(share, (int, float, np.number)) and 0.0 <= float(share) <= 1.0):
            raise SceneError(f"{where}: {option} must be a number in [0, 1], got {share!r}",
                             field=option)
    if int(np.prod(np.shape(u), dtype=np.int64)) > MAX_NODES:  # before any conversion
        raise SceneError(f"{where}: u has {int(np.prod(np.shape(u), dtype=np.int64))} nodes "
                         f"(shape {np.shape(u)}), more than the {MAX_NODES} orientflow solves",
                         field="u")
    fields: dict[str, np.ndarray] = {}
    given: dict[str, np.ndarray | None] = {"u": u, "v": v, "Q11": Q11, "Q12": Q12,
                                           "measurement_valid": measurement_valid}
    for key, data in given.items():
        if data is None:
            continue
        array = _real_array(data, key, where, allow_bool=key == "measurement_valid")
        if array.ndim != 2:
            raise SceneError(f"{where}: {key} must be a 2-D array, got shape {array.shape}",
                             field=key)
        fields[key] = array.T if layout == "xy" else array
    shape = fields["u"].shape
    for key, array in fields.items():
        if array.shape != shape:
            raise SceneError(f"{where}: {key} has shape {array.shape} but u has {shape}; all "
                             f"fields must be on the same grid", field=key)
    x_vector = _grid_vector(np.asarray(x).T if layout == "xy" else x, "x", 1, where)
    y_vector = _grid_vector(np.asarray(y).T if layout == "xy" else y, "y", 0, where)
    velocity_v = fields["v"]
    Q12_values = fields["Q12"]
    if y_axis == "up":
        y_vector, velocity_v, Q12_values = -y_vector, -velocity_v, -Q12_values

    Q11_values = fields["Q11"]
    holes = ~(np.isfinite(Q11_values) & np.isfinite(Q12_values))
    measured = fields.get("measurement_valid")
    measured = np.ones(shape, dtype=bool) if measured is None else measured.astype(bool)
    if holes.any():
        if missing == "refuse":
            first = np.unravel_index(int(np.argmax(holes)), shape)
            raise SceneError(f"{where}: Q11/Q12 have {int(holes.sum())} non-finite values, the "
                             f"first at (row, column) {tuple(int(k) for k in first)}; pass "
                             "missing='mask' if they mark unmeasured nodes", field="Q11")
        measured = measured & ~holes
        Q11_values = np.where(holes, 0.0, Q11_values)
        Q12_values = np.where(holes, 0.0, Q12_values)
    Q = np.stack([np.stack([Q11_values, Q12_values], axis=-1),
                  np.stack([Q12_values, -Q11_values], axis=-1)], axis=-2)
    # Before the lift, which would otherwise report a scaled Q as clipped noise.
    check_measurement_norm(Q, measured, f"{where}: ")

    r_g_array = np.asarray(r_g)
    if r_g_array.size != 1 or r_g_array.dtype.kind not in "fiu":
        raise SceneError(f"{where}: r_g must be one real number, got {r_g!r:.80}", field="r_g")
    provenance = dict(provenance or {})
    if A_inlet is None:
        if not measured[0].all():
            raise SceneError(f"{where}: the inlet row (row 0) has {int((~measured[0]).sum())} "
                             "unmeasured nodes, so it cannot be lifted; give A_inlet",
                             field="A_inlet")
        options = {"round_trip": {"fraction": lift_fraction},
                   "fixed_share": {"out_of_plane": out_of_plane}}.get(lift_method, {})
        try:
            lifted = lift(to_symmetry_axis(Q[0], float(r_g_array.ravel()[0]), convention),
                          lift_method, **options)
        except ValueError as error:
            raise SceneError(f"{where}: {error}", field="lift_method") from None
        A_inlet = lifted.A
        provenance["inlet_lift"] = lifted.report()
        if lifted.n_clipped or lifted.n_non_realisable:
            log.warning("%s: lifting the inlet row (%s): %d measured node(s) with |Q|_F > 1 "
                        "scaled to 1, %d lifted node(s) not realisable", where, lifted.method,
                        lifted.n_clipped, lifted.n_non_realisable)
    if window_matlab is not None:
        if window is not None:
            raise SceneError(f"{where}: give window or window_matlab, not both", field="window")
        try:
            r_first, r_last, c_first, c_last = (int(k) for k in np.asarray(window_matlab).ravel())
        except (TypeError, ValueError):
            raise SceneError(f"{where}: window_matlab must be 4 integers (row_first, row_last, "
                             f"col_first, col_last), got {window_matlab!r}",
                             field="window") from None
        window = (r_first - 1, r_last, c_first - 1, c_last)
    # Files give r_g as a 0-d or 1-element array; Scene wants a plain number (and says so).
    r_g_value = r_g
    if isinstance(r_g, np.ndarray) and r_g.size == 1 and r_g.dtype.kind in "fiu":
        r_g_value = float(r_g.ravel()[0])
    return Scene(
        x=x_vector, y=y_vector, u=fields["u"], v=velocity_v, r_g=r_g_value, A_inlet=A_inlet,
        name=name, geometry=geometry, measurement=Q, window=window, grain=dict(grain or {}),
        provenance=provenance, measurement_convention=convention,
        measurement_valid=None if measured.all() else measured,
    )


def read_mapping(mapping: dict[str, str] | str | os.PathLike | None) -> dict[str, str]:
    """A variable mapping (orientflow name -> file variable name) from a dict or a YAML file."""
    if mapping is None:
        return {}
    if isinstance(mapping, dict):
        table = mapping
    else:
        import yaml

        path = Path(mapping)
        # A FIFO or a device would block its reader (or never end): regular files only.
        require_file(path, f"mapping file {str(path)!r}", SceneError)
        try:
            table = yaml.safe_load(path.read_text())
        except (OSError, UnicodeDecodeError, yaml.YAMLError) as error:
            raise SceneError(f"mapping file {str(path)!r} cannot be read as YAML text "
                             f"({reason(error)})") from None
        if not isinstance(table, dict):
            raise SceneError(f"mapping file {str(path)!r} must hold a mapping of orientflow "
                             "names to variable names, e.g. 'Q11: q_xx'")
    unknown = set(table) - set(VARIABLES) - set(OPTIONAL_VARIABLES)
    if unknown:
        raise SceneError(f"mapping names unknown orientflow variables {sorted(unknown)}; known: "
                         f"{', '.join(VARIABLES + OPTIONAL_VARIABLES)}")
    return {str(k): str(v) for k, v in table.items()}


def _from_variables(variables: dict[str, Any], source: str, mapping: Any,
                    window_is_matlab: bool, options: dict[str, Any]) -> Scene:
    where = f"scene file {source!r}"
    names = {key: key for key in VARIABLES + OPTIONAL_VARIABLES} | read_mapping(mapping)
    found: dict[str, Any] = {}
    for key in VARIABLES + OPTIONAL_VARIABLES:
        if names[key] in variables:
            found[key] = variables[names[key]]
        elif key in VARIABLES:
            raise SceneError(f"{where}: variable {names[key]!r} ({key}) is missing; the file "
                             f"holds {sorted(variables)}; map names with mapping={{'{key}': "
                             "'<variable name>'}", field=key)
    for key in ("convention", "name"):
        if key in found:
            text = np.asarray(found[key]).squeeze()
            if text.dtype.kind not in "US" or text.ndim != 0:
                raise SceneError(f"{where}: variable {names[key]!r} ({key}) must be text, got "
                                 f"{text.dtype} of shape {text.shape}", field=key)
            found[key] = str(text)
    if "name" in found:
        # A name reaches logs, tables and terminals: no escape codes, no newlines.
        found["name"] = printable_name(found["name"])
    if "window" in found and "window" not in options and "window_matlab" not in options:
        window = _real_array(found.pop("window"), names["window"], where).ravel()
        if window.size != 4 or not np.isfinite(window).all() or np.any(window != np.round(window)):
            raise SceneError(f"{where}: variable {names['window']!r} (window) must hold 4 "
                             f"integers, got {window.tolist()[:8]}", field="window")
        options["window_matlab" if window_is_matlab else "window"] = tuple(
            int(k) for k in window)
    found.pop("window", None)
    arguments = found | options
    for key in ("r_g", "convention"):
        if key not in arguments:
            raise SceneError(f"{where}: {key} is neither a variable of the file nor given as "
                             f"an option ({key}=... in Python, --{key.replace('_', '-')} on "
                             "the command line)", field=key)
    arguments.setdefault("name", printable_name(Path(source).stem))
    provenance = dict(arguments.pop("provenance", {}) or {})
    provenance.setdefault("imported_from", source)
    accepted = inspect.signature(from_arrays).parameters
    unknown = sorted(set(arguments) - set(accepted) - {"where"})
    if unknown or "where" in arguments:
        raise SceneError(f"{where}: unknown import option(s) {unknown or ['where']}; the "
                         f"options are {', '.join(k for k in accepted if k != 'where')}")
    try:
        return from_arrays(**arguments, provenance=provenance, where=where)
    except SceneError as error:
        if error.args[0].startswith(where):
            raise
        variable = {"measurement": f"{names['Q11']}/{names['Q12']}"}.get(
            error.field, names.get(error.field, error.field or "scene"))
        raise SceneError(f"{where}: variable {variable!r} {error.detail}", field=error.field,
                         detail=error.detail) from None
    except OrientflowError as error:  # an option's value refused further down (a lift, ...)
        raise SceneError(f"{where}: {error}") from None


def from_mat(path: str | os.PathLike, mapping: dict[str, str] | str | None = None,
             **options: Any) -> Scene:
    """A scene from a MATLAB ``.mat`` file (read with ``scipy.io.loadmat``; v7.3 files are HDF5:
    re-save them with ``-v7`` or convert).

    A ``window`` variable in the file is MATLAB's 1-based inclusive
    ``[row_first row_last col_first col_last]``.  Options are those of :func:`from_arrays`
    (``convention`` and ``r_g`` are required unless the file holds them).
    """
    from scipy.io import loadmat, whosmat
    from scipy.io.matlab import MatReadError

    mapping = read_mapping(mapping)
    where = f"scene file {os.fspath(path)!r}"
    require_file(path, where, SceneError)
    try:
        headers = whosmat(path)
    except (*READER_ERRORS, MatReadError) as error:
        raise SceneError(f"{where} cannot be read as a MATLAB file ({reason(error)})") from None
    for name, shape, _ in headers:
        _check_variable_size(name, shape, where)
    # scipy reads MATLAB's logical arrays as uint8: keep them booleans, which are refused
    # where numbers are meant (v stored as true/false is not 1 mm/s).
    logical = {name for name, _, kind in headers if kind == "logical"}
    try:
        variables = loadmat(path, squeeze_me=True)
    except (*READER_ERRORS, MatReadError) as error:
        raise SceneError(f"{where} cannot be read as a MATLAB file ({reason(error)})") from None
    variables = {k: np.asarray(v, dtype=bool) if k in logical else v
                 for k, v in variables.items() if not k.startswith("__")}
    return _from_variables(variables, os.fspath(path), mapping, True, dict(options))


def from_npz(path: str | os.PathLike, mapping: dict[str, str] | str | None = None,
             **options: Any) -> Scene:
    """A scene from a NumPy ``.npz`` file; a ``window`` array is 0-based half-open.

    Options are those of :func:`from_arrays` (``convention`` and ``r_g`` are required unless
    the file holds them).
    """
    mapping = read_mapping(mapping)
    where = f"scene file {os.fspath(path)!r}"
    require_file(path, where, SceneError)
    variables = {}
    key = ""
    try:
        with np.load(path, allow_pickle=False) as archive:
            if not isinstance(archive, np.lib.npyio.NpzFile):
                raise SceneError(f"{where} is a single NumPy array, not an .npz archive of "
                                 "named variables")
            zipped = archive.zip
            if zipped is None:
                raise SceneError(f"{where} is not an open .npz archive")
            total = sum(int(info.file_size) for info in zipped.infolist())
            if total > MAX_ARCHIVE_BYTES:
                raise SceneError(f"{where}: the archive's variables add up to {total} bytes "
                                 f"uncompressed, more than the {MAX_ARCHIVE_BYTES} read")
            members = set(zipped.namelist())
            for key in archive.files:
                member = f"{key}.npy" if f"{key}.npy" in members else key
                _check_variable_size(key, _npy_shape(zipped, member), where)
            for key in archive.files:
                variables[key] = archive[key]
    except SceneError:
        raise
    except READER_ERRORS as error:
        what = f"variable {key!r} cannot be read" if key else "cannot be read as a NumPy .npz file"
        raise SceneError(f"{where}{':' if key else ''} {what} ({reason(error)})") from None
    return _from_variables(variables, os.fspath(path), mapping, False, dict(options))
