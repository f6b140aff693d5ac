"""Run artifacts: the ``result.h5`` of one run, written atomically, and read back cheaply.

The schema is documented in ``docs/artifacts.md``.  Everything a table needs (status, error,
config, versions, provenance, scores, timings, diagnostics, fitted parameters) is stored as
HDF5 attributes, so :func:`read_summary` never loads a dataset.  Fields and maps are datasets
written only at the output level asked for (``scalars`` < ``maps`` < ``fields``).
"""

from __future__ import annotations

import dataclasses
import errno as errno_module
import json
import os
import platform
import re
import subprocess
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from orientflow.errors import ArtifactError
from orientflow.experiment.config import OUTPUT_LEVELS

if TYPE_CHECKING:
    from orientflow.experiment.run import SceneRecord
    from orientflow.fitting.results import FitResult
    from orientflow.laws.base import Law
from orientflow.projections import ordering_2d, principal_angle, project_2d
from orientflow.scenes.io import hdf5_image, write_atomically

SCHEMA = "orientflow.result"
SCHEMA_VERSION = 1
RESULT_NAME = "result.h5"
STATUS_COMPLETED, STATUS_FAILED = "completed", "failed"
# Stopped by the user (Ctrl-C): what was done so far (e.g. a fit's history) is kept.
STATUS_INTERRUPTED = "interrupted"
# Written right after a fit, before what runs after it (uncertainty, checks, solves,
# figures): the fit is safe; a final write replaces it with one of the statuses above.  A
# run that still says "checkpoint" is running or was killed after its fit.
STATUS_CHECKPOINT = "checkpoint"
STATUSES = (STATUS_COMPLETED, STATUS_FAILED, STATUS_INTERRUPTED, STATUS_CHECKPOINT)
# Longest file-name stem made from a name (most file systems allow 255 bytes per name).
MAX_STEM = 80


def safe_stem(name: str) -> str:
    """A file-name stem made from ``name`` (e.g. a scene's name, which comes from a file):
    letters, digits and ``._+-`` kept, anything else (``/``, ``..`` as a component, control
    characters, spaces) replaced by ``_``, no leading dot, at most ``MAX_STEM`` characters.

    A name therefore never selects a directory: ``"/abs/dir/evil"`` gives ``"_abs_dir_evil"``
    and ``"../../x"`` gives ``"_.._x"``.
    """
    stem = "".join(c if (c.isascii() and (c.isalnum() or c in "._+-")) else "_"
                   for c in str(name))[:MAX_STEM]
    stem = stem.lstrip(".")
    return stem or "unnamed"


@dataclass
class RunRecord:
    """Everything a run writes into ``result.h5``.

    Attributes:
        status: ``"completed"``, ``"failed"`` or ``"interrupted"`` (Ctrl-C; a fit's history
            so far is kept in ``fit``).
        error: the failure's one-sentence message ("" when completed).
        error_type: the exception's class name ("" when completed).
        config_yaml: the resolved Hydra config of the run, YAML.
        metadata: run-level strings and numbers (scene/law/scheme/optimizer choices,
            overrides, workflow, ...), stored as root attributes.
        scenes: one :class:`SceneRecord` per scene, in run order.
        law: the law that was solved with (the fitted one after a fit), or None.
        fit: the :class:`~orientflow.fitting.results.FitResult`, or None without fitting.
        timings: run-level seconds (``load_s``, ``fit_s``, ``solve_s``, ``total_s``, ...).
        output_level: one of ``OUTPUT_LEVELS``.
        plots: file names of the figures written next to the result.
        warnings: things a reader should know (e.g. masked nodes, failed plots).
    """

    status: str
    error: str = ""
    error_type: str = ""
    config_yaml: str = ""
    metadata: dict[str, Any] = field(default_factory=dict)
    scenes: list[SceneRecord] = field(default_factory=list)
    law: Law | None = None
    fit: FitResult | None = None
    timings: dict[str, float] = field(default_factory=dict)
    output_level: str = "scalars"
    plots: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


