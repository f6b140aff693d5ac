"""Runs into rows: every run directory under some paths (:func:`find_runs`), one row per
scene of each (:func:`rows_of_run`), and the swept keys as columns
(:func:`add_swept_columns`); :func:`load_runs` is the entry point for Python.

Each scene of each run is one row: scene, law, scheme, optimizer, one column per key that a
run overrode on the command line (``law.lam_a``, ``scheme.x_order``, ...: what differs
between the runs of a sweep), Err, E_A, solve time, fitted parameters and status.  A run
directory is any directory holding ``result.h5`` or a Hydra ``.hydra/`` folder; one with
``.hydra/`` but no ``result.h5`` is listed as ``incomplete`` (still running, or killed), one
whose result cannot be read as ``unreadable``, and a failed run as ``failed`` with its error
(also one that could not write its ``result.h5`` and left ``failure.json`` instead); a
result still at its post-fit checkpoint is ``incomplete`` unless such a record says it failed.
Nothing under the paths makes it crash.

Per-scene numbers come from :data:`SCENE_VALUES`, so a new column is one entry there, one in
:data:`orientflow.runs.columns.COLUMNS` (and ``NUMERIC``) and one in ``HEADERS``.  Besides
the columns a row carries ``synthetic``, ``run_path`` (absolute), ``overrides`` (the run's
command-line overrides), ``config`` (its resolved job config as a dict), ``choices``
(config-group options), ``fitted`` (the parameters a fit moved, with their fitted values)
and ``swept`` (the swept keys of its table).  A swept key's value is the one that acted: a
fitted parameter's fitted value, and no value (NaN or "") where a key did not act
(``optimizer.budget`` of a run without a fit, ``law.lam_a`` of a Nadler run).
"""

from __future__ import annotations

import math
import os
import stat
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import yaml

from orientflow.artifacts.files import CLAIM_NAME, FAILURE_NAME, read_failure_record
from orientflow.artifacts.read import read_summary_isolated
from orientflow.artifacts.record import RESULT_NAME, STATUS_CHECKPOINT
from orientflow.errors import ArtifactError
from orientflow.naming import parse_overrides
from orientflow.runs.columns import CHOICE_COLUMNS, STATUSES, cell_text, columns_of
from orientflow.scenes.scene import escaped


def _score(name: str, factor: float = 1.0) -> Callable[[dict[str, Any]], float]:
    def value(scene: dict[str, Any]) -> float:
        return factor * float((scene.get("scores") or {}).get(name, math.nan))
    return value


# Per-scene numbers of a row: column -> function of the scene's entry in read_summary().
SCENE_VALUES: dict[str, Callable[[dict[str, Any]], Any]] = {
    "err": _score("err"),
    "e_a_percent": _score("e_a", 100.0),
    "solve_s": lambda scene: float((scene.get("timings") or {}).get("solve_s", math.nan)),
    # Realisability next to the scores: nodes a step returned non-realisable, and all
    # flowing nodes the failure policy masked (the scores leave both out).
    "non_realisable": lambda scene: float(
        (scene.get("diagnostics") or {}).get("non_realisable_nodes", math.nan)),
    "masked": lambda scene: float(
        (scene.get("diagnostics") or {}).get("n_invalid", math.nan)
        - (scene.get("diagnostics") or {}).get("n_stagnant", math.nan)),
    # The out-of-plane fraction f of a lifted inlet as the scene was solved (a fit's
    # estimate when the fit fitted it); NaN for a given 3D inlet.
    "inlet_f": lambda scene: float(((scene.get("provenance") or {}).get("inlet_lift")
                                    or {}).get("fraction", math.nan)),
}