def git_commit(root: str | Path | None = None) -> tuple[str, bool | None]:
    """``(commit, dirty)`` of the git work tree whose top level is ``root`` (default: the
    checkout this package was imported from).

    Returns ``("unknown", None)`` without git, or when ``root`` is not the top of a work tree:
    an installed package in a venv inside some other repository must not report that
    repository's commit.
    """
    where = Path(root) if root is not None else Path(__file__).resolve().parent.parent
    try:
        top = subprocess.run(["git", "-C", str(where), "rev-parse", "--show-toplevel"],
                             check=True, capture_output=True, text=True, timeout=5).stdout
        if Path(top.strip()).resolve() != where.resolve():
            return "unknown", None
        commit = subprocess.run(["git", "-C", str(where), "rev-parse", "HEAD"], check=True,
                                capture_output=True, text=True, timeout=5).stdout.strip()
        status = subprocess.run(["git", "-C", str(where), "status", "--porcelain",
                                 "--untracked-files=no"], check=True, capture_output=True,
                                text=True, timeout=10).stdout
    except (OSError, subprocess.SubprocessError):
        return "unknown", None
    return commit, bool(status.strip())


def environment() -> dict[str, str | bool]:
    """Versions and host of this process: orientflow, git commit, python, numpy, host."""
    import orientflow

    commit, dirty = git_commit()
    out: dict[str, str | bool] = {
        "orientflow_version": orientflow.__version__, "git_commit": commit,
        "python_version": platform.python_version(), "numpy_version": np.__version__,
        "hostname": platform.node(), "platform": platform.platform(),
    }
    if dirty is not None:
        out["git_dirty"] = dirty
    return out


# Attributes hold 64-bit integers; a larger one (a provenance's 10**30) is stored as text.
_INT64 = (-2**63, 2**63 - 1)
# Longest numeric array stored as an attribute (32 kB of int64; HDF5 refuses an attribute
# message over 64 kB); longer ones are stored as JSON text.
MAX_ARRAY_ATTRIBUTE = 4096
# Deepest nesting of lists and dicts written as JSON; deeper values are stored as their repr.
MAX_JSON_DEPTH = 64


def hdf5_text(text: str) -> str:
    """``text`` as HDF5 can store it: a NUL (HDF5 strings end at one) becomes ``\\x00`` and a
    character UTF-8 cannot encode (a lone surrogate, from a file name in a foreign encoding)
    its ``\\udcxx`` escape.  Valid text is unchanged."""
    text = text.replace("\x00", "\\x00")
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        text = text.encode("utf-8", "backslashreplace").decode("utf-8")
    return text


def _jsonable(value: Any, depth: int = 0) -> Any:
    """``value`` as plain JSON types (dict with string keys, list, str, int, float, bool,
    None), so that ``json.dumps`` cannot fail and ``json.loads`` gives it back."""
    if depth > MAX_JSON_DEPTH:
        return repr(value)[:200]
    if value is None or isinstance(value, (bool, str, int, float)):
        return value
    if isinstance(value, np.generic):
        return _jsonable(value.item(), depth + 1)
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist(), depth + 1)
    if isinstance(value, Mapping):
        return {k if isinstance(k, str) else str(_jsonable(k, depth + 1)):
                _jsonable(v, depth + 1) for k, v in value.items()}
    if isinstance(value, (list, tuple, set, frozenset)):
        items = sorted(value, key=repr) if isinstance(value, (set, frozenset)) else value
        return [_jsonable(v, depth + 1) for v in items]
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return _jsonable(dataclasses.asdict(value), depth + 1)
    return str(value)


def to_json(value: Any) -> str:
    """``value`` as a JSON string that HDF5 can hold and ``json.loads`` reads back: ASCII
    only (NULs and surrogates are ``\\u`` escapes), non-JSON objects as their ``str``."""
    return json.dumps(_jsonable(value))


def _attr_value(value: Any) -> Any:
    """A value HDF5 can hold as an attribute: numbers, strings, bools; anything else as JSON.

    Never fails: text is made HDF5-safe (:func:`hdf5_text`), integers beyond 64 bits become
    their decimal text, and lists, dicts, None and other objects become JSON
    (:func:`to_json`)."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        number = int(value)
        return number if _INT64[0] <= number <= _INT64[1] else str(number)
    if isinstance(value, (float, np.floating)):
        return float(value)
    if isinstance(value, str):
        return hdf5_text(value)
    if value is None:
        return "null"
    return to_json(value)


def _attr_name(key: Any, taken: Mapping[str, Any]) -> str:
    """An attribute name for ``key``: HDF5-safe text, ``"(empty)"`` for an empty key, and a
    ``#n`` suffix where sanitising made two keys equal."""
    name = hdf5_text(str(key)) or "(empty)"
    base, count = name, 1
    while name in taken:
        count += 1
        name = f"{base}#{count}"
    return name


def _set_attrs(node: Any, values: Mapping[str, Any]) -> None:
    written: dict[str, Any] = {}
    for key, value in values.items():
        name = _attr_name(key, written)
        written[name] = value
        node.attrs[name] = _attr_value(value)


def _dataset(group: Any, name: str, data: np.ndarray, unit: str = "",
             description: str = "") -> None:
    data = np.asarray(data)
    options = {"compression": "gzip", "compression_opts": 4} if data.size > 256 else {}
    dataset = group.create_dataset(name, data=data, **options)
    # Every dataset says its unit (docs/artifacts.md); masks are "bool", pure numbers "1".
    dataset.attrs["unit"] = unit or ("bool" if data.dtype == bool else "1")
    if description:
        dataset.attrs["description"] = description


def _law_attrs(law: Law) -> dict[str, Any]:
    lower, upper = law.bounds()
    return {"class": f"{type(law).__module__}.{type(law).__qualname__}", "repr": repr(law),
            "depends_on_A": bool(law.depends_on_A), "inputs": sorted(law.declared_inputs),
            "parameter_names": list(law.parameters),
            "lower_bounds": lower.tolist(), "upper_bounds": upper.tolist()}


def _write_scene(group: Any, record: SceneRecord, level: str) -> None:
    scene = record.scene
    _set_attrs(group, {
        "name": scene.name, "geometry": scene.geometry, "r_g": scene.r_g,
        "shape": list(scene.shape),
        "spacing_mm": [scene.dx, scene.dy],
        "window": list(scene.window) if scene.window is not None else "null",
        "has_measurement": scene.measurement is not None,
        "solved": record.solution is not None, "scored": record.scores is not None,
        "synthetic": bool(scene.provenance.get("synthetic", False)),
    })
    provenance = group.create_group("provenance")
    _set_attrs(provenance, scene.provenance)
    provenance.attrs["json"] = to_json(scene.provenance)
    if scene.grain:
        _set_attrs(group.create_group("grain"), scene.grain)
    _set_attrs(group.create_group("timings"), record.timings)
    if record.solution is None:
        return
    solution = record.solution
    diagnostics = group.create_group("diagnostics")
    _set_attrs(diagnostics, solution.diagnostics.scalars())
    _set_attrs(diagnostics, {f"law_{k}": v for k, v in record.law_range.items()})
    failed_rows = np.asarray(solution.diagnostics.failed_rows, dtype=int)
    # A numeric attribute must fit one 64 kB object-header message; a longer list is JSON
    # text (a string lives in the heap), which read_summary gives back as the same list.
    diagnostics.attrs["failed_rows"] = (failed_rows if failed_rows.size <= MAX_ARRAY_ATTRIBUTE
                                        else to_json(failed_rows))
    if record.scores is not None:
        _set_attrs(group.create_group("scores"), record.scores.scalars())
    if level == "scalars":
        return
    maps = group.create_group("maps")
    T_model = project_2d(solution.A)
    _dataset(maps, "theta_model", principal_angle(T_model), "rad",
             "axial principal angle of the model's 2D tensor (eq. 4.1, 4.3)")
    _dataset(maps, "zeta_model", ordering_2d(T_model), "1", "2D eigenvalue gap of the model")
    _dataset(maps, "valid", solution.valid, "", "node solved and trusted")
    if record.scores is not None:
        scores = record.scores
        _dataset(maps, "theta_measured", scores.theta_measured, "rad",
                 "axial principal angle of the measurement (symmetry-axis convention)")
        _dataset(maps, "zeta_measured", scores.zeta_measured, "1",
                 "2D eigenvalue gap of the measurement")
        _dataset(maps, "err_map", scores.err_map, "1",
                 "|d_theta|/(2 pi) + |d_zeta| per scored node, NaN elsewhere")
        _dataset(maps, "e_a_map", scores.e_a_map, "1",
                 "|T_exp - T_model|_F / |T_exp|_F per scored node, NaN elsewhere")
        _dataset(maps, "scored", scores.scored, "", "node entered the scores")
    if level == "fields":
        fields = group.create_group("fields")
        _dataset(fields, "A", solution.A, "1", "orientation tensors (ny, nx, 3, 3)")
        _dataset(fields, "valid", solution.valid)
        _dataset(fields, "stagnant", solution.stagnant)
        _dataset(fields, "x", scene.x, "mm")
        _dataset(fields, "y", scene.y, "mm")
        _dataset(fields, "u", scene.u, "mm/s")
        _dataset(fields, "v", scene.v, "mm/s")
        if scene.measurement is not None:
            _dataset(fields, "measurement", scene.measurement, "1",
                     "measured traceless 2D tensors Q as stored in the scene")