def find_runs(paths: Iterable[str | Path]) -> list[Path]:
    """Run directories under ``paths`` (each a run, a multirun sweep, or any parent), sorted.

    Raises:
        FileNotFoundError: a path does not exist.
    """
    runs: set[Path] = set()
    claimed: set[Path] = set()  # only a claim: a run stopped early, or a sweep's directory
    for path in map(Path, paths):
        if not path.exists():
            raise FileNotFoundError(f"path {str(path)!r} does not exist")
        if path.is_file():
            runs.add(path.parent)
            continue
        # A directory that cannot be listed is kept (as an unreadable row), never dropped.
        for directory, subdirectories, files in os.walk(
                path, onerror=lambda error: runs.add(Path(error.filename))):
            # A run is also a directory it left a failure record in (no Hydra files:
            # hydra.output_subdir=null), and one whose result.h5 is not a file: each is a
            # row (failed, unreadable), never left out.
            if {RESULT_NAME, FAILURE_NAME} & {*files, *subdirectories} \
                    or ".hydra" in subdirectories:
                runs.add(Path(directory))
            elif CLAIM_NAME in files and "multirun.yaml" not in files:
                claimed.add(Path(directory))
            subdirectories[:] = [d for d in subdirectories if not d.startswith(".")]
    # A claimed directory holding runs is a sweep's; one without is a run that stopped
    # before Hydra wrote its files (an incomplete row).
    runs |= {d for d in claimed if not any(d in run.parents for run in runs)}
    return sorted(runs)


def _read_yaml(path: Path) -> Any:
    try:
        if not stat.S_ISREG(os.lstat(path).st_mode):
            # A link (another run's file would describe this run) is not followed; a FIFO
            # or a device would block the reader or never end.
            return None
        with open(path, encoding="utf-8") as handle:
            return yaml.safe_load(handle)
    except (OSError, UnicodeDecodeError, yaml.YAMLError, RecursionError):
        return None  # a damaged side file costs its own columns, never the table


def _hydra_choices(run: Path) -> dict[str, str]:
    """Config-group choices of a run from its ``.hydra/hydra.yaml`` (for incomplete runs)."""
    hydra_cfg = _read_yaml(run / ".hydra" / "hydra.yaml")
    try:
        choices = hydra_cfg.get("hydra", {}).get("runtime", {}).get("choices", {}) or {}
    except AttributeError:
        return {}
    return {k: str(v) for k, v in choices.items() if k in CHOICE_COLUMNS}


def _overrides(run: Path) -> list[str]:
    """The run's command-line overrides from Hydra's ``.hydra/overrides.yaml`` ([] if none)."""
    overrides = _read_yaml(run / ".hydra" / "overrides.yaml")
    return [str(o) for o in overrides] if isinstance(overrides, list) else []


def _config(text: Any) -> dict[str, Any]:
    if not isinstance(text, str):
        return {}
    try:
        config = yaml.safe_load(text)
    except yaml.YAMLError:
        return {}
    return config if isinstance(config, dict) else {}


def _format_parameters(parameters: dict[str, float] | None) -> str:
    if not parameters:
        return ""
    return " ".join(f"{name}={value:.5g}" for name, value in parameters.items())


def _run_label(run: Path) -> str:
    """The run's path relative to the working directory, or absolute if outside it."""
    relative = os.path.relpath(run)
    return str(run.resolve()) if relative.startswith("..") else relative


def _blank_row(run: Path) -> dict[str, Any]:
    row: dict[str, Any] = {"run": _run_label(run), "scene": "", "geometry": "", "law": "",
                           "scheme": "", "closure": "",
                           "optimizer": "", "parameters": "", "status": "", "error": "",
                           "synthetic": False, "run_path": str(run.resolve()),
                           "overrides": _overrides(run), "config": {}, "choices": {},
                           "fitted": {}, "swept": ()}
    row.update({column: math.nan for column in SCENE_VALUES})
    row["inlet_f_se"] = math.nan
    return row


def rows_of_run(run: Path) -> list[dict[str, Any]]:
    """The rows of one run directory: one per scene, or one for a run that failed before
    its scenes were loaded, is incomplete or cannot be read.  Text read from the run's files
    or its directory's name is made safe for a terminal (escape codes as backslash escapes);
    ``run_path`` stays the directory's path."""
    return [{key: _printable(value) if key != "run_path" else value
             for key, value in row.items()} for row in _rows_of_run(run)]


def _printable(value: Any) -> Any:
    if isinstance(value, str):
        return escaped(value)
    if isinstance(value, list):
        return [_printable(item) for item in value]
    return value