def _write_fit(group: Any, fit: FitResult) -> None:
    """Every scalar field of a ``FitResult`` as an attribute (lists and dicts as JSON), the
    best law's parameters in ``best_parameters`` and the history as datasets."""
    scalars: dict[str, Any] = {f.name: getattr(fit, f.name) for f in dataclasses.fields(fit)}
    scalars.update(best_value=fit.best_value, n_evaluations=fit.n_evaluations,
                   n_failures=fit.n_failures, wall_time_s=fit.wall_time_s,
                   parameter_names=list(fit.parameter_names),
                   optimizer_name=getattr(fit, "optimizer_name", ""))
    _set_attrs(group, {k: v for k, v in scalars.items()
                       if k not in ("best_law", "history", "uncertainty", "profiles",
                                    "bootstrap")})
    group.attrs["best_law"] = repr(fit.best_law)
    _set_attrs(group.create_group("best_parameters"), fit.best_law.values)
    history = group.create_group("history")
    for name, values in fit.history.items():
        _dataset(history, name, np.asarray(values))
    _write_fit_checks(group, fit)


def _write_fit_checks(group: Any, fit_result: FitResult) -> None:
    """``/fit/uncertainty`` (local), ``/fit/profiles/<parameter>``, ``/fit/bootstrap``."""
    u = fit_result.uncertainty
    if u is not None:
        node = group.create_group("uncertainty")
        _set_attrs(node, u.scalars())
        for name, values in u.arrays().items():
            _dataset(node, name, np.asarray(values, dtype=float))
    if fit_result.profiles:
        node = group.create_group("profiles")
        for prof in fit_result.profiles:
            sub = node.create_group(prof.parameter)
            _set_attrs(sub, {"best_value": prof.best_value, "threshold": prof.threshold,
                             "interval": list(prof.interval), "level": prof.level,
                             "n_evaluations": prof.n_evaluations,
                             "wall_time_s": prof.wall_time_s})
            for name in ("values", "objective", "others"):
                _dataset(sub, name, getattr(prof, name))
    boot = fit_result.bootstrap
    if boot is not None:
        node = group.create_group("bootstrap")
        _set_attrs(node, {"parameter_names": boot.parameter_names, "sigma": boot.sigma,
                          "seed": boot.seed, "level": boot.level,
                          "n_replicates": int(len(boot.estimates)),
                          "n_evaluations": boot.n_evaluations,
                          "wall_time_s": boot.wall_time_s, "executor": boot.executor})
        for name, values in (("generating", boot.generating), ("estimates", boot.estimates),
                             ("objective", boot.objective),
                             ("standard_errors", boot.standard_errors), ("mean", boot.mean),
                             ("sd", boot.sd), ("percentile_interval",
                                               boot.percentile_interval),
                             ("coverage", boot.coverage)):
            _dataset(node, name, np.asarray(values, dtype=float))


class ResultWriteError(ArtifactError):
    """A run's file could not be written (disk full, file too large, read-only file system,
    permission denied); the message names the path and the cause.

    Attributes:
        path: the file that was being written.
        errno: the operating system's error number (``errno.ENOSPC``, ...), or None.
    """

    def __init__(self, message: str, path: Path, errno_code: int | None) -> None:
        super().__init__(message)
        self.path = path
        self.errno = errno_code


def write_error(path: str | Path, error: OSError) -> ResultWriteError:
    """The :class:`ResultWriteError` of an ``OSError`` raised writing ``path``: one sentence
    naming the path and the cause (``"No space left on device (ENOSPC)"``)."""
    code = error.errno
    cause = error.strerror or str(error) or type(error).__name__
    if code is not None and code in errno_module.errorcode:
        cause = f"{cause} ({errno_module.errorcode[code]})"
    return ResultWriteError(f"cannot write {str(path)!r}: {cause}", Path(path), code)