def _rows_of_run(run: Path) -> list[dict[str, Any]]:
    base = _blank_row(run)
    try:
        os.listdir(run)
    except OSError as cause:  # e.g. no permission: one row says so, the table goes on
        return [{**base, "status": "unreadable", "error": f"run directory {str(run)!r} "
                 f"cannot be read ({cause.strerror or cause}); runs inside it are not listed"}]
    result = run / RESULT_NAME
    # A run that could not write its result.h5 (disk full, read-only) left a failure record.
    failure = read_failure_record(run)
    if not os.path.lexists(result):  # a link (even to nothing) is read, and refused, below
        choices = _hydra_choices(run)
        config = _read_yaml(run / ".hydra" / "config.yaml")
        status, error = "incomplete", "no result.h5 (still running, or stopped before the end)"
        if failure is not None:
            status, error = "failed", str(failure.get("error") or failure.get("write_error"))
        return [{**base, **choices, "config": config if isinstance(config, dict) else {},
                 "status": status, "error": error}]
    try:
        rows = _rows_of_summary(base, read_summary_isolated(result))
        for row in rows:
            if row["status"] != STATUS_CHECKPOINT:
                continue
            # Written after the fit; the run then failed to write more, or has not ended.
            row["status"], row["error"] = (
                ("failed", str(failure.get("error"))) if failure is not None else
                ("incomplete", "stopped after its fit (the fit is in result.h5; still "
                 "running, or killed)"))
        return rows
    except (ArtifactError, OSError, KeyError, ValueError, TypeError, AttributeError) as error:
        # One damaged or hand-edited file (e.g. a non-numeric score) costs its own row only.
        reason = str(error) if isinstance(error, ArtifactError) else (
            f"result file {str(result)!r} holds a malformed value ({type(error).__name__}: "
            f"{str(error).splitlines()[0] if str(error) else ''})")
        return [{**base, "status": "unreadable", "error": reason}]


def _rows_of_summary(base: dict[str, Any], summary: dict[str, Any]) -> list[dict[str, Any]]:
    attrs = summary["attrs"]
    if attrs.get("status") not in (*STATUSES, STATUS_CHECKPOINT):
        raise ValueError(f"status {attrs.get('status')!r} is not one of {STATUSES}")
    base.update(law=attrs.get("choice_law", ""), scheme=attrs.get("choice_scheme", ""),
                optimizer=attrs.get("choice_optimizer", ""),
                status=attrs.get("status", "unreadable"), error=attrs.get("error", ""),
                config=_config(attrs.get("config_yaml")),
                choices={k[len("choice_"):]: v for k, v in attrs.items()
                         if k.startswith("choice_")})
    # A run from before closures were a choice used the quadratic one.
    base["closure"] = str(attrs.get("choice_closure")
                          or _lookup(base["config"], "solve.closure") or "quadratic")
    if summary["fit"] is not None:
        best = summary["fit"]["best_parameters"]
        base["parameters"] = _format_parameters(best)
        free = summary["fit"].get("free_parameters") or list(best)
        base["fitted"] = {name: best[name] for name in free if name in best}
    if not summary["scenes"]:
        names = attrs.get("scene_names") or [attrs.get("scene_label", "")]
        return [{**base, "scene": ", ".join(map(str, names)) or attrs.get("scene_label", "")}]
    rows = []
    for scene in summary["scenes"]:
        row = {**base, "scene": scene.get("name", ""),
               # Results written before scenes had a geometry are planar.
               "geometry": str(scene.get("geometry", "planar")),
               "synthetic": bool(scene.get("synthetic", False)),
               # The closure the scene was marched with (its diagnostics), else the run's.
               "closure": str((scene.get("diagnostics") or {}).get("closure",
                                                                    base["closure"]))}
        row.update({column: value(scene) for column, value in SCENE_VALUES.items()})
        # The standard error of a fitted inlet fraction (the fit's local uncertainty).
        row["inlet_f_se"] = float(((summary["fit"] or {}).get(
            "inlet_fraction_standard_errors") or {}).get(row["scene"], math.nan))
        if row["status"] == "completed" and not scene.get("scores"):
            row["error"] = "no measurement: solved, not scored"
        rows.append(row)
    return rows


def _lookup(config: dict[str, Any], key: str) -> Any:
    node: Any = config
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node



# Keys that act only in a fit: a run without an optimizer has no value of them.
FIT_KEYS = ("optimizer.", "fit.", "checks.")


def _fitted(row: dict[str, Any], key: str) -> float | None:
    """The fitted value of ``key`` (``law.<parameter>``) when the run fitted that parameter."""
    name = key[len("law."):] if key.startswith("law.") else ""
    fitted = row.get("fitted") or {}
    return float(fitted[name]) if name and name in fitted else None