def write_bytes_atomically(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same directory
    (``.<name>.<pid>.partial``) renamed over ``path`` when complete and synced
    (:func:`orientflow.scenes.io.write_atomically`).

    Raises:
        ResultWriteError: the write failed (ENOSPC, EFBIG, EROFS, EACCES, ...); nothing is
            left at ``path`` that was not there before.
    """
    try:
        return write_atomically(path, data)
    except OSError as error:
        raise write_error(path, error) from None


def result_image(record: RunRecord) -> bytes:
    """The bytes of the ``result.h5`` of ``record``, built in memory
    (:func:`orientflow.scenes.io.hdf5_image`: a full disk never reaches HDF5)."""
    if record.output_level not in OUTPUT_LEVELS:
        raise ValueError(f"output level must be one of {OUTPUT_LEVELS}, "
                         f"got {record.output_level!r}")
    return hdf5_image(lambda h5: _fill_result(h5, record))


def _fill_result(h5: Any, record: RunRecord) -> None:
    _set_attrs(h5, {
        "schema": SCHEMA, "schema_version": SCHEMA_VERSION, "status": record.status,
        "error": record.error, "error_type": record.error_type,
        "written_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "output_level": record.output_level, "config_yaml": record.config_yaml,
        "argv": list(sys.argv), "plots": record.plots, "warnings": record.warnings,
        "scene_names": [r.scene.name for r in record.scenes],
    })
    _set_attrs(h5, environment())
    _set_attrs(h5, record.metadata)
    _set_attrs(h5.create_group("timings"), record.timings)
    if record.law is not None:
        law = h5.create_group("law")
        _set_attrs(law, _law_attrs(record.law))
        _set_attrs(law.create_group("parameters"), record.law.values)
    scenes = h5.create_group("scenes")
    for index, scene_record in enumerate(record.scenes):
        # "/" would nest groups; the exact name is the group's "name" attribute.
        key = f"{index:02d}_{safe_stem(scene_record.scene.name)}"
        group = scenes.create_group(key)
        _write_scene(group, scene_record, record.output_level)
    if record.fit is not None:
        _write_fit(h5.create_group("fit"), record.fit)


def write_result(path: str | Path, record: RunRecord) -> Path:
    """Write ``record`` to ``path`` atomically and return the path.

    The file is built in memory (:func:`result_image`), written under a temporary name in
    the same directory and renamed over ``path`` only when complete, so a crash or a full
    disk never leaves a file that looks finished.

    Args:
        path: the result file (conventionally ``<run dir>/result.h5``).
        record: what to write; ``record.output_level`` decides whether maps and fields go in.

    Raises:
        ResultWriteError: the file could not be written (the message names path and cause).
    """
    path = Path(path)
    image = result_image(record)
    try:
        remove_partial_files(path)
    except OSError:  # a read-only directory: the write below says so
        pass
    return write_bytes_atomically(path, image)


# A run that could not write its result.h5 leaves this small JSON record instead (status,
# error, error_type, path, cause, written_utc); orientflow-compare lists the run as failed.
FAILURE_NAME = "failure.json"
# The file that claims a run directory (created by the app before anything else); a
# failure record that cannot be a file of its own is appended to it as one line.
CLAIM_NAME = ".orientflow-claim"
FAILURE_LINE = "failure "


def write_failure_record(directory: str | Path, record: Mapping[str, Any]) -> str:
    """Leave a minimal record of a failed run where it can be written: ``failure.json`` in
    ``directory``, else one ``failure {json}`` line appended to the directory's claim file
    (an existing file can often still grow when no new file can be made), else stderr.

    Returns:
        Where it went: the path written, or ``"stderr"``.
    """
    directory = Path(directory)
    entry = {"status": STATUS_FAILED,
             "written_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
             **{str(k): v for k, v in record.items()}}
    text = to_json(entry)
    try:
        return str(write_bytes_atomically(directory / FAILURE_NAME, text.encode() + b"\n"))
    except ResultWriteError:
        pass
    claim = directory / CLAIM_NAME
    try:
        if claim.is_file():
            with open(claim, "a") as handle:
                handle.write(f"{FAILURE_LINE}{text}\n")
                handle.flush()
                os.fsync(handle.fileno())
            return str(claim)
    except OSError:
        pass
    print(f"orientflow: failure record (could not be written in {str(directory)!r}): {text}",
          file=sys.stderr)
    return "stderr"


def read_failure_record(directory: str | Path) -> dict[str, Any] | None:
    """The failure record :func:`write_failure_record` left in ``directory``, or None."""
    directory = Path(directory)
    texts = []
    try:
        texts.append((directory / FAILURE_NAME).read_text())
    except (OSError, UnicodeDecodeError):
        pass
    try:
        lines = (directory / CLAIM_NAME).read_text().splitlines()
        texts += [line[len(FAILURE_LINE):] for line in reversed(lines)
                  if line.startswith(FAILURE_LINE)]
    except (OSError, UnicodeDecodeError):
        pass
    for text in texts:
        try:
            entry = json.loads(text)
        except (json.JSONDecodeError, RecursionError):
            continue
        if isinstance(entry, dict):
            return entry
    return None


def remove_partial_files(path: str | Path) -> list[Path]:
    """Delete the partial files a killed writer of ``path`` left behind
    (``.<name>.<pid>.partial``, see :func:`write_result`), except this process's own.

    A run directory belongs to one run (the app claims it), so any other writer's partial
    file is stale.  Returns the paths removed.
    """
    path = Path(path)
    own = f".{path.name}.{os.getpid()}.partial"
    removed = []
    for stale in path.parent.glob(f".{path.name}.*.partial"):
        if stale.name != own:
            stale.unlink(missing_ok=True)
            removed.append(stale)
    return removed


# Free text that may start with "[" or "{" and must not be parsed as JSON.
_TEXT_ATTRS = ("config_yaml", "error", "repr", "description")


def _read_attrs(node: Any) -> dict[str, Any]:
    out = {}
    for key, value in node.attrs.items():
        if isinstance(value, bytes):
            value = value.decode()
        elif isinstance(value, np.generic):
            value = value.item()
        elif isinstance(value, np.ndarray):
            value = value.tolist()
        if isinstance(value, str) and value[:1] in "[{" and key not in _TEXT_ATTRS:
            try:
                value = json.loads(value)
            except json.JSONDecodeError:
                pass
        elif value == "null":
            value = None
        out[key] = value
    return out


def read_summary(path: str | Path) -> dict[str, Any]:
    """Every scalar of a result file, without loading any dataset.

    Returns:
        ``{"attrs": root attributes, "timings": {...}, "law": {... "parameters": {...}},
        "fit": {... "best_parameters": {...}} or None, "scenes": [{attrs, "provenance",
        "timings", "diagnostics", "scores" (None if not scored)}, ...]}``.

    Raises:
        ArtifactError: the file is missing, not HDF5, or not an orientflow result.
    """
    import h5py

    path = Path(path)
    try:
        h5 = h5py.File(path, "r")
    except OSError as error:
        raise ArtifactError(f"result file {str(path)!r} cannot be read: {error}") from error
    node = "/"
    try:
        with h5:
            attrs = _read_attrs(h5)
            if attrs.get("schema") != SCHEMA:
                raise ArtifactError(f"{str(path)!r} is not an orientflow result (no "
                                    f"schema={SCHEMA!r} attribute)")
            node = "/timings"
            summary: dict[str, Any] = {"attrs": attrs, "timings": _read_attrs(h5["timings"])}
            summary["law"] = None
            if "law" in h5:
                node = "/law"
                summary["law"] = {**_read_attrs(h5["law"]),
                                  "parameters": _read_attrs(h5["law/parameters"])}
            summary["fit"] = None
            if "fit" in h5:
                node = "/fit"
                summary["fit"] = {**_read_attrs(h5["fit"]),
                                  "best_parameters": _read_attrs(h5["fit/best_parameters"])}
                if "fit/uncertainty" in h5:
                    node = "/fit/uncertainty"
                    summary["fit"]["uncertainty"] = _read_attrs(h5["fit/uncertainty"])
            scenes = []
            node = "/scenes"
            for key in sorted(h5["scenes"]):
                node = f"/scenes/{key}"
                group = h5["scenes"][key]
                entry = _read_attrs(group)
                for sub in ("provenance", "timings", "diagnostics", "scores", "grain"):
                    entry[sub] = _read_attrs(group[sub]) if sub in group else None
                if entry["provenance"] is not None:
                    # The "json" attribute holds the whole provenance, nested values included.
                    full = entry["provenance"].get("json", {})
                    entry["provenance"] = json.loads(full) if isinstance(full, str) else full
                entry["key"] = key
                scenes.append(entry)
            summary["scenes"] = scenes
    except ArtifactError:
        raise
    except (OSError, KeyError, ValueError, TypeError, AttributeError, RuntimeError) as error:
        # A damaged or hand-edited file: h5py and json raise these for missing nodes,
        # corrupt metadata or undecodable values.
        reason = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise ArtifactError(f"result file {str(path)!r} is damaged at {node} "
                            f"({type(error).__name__}: {reason})") from None
    return summary


# Seconds a summary may take to read before the file is declared damaged (reading only
# attributes takes milliseconds; a hostile file can make HDF5 loop for ever).
SUMMARY_TIMEOUT_S = 30.0


def read_summary_isolated(path: str | Path, timeout_s: float | None = None
                          ) -> dict[str, Any]:
    """:func:`read_summary` in a child process with a time limit (default
    ``SUMMARY_TIMEOUT_S``), for files that may be damaged (``orientflow-compare`` reads
    every result under a directory this way).

    Raises:
        ArtifactError: as :func:`read_summary`, or the reader hung or crashed.
    """
    from orientflow.isolation import run_isolated

    if Path(path).exists() and not Path(path).is_file():
        # A FIFO blocks its reader until a writer comes; a device never ends: refuse at once.
        raise ArtifactError(f"result file {str(path)!r} is not a regular file")
    return run_isolated(read_summary, path, timeout_s=timeout_s or SUMMARY_TIMEOUT_S,
                        what=f"result file {str(path)!r}", error=ArtifactError)


def read_arrays(path: str | Path, scene: str | int = 0,
                names: Sequence[str] | None = None) -> dict[str, np.ndarray]:
    """The maps and fields of one scene of a result file.

    Args:
        path: the result file.
        scene: the scene's name or its index in the run.
        names: datasets to load (e.g. ``["theta_model", "A"]``); None loads all.

    Returns:
        Dataset name -> array; maps are ``(ny, nx)``, ``A`` is ``(ny, nx, 3, 3)``.
    """
    import h5py

    with h5py.File(path, "r") as h5:
        groups = [h5["scenes"][key] for key in sorted(h5["scenes"])]
        scene_names = [str(g.attrs["name"]) for g in groups]
        if isinstance(scene, int):
            index = scene
        else:
            index = scene_names.index(scene) if scene in scene_names else -1
        if not 0 <= index < len(groups):
            raise ArtifactError(f"result {str(path)!r} has no scene {scene!r}; it has "
                                f"{scene_names}")
        group = groups[index]
        out: dict[str, np.ndarray] = {}
        for sub in ("maps", "fields"):
            if sub in group:
                for name, dataset in group[sub].items():
                    if names is None or name in names:
                        out.setdefault(name, dataset[()])
    return out


def read_fit_history(path: str | Path) -> tuple[str, dict[str, np.ndarray]]:
    """``(label, history)`` of the fit stored in a run's ``result.h5``.

    The label is ``"<optimizer> (<run>)"``, the run by its job number (``#0``) or time
    (Hydra's directory names) or its directory name.  Raises ValueError naming the file
    when it holds no fit.
    """
    import h5py

    path = Path(path)
    with h5py.File(path, "r") as h5:
        if "fit/history" not in h5:
            raise ValueError(f"result file {str(path)!r} holds no fit (run without optimizer)")
        history = {name: h5["fit/history"][name][()] for name in h5["fit/history"]}
        optimizer = h5["fit"].attrs.get("optimizer_name", "fit")
    optimizer = optimizer.decode() if isinstance(optimizer, bytes) else str(optimizer)
    name = path.parent.name
    job, time = re.match(r"(\d+)_", name), re.match(r"\d\d-\d\d-\d\d(\.\d+)?", name)
    run = f"#{job.group(1)}" if job else time.group(0) if time else name[:40]
    return f"{optimizer} ({run})", history