def _setting(row: dict[str, Any], key: str) -> Any:
    """The value ``key`` had in one run, or None where it did not act.

    A parameter the run fitted gives its fitted value (the start value is not what the
    run's scores are of); ``optimizer.*`` and ``fit.*`` give None in a run that did not fit;
    a dotted key absent from a run's resolved config (``law.lam_a`` of a Nadler run) gives
    None.  Runs whose config cannot be read fall back to the config-group choice, then to
    the override as written."""
    if key.startswith(FIT_KEYS) and row["optimizer"] in ("", "none") and row["config"]:
        return None
    fitted = _fitted(row, key)
    if fitted is not None:
        return fitted
    if "." in key and row["config"]:
        return _lookup(row["config"], key)
    value = row["choices"].get(key) if "." not in key else None
    if value is None:
        for item in parse_overrides(row["overrides"]):
            if item.key == key:
                value = item.value
    return value


def swept_keys(rows: Sequence[dict[str, Any]]) -> list[str]:
    """Keys overridden on the command line by any of the runs (Hydra's own and those with a
    column of their own excepted), in first-seen order."""
    keys: dict[str, None] = {}
    for row in rows:
        for item in parse_overrides(row["overrides"]):
            if item.key not in CHOICE_COLUMNS and not item.key.startswith("scene."):
                keys.setdefault(item.key)
    return list(keys)


def _as_number(value: Any) -> float | None:
    if isinstance(value, bool):
        return None
    if isinstance(value, (int, float)):
        return float(value)
    try:
        return float(str(value))
    except ValueError:
        return None


def add_swept_columns(rows: list[dict[str, Any]]) -> list[str]:
    """Put the value of each swept key that differs between the rows into every row
    (numbers as float, NaN where a run has no value, when every value is a number; text
    otherwise) and return those keys.  Values are those that acted (:func:`_setting`).  A
    key every run set alike, or that acted alike wherever it acted, is no column: it does
    not tell the runs apart (titles of the figures state it)."""
    keys = []
    for key in swept_keys(rows):
        values = [_setting(row, key) for row in rows]
        if len({cell_text(v) for v in values if v is not None}) < 2:
            continue
        keys.append(key)
        known = [v for v in values if v is not None]
        numbers = [_as_number(v) for v in known]
        numeric = bool(known) and all(n is not None for n in numbers)
        for row, value in zip(rows, values, strict=True):
            if numeric:
                row[key] = math.nan if value is None else _as_number(value)
            else:
                row[key] = "" if value is None else cell_text(value)
    for row in rows:
        row["swept"] = tuple(keys)
    return keys



def collect(paths: Sequence[str | Path]) -> list[dict[str, Any]]:
    """Rows of every run under ``paths``, each run once, with the swept-key columns."""
    rows = [row for run in find_runs(paths) for row in rows_of_run(run)]
    add_swept_columns(rows)
    return rows


def load_runs(paths: str | Path | Sequence[str | Path], *, as_frame: bool = False) -> Any:
    """The runs under ``paths`` for analysis in Python: one record per scene and run.

    Args:
        paths: a run directory, a sweep directory, any parent (e.g. ``outputs``) or a list.
        as_frame: return a ``pandas.DataFrame`` (needs the ``pandas`` extra:
            ``pip install orientflow[pandas]``) with one column per table column (swept keys
            included; ``err``, ``e_a_percent`` (%), ``solve_s`` (s) as floats) plus
            ``synthetic`` and ``run_path``.

    Returns:
        A list of dicts (the rows of ``orientflow-compare``, see the module docstring), or
        the DataFrame.

    Raises:
        FileNotFoundError: a path does not exist.
        ImportError: ``as_frame=True`` without pandas installed.
    """
    if isinstance(paths, (str, Path)):
        paths = [paths]
    rows = collect(paths)
    if not as_frame:
        return rows
    try:
        import pandas
    except ImportError as error:
        raise ImportError("load_runs(..., as_frame=True) needs pandas: pip install "
                          "'orientflow[pandas]' (or pandas)") from error
    columns = [*columns_of(rows), "synthetic", "run_path"]
    return pandas.DataFrame([{c: row.get(c) for c in columns} for row in rows],
                            columns=columns)

