"""``orientflow-compare PATH...``: one table of every run under the paths, and the runs as
records for Python (:func:`load_runs`).

Each scene of each run is one row: scene, law, scheme, optimizer, one column per key that a
run overrode on the command line (``law.lam_a``, ``scheme.x_order``, ...: what differs
between the runs of a sweep), Err, E_A, solve time, fitted parameters and status.  A run
directory is any directory holding ``result.h5`` or a Hydra ``.hydra/`` folder; one with
``.hydra/`` but no ``result.h5`` is listed as ``incomplete`` (still running, or killed), one
whose result cannot be read as ``unreadable``, and a failed run as ``failed`` with its error
(also one that could not write its ``result.h5`` and left ``failure.json`` instead); a
result still at its post-fit checkpoint is ``incomplete`` unless such a record says it failed.
Nothing under the paths makes it crash.

A row is a plain dict.  Its table columns are :data:`COLUMNS` (headers :data:`HEADERS`) plus
the swept keys (:func:`add_swept_columns`); per-scene numbers come from :data:`SCENE_VALUES`,
so a new column is one entry there, one in :data:`COLUMNS` (and :data:`NUMERIC`) and one in
:data:`HEADERS`.  Besides the columns a row carries ``synthetic``, ``run_path`` (absolute),
``overrides`` (the run's command-line overrides), ``config`` (its resolved job config as a
dict), ``choices`` (config-group options), ``fitted`` (the parameters a fit moved, with their
fitted values) and ``swept`` (the swept keys of its table).  A swept key's value is the one
that acted: a fitted parameter's fitted value, and no value (NaN or "") where a key did not
act (``optimizer.budget`` of a run without a fit, ``law.lam_a`` of a Nadler run).

Figures of the rows (E_A per scene, a metric against a swept key) and the HTML report are in
:mod:`orientflow.report`.
"""

from __future__ import annotations

import argparse
import csv
import fnmatch
import io
import math
import os
import re
import sys
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

from orientflow.artifacts import (
    RESULT_NAME,
    STATUS_CHECKPOINT,
    ArtifactError,
    read_failure_record,
    read_summary_isolated,
)
from orientflow.experiment.config import CHOICE_GROUPS
from orientflow.lifetime import command
from orientflow.naming import parse_overrides, short_keys

COLUMNS = ("run", "scene", "geometry", "law", "scheme", "optimizer", "err", "e_a_percent",
           "solve_s", "non_realisable", "masked", "parameters", "inlet_f", "inlet_f_se",
           "status", "error")
HEADERS = {"run": "run", "scene": "scene", "geometry": "geometry", "law": "law",
           "scheme": "scheme",
           "optimizer": "optimizer", "err": "Err", "e_a_percent": "E_A (%)",
           "solve_s": "solve (s)", "non_realisable": "non-realisable", "masked": "masked",
           "parameters": "fitted parameters", "inlet_f": "inlet f",
           "inlet_f_se": "inlet f s.e.", "status": "status",
           "error": "error"}
NUMERIC = ("err", "e_a_percent", "solve_s", "non_realisable", "masked", "inlet_f",
           "inlet_f_se")
STATUSES = ("completed", "failed", "interrupted", "incomplete", "unreadable")
# Columns after which the swept keys are shown (what was run, then what was swept).
SWEPT_AFTER = "optimizer"
# Config groups whose option is a column of its own, never a swept-key column.
# The config groups (orientflow.experiment.config.CHOICE_GROUPS) that have a column of
# their own; the others (gradient, output) show as swept keys when overridden.
CHOICE_COLUMNS = tuple(group for group in CHOICE_GROUPS if group in COLUMNS)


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
    for path in map(Path, paths):
        if not path.exists():
            raise FileNotFoundError(f"path {str(path)!r} does not exist")
        if path.is_file():
            runs.add(path.parent)
            continue
        for directory, subdirectories, files in os.walk(path):
            if RESULT_NAME in files or ".hydra" in subdirectories:
                runs.add(Path(directory))
            subdirectories[:] = [d for d in subdirectories if not d.startswith(".")]
    return sorted(runs)


def _read_yaml(path: Path) -> Any:
    import yaml

    try:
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
    import yaml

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
                           "scheme": "",
                           "optimizer": "", "parameters": "", "status": "", "error": "",
                           "synthetic": False, "run_path": str(run.resolve()),
                           "overrides": _overrides(run), "config": {}, "choices": {},
                           "fitted": {}, "swept": ()}
    row.update({column: math.nan for column in SCENE_VALUES})
    row["inlet_f_se"] = math.nan
    return row


def rows_of_run(run: Path) -> list[dict[str, Any]]:
    """The rows of one run directory: one per scene, or one for a run that failed before
    its scenes were loaded, is incomplete or cannot be read."""
    base = _blank_row(run)
    result = run / RESULT_NAME
    # A run that could not write its result.h5 (disk full, read-only) left a failure record.
    failure = read_failure_record(run)
    if not result.exists():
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
               "synthetic": bool(scene.get("synthetic", False))}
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
# Keys that change what a run writes or how fast, never its numbers: they do not make a
# configuration of their own in the figures (the table still shows them).
WRITE_ONLY_KEYS = ("output", "fit.num_workers", "hydra")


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
        if len({_text(v) for v in values if v is not None}) < 2:
            continue
        keys.append(key)
        known = [v for v in values if v is not None]
        numbers = [_as_number(v) for v in known]
        numeric = bool(known) and all(n is not None for n in numbers)
        for row, value in zip(rows, values, strict=True):
            if numeric:
                row[key] = math.nan if value is None else _as_number(value)
            else:
                row[key] = "" if value is None else _text(value)
    for row in rows:
        row["swept"] = tuple(keys)
    return keys


def columns_of(rows: Sequence[dict[str, Any]]) -> tuple[str, ...]:
    """The table's columns for ``rows``: :data:`COLUMNS` with the swept keys (each row's
    ``swept``, set by :func:`add_swept_columns`) after ``optimizer``."""
    swept: dict[str, None] = {}
    for row in rows:
        swept.update(dict.fromkeys(row.get("swept", ())))
    at = COLUMNS.index(SWEPT_AFTER) + 1
    return (*COLUMNS[:at], *swept, *COLUMNS[at:])


def is_numeric(rows: Sequence[dict[str, Any]], column: str) -> bool:
    """Whether ``column`` holds numbers (base numeric columns and numeric swept keys)."""
    if column in NUMERIC:
        return True
    return bool(rows) and all(isinstance(r.get(column), float) for r in rows)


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


def resolve_column(name: str, columns: Sequence[str]) -> str:
    """The column a user means by ``name``: its key (``e_a_percent``), the header it prints
    (``E_A (%)``, ``E_A``, ``Err``, ``solve (s)``), ``e_a``, or the last part of a swept key
    (``lam_a`` for ``law.lam_a``) when unique; case-insensitive.

    Raises:
        ValueError: no column, or more than one, is meant; the message lists the names.
    """
    def simple(text: str) -> str:
        return re.sub(r"\s*\(.*\)$", "", text).strip().lower()

    if name in columns:
        return name
    wanted = simple(name)
    short = short_keys([c for c in columns if c not in COLUMNS])
    matches = []
    for column in columns:
        names = {column.lower(), simple(HEADERS.get(column, column)),
                 HEADERS.get(column, column).lower(), short.get(column, column).lower()}
        if column == "e_a_percent":
            names.add("e_a")
        if column == "solve_s":
            names.add("solve")
        if wanted in names:
            matches.append(column)
    if len(matches) != 1:
        known = ", ".join(HEADERS.get(c, c) if c in HEADERS else c for c in columns)
        what = "is ambiguous" if matches else "is not a column"
        raise ValueError(f"{name!r} {what}; choose one of: {known}")
    return matches[0]


def filter_rows(rows: list[dict[str, Any]], filters: Sequence[str]) -> list[dict[str, Any]]:
    """Keep rows matching every ``COLUMN=GLOB`` filter (shell-style, case-sensitive; numbers
    as printed, e.g. ``law.lam_a=0.5`` or ``'E_A=3.*'``)."""
    columns = columns_of(rows) if rows else COLUMNS
    for item in filters:
        name, sep, pattern = item.partition("=")
        if not sep:
            raise ValueError(f"filter {item!r} must be COLUMN=PATTERN with COLUMN one of "
                             f"{', '.join(columns)}")
        column = resolve_column(name, columns)
        rows = [r for r in rows if fnmatch.fnmatchcase(_text(r.get(column, "")), pattern)]
    return rows


def sort_rows(rows: list[dict[str, Any]], key: str, descending: bool = False
              ) -> list[dict[str, Any]]:
    """Sort by ``key`` (any name :func:`resolve_column` accepts); NaN (not scored, failed)
    always goes last, ties by run and scene."""
    key = resolve_column(key, columns_of(rows) if rows else COLUMNS)
    rows = sorted(rows, key=lambda r: (r["run"], r["scene"]))
    if is_numeric(rows, key):
        known = [r for r in rows if not math.isnan(r[key])]
        unknown = [r for r in rows if math.isnan(r[key])]
        return sorted(known, key=lambda r: r[key], reverse=descending) + unknown
    return sorted(rows, key=lambda r: _text(r.get(key, "")), reverse=descending)


def _text(value: Any) -> str:
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.4g}"
    return str(value)


def to_csv(rows: list[dict[str, Any]], columns: Sequence[str] | None = None) -> str:
    """CSV text with a header row of column keys; numbers at full precision, NaN empty."""
    columns = columns or columns_of(rows)
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow(["" if isinstance(row.get(c), float) and math.isnan(row[c])
                         else row.get(c, "") for c in columns])
    return buffer.getvalue()


def to_markdown(rows: list[dict[str, Any]], columns: Sequence[str] | None = None) -> str:
    """A Markdown pipe table; numbers to 4 significant digits."""
    columns = columns or columns_of(rows)

    def cell(value: Any) -> str:
        return _text(value).replace("|", "\\|").replace("\n", " ")

    lines = ["| " + " | ".join(HEADERS.get(c, c) for c in columns) + " |",
             "|" + "|".join("---:" if is_numeric(rows, c) else "---" for c in columns) + "|"]
    lines += ["| " + " | ".join(cell(r.get(c, "")) for c in columns) + " |" for r in rows]
    return "\n".join(lines) + "\n"


_TIME = re.compile(r"^(\d\d-\d\d-\d\d(?:\.\d+)?)(_multirun)?")
_JOB = re.compile(r"^(\d+)_")


def short_run(run: str) -> str:
    """A run's path with the descriptive part of Hydra's names dropped (the columns show it)
    and the identifying part kept: ``2026-12-14/23-39-08.151358_multirun/0`` for
    ``2026-12-14/23-39-08.151358_multirun_lam_a=0.1,0.5/0_rice_10mm_nadler_..._lam_a=0.1``.
    Other names are kept whole."""
    parts = Path(run).parts
    out = []
    in_sweep = False
    for part in parts:
        time_match = _TIME.match(part)
        job_match = _JOB.match(part)
        if time_match:
            out.append(time_match.group(0))
            in_sweep = bool(time_match.group(2))
        elif in_sweep and job_match:
            out.append(job_match.group(1))
            in_sweep = False
        else:
            out.append(part)
    return str(Path(*out)) if out else run


def common_root(runs: Sequence[str]) -> str:
    """The longest directory that every path of ``runs`` starts with ("" if none), never a
    run itself (each keeps at least its own last component)."""
    split = [Path(run).parts for run in runs]
    if not split:
        return ""
    prefix = []
    for parts in zip(*split, strict=False):
        if len(set(parts)) != 1:
            break
        prefix.append(parts[0])
    prefix = prefix[: min(len(p) for p in split) - 1]
    return str(Path(*prefix)) if prefix else ""


def display_runs(rows: Sequence[dict[str, Any]]) -> tuple[str, list[str]]:
    """``(root, names)``: the directory all runs are under and each row's run below it, both
    in :func:`short_run` form (the timestamp and job number always kept)."""
    shorts = [short_run(r["run"]) for r in rows]
    root = common_root(shorts)
    return root, [os.path.relpath(s, root) if root else s for s in shorts]


def to_text(rows: list[dict[str, Any]], columns: Sequence[str] | None = None) -> str:
    """A fixed-width table for the terminal, nothing cut; runs are shown by
    :func:`display_runs` under a first line naming their common directory."""
    columns = columns or columns_of(rows)
    root, names = display_runs(rows)
    shown = [{**row, "run": name} for row, name in zip(rows, names, strict=True)]
    numeric = {c: is_numeric(rows, c) for c in columns}
    table = [[HEADERS.get(c, c) for c in columns]]
    table += [[_text(r.get(c, "")).replace("\n", " ") for c in columns] for r in shown]
    widths = [max(len(line[i]) for line in table) for i in range(len(columns))]
    out = [f"runs under {root or '.'}/ (full paths: --format csv)"] if "run" in columns else []
    for n, line in enumerate(table):
        out.append("  ".join(text.rjust(w) if numeric[columns[i]] and n else text.ljust(w)
                             for i, (text, w) in enumerate(zip(line, widths, strict=True))))
        if n == 0:
            out.append("  ".join("-" * w for w in widths))
    return "\n".join(line.rstrip() for line in out) + "\n"


# -- describing rows: what tells runs apart (labels of orientflow.figures and the report) ---
# The choices that tell runs apart besides the swept keys, in label order.
CHOICE_DIMENSIONS = tuple(group for group in CHOICE_COLUMNS if group != "scene")


def scored_rows(rows: Sequence[dict[str, Any]], metric: str) -> list[dict[str, Any]]:
    return [r for r in rows if r["status"] == "completed"
            and isinstance(r.get(metric), float) and not math.isnan(r[metric])]


def writes_only(key: str) -> bool:
    """Whether ``key`` (``output``, ``output.level``, ``fit.num_workers``) changes only what
    a run writes or how fast it runs (:data:`WRITE_ONLY_KEYS`)."""
    return any(key == k or key.startswith(k + ".") for k in WRITE_ONLY_KEYS)


def dimensions(rows: Sequence[dict[str, Any]], exclude: Sequence[str] = ()) -> list[str]:
    """Law, scheme, optimizer and the swept keys that change results, minus ``exclude``:
    what makes a configuration (the output level, say, does not)."""
    columns = columns_of(rows) if rows else COLUMNS
    swept = [c for c in columns if c not in COLUMNS and not writes_only(c)]
    return [d for d in (*CHOICE_DIMENSIONS, *swept) if d not in exclude]


def varying_dimensions(rows: Sequence[dict[str, Any]], dimensions: Sequence[str]) -> list[str]:
    return [d for d in dimensions if len({_text(r.get(d, "")) for r in rows}) > 1]


def _describe_part(dimension: str, value: Any, names: dict[str, str]) -> str:
    text = _text(value)
    if dimension in ("law", "scheme", "scene") or not text:
        return text  # a run without a value of a swept key: nothing to say
    if dimension == "optimizer":
        return "no fit" if text in ("", "none") else f"fit: {text}"
    return f"{names.get(dimension, dimension)}={text}"


def describe(row: dict[str, Any], dimensions: Sequence[str]) -> str:
    """``"linear_zeta, lam_a=0.5"``: the row's values of ``dimensions``, short keys."""
    names = short_keys([d for d in dimensions if d not in (*CHOICE_DIMENSIONS, "scene")])
    parts = [_describe_part(d, row.get(d, ""), names) for d in dimensions]
    return ", ".join(p for p in parts if p) or "all runs"


def shared_context(rows: Sequence[dict[str, Any]], fixed: Sequence[str]) -> str:
    """What all ``rows`` share, for a title: ``law linear_zeta, scheme implicit``."""
    if not rows:
        return ""
    names = short_keys([d for d in fixed if d not in (*CHOICE_DIMENSIONS, "scene")])
    parts = []
    for d in fixed:
        value = _text(rows[0].get(d, ""))
        if not value or (d == "optimizer" and value == "none"):
            continue
        parts.append(f"{d} {value}" if d in (*CHOICE_DIMENSIONS, "scene")
                     else f"{names.get(d, d)}={value}")
    if all(r["synthetic"] for r in rows):
        parts.append("SYNTHETIC scenes")
    return ", ".join(parts)


def latest_rows(rows: Sequence[dict[str, Any]], key: Any) -> tuple[dict[Any, dict], int]:
    """One row per ``key(row)``: the latest run (Hydra's names sort by time); and how many
    repeated runs of one configuration were left out."""
    chosen: dict[Any, dict] = {}
    for row in sorted(rows, key=lambda r: r["run"]):
        chosen[key(row)] = row
    return chosen, len(rows) - len(chosen)


def _plot_spec(text: str) -> tuple[str, str, str | None]:
    metric, sep, rest = text.partition(":")
    key, _, path = rest.partition(":")
    if not sep or not metric or not key:
        raise ValueError(f"--plot {text!r} must be METRIC:KEY[:FILE.png], e.g. e_a:law.lam_a")
    return metric, key, path or None


def model_comparison(paths: Sequence[str | Path]) -> list[dict[str, Any]]:
    """Model-comparison rows (:func:`orientflow.fitting.uncertainty.model_rows`) of every completed
    fit under ``paths`` that recorded its local uncertainty: one row per run, grouped by the
    scenes fitted and the objective."""
    from orientflow.fitting.uncertainty import model_rows

    entries = []
    for run in find_runs(paths):
        try:
            summary = read_summary_isolated(run / RESULT_NAME)
        except (ArtifactError, OSError, KeyError, ValueError, TypeError, AttributeError):
            continue
        fit = summary.get("fit") or {}
        local = fit.get("uncertainty")
        if summary["attrs"].get("status") != "completed" or not local or not local.get("ok"):
            continue
        entries.append({**local, "law": str(fit.get("best_law", "")).split("(")[0],
                        "scenes": ",".join(fit.get("scene_names") or []),
                        "objective": f"{fit.get('reduce', '')} {fit.get('objective', '')}",
                        "value": float(fit.get("best_value", math.nan)),
                        "n_free": len(fit.get("free_parameters") or [])})
    return model_rows(entries)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="orientflow-compare",
        description="Tabulate every orientflow run under the given paths (single runs and "
                    "multiruns): scene, law, scheme, optimizer, the keys the runs override "
                    "(e.g. law.lam_a), Err, E_A, solve time, fitted parameters, status.")
    parser.add_argument("paths", nargs="+", metavar="PATH",
                        help="run directories, sweep directories or any parent (e.g. outputs)")
    parser.add_argument("--sort", default="e_a_percent", metavar="COLUMN",
                        help="column to sort by, as printed or as its key (E_A, Err, "
                             "law.lam_a, ...; default E_A; NaN last)")
    parser.add_argument("--descending", action="store_true", help="sort descending")
    parser.add_argument("--filter", action="append", default=[], metavar="COLUMN=GLOB",
                        help="keep rows whose COLUMN matches GLOB, e.g. law=nadler, "
                             "scene='rice_*' or lam_a=0.5; repeatable (all must match)")
    parser.add_argument("--status", choices=STATUSES, help="keep rows with this status")
    parser.add_argument("--format", choices=("text", "markdown", "csv"), default="text",
                        help="what to print (default: an aligned text table)")
    parser.add_argument("--csv", metavar="FILE", help="also write the table as CSV")
    parser.add_argument("--markdown", metavar="FILE", help="also write the table as Markdown")
    parser.add_argument("--figure", metavar="FILE.png",
                        help="also draw E_A per configuration (a group of bars) and scene")
    parser.add_argument("--plot", action="append", default=[], metavar="METRIC:KEY[:FILE]",
                        help="draw METRIC (e_a, err, solve_s) against a swept KEY (e.g. "
                             "law.lam_a, scheme), one line or bar group per value of the other "
                             "keys; writes FILE or <metric>_vs_<key>.png; repeatable")
    parser.add_argument("--html", metavar="FILE.html",
                        help="also write a one-page report (tables and figures embedded)")
    parser.add_argument("--models", action="store_true",
                        help="print the model comparison of the fits instead (objective, "
                             "free and determined parameters, AIC/BIC on the residuals; "
                             "docs/fitting.md)")
    return parser


HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def _check_output(path: str | None) -> None:
    """Refuse a table or figure path that would overwrite a result or any HDF5 file (e.g.
    ``--csv runs/r1/result.h5``: a slip of the tab key must not destroy a run)."""
    if path is None:
        return
    target = Path(path)
    if target.name == RESULT_NAME or (target.is_file() and target.open("rb").read(8)
                                      == HDF5_SIGNATURE):
        raise ValueError(f"output {path!r} is a result or HDF5 file; refusing to overwrite "
                         "it with a table or figure")


@command("orientflow-compare")
def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point; returns the exit status (0, or 2 for bad arguments)."""
    args = build_parser().parse_args(argv)
    if args.models:
        from orientflow.fitting.uncertainty import MODEL_NOTE, models_markdown

        try:
            models = model_comparison(args.paths)
        except FileNotFoundError as error:
            print(f"orientflow-compare: {error}", file=sys.stderr)
            return 2
        sys.stdout.write(models_markdown(models) + "\n" + MODEL_NOTE + "\n" if models else
                         "no fit with a local uncertainty found\n")
        return 0
    try:
        plots = [_plot_spec(text) for text in args.plot]
        for output in (args.csv, args.markdown, args.html, args.figure,
                       *(path for _, _, path in plots)):
            _check_output(output)
        rows = collect(args.paths)
        rows = filter_rows(rows, args.filter)
        if args.status:
            rows = [r for r in rows if r["status"] == args.status]
        rows = sort_rows(rows, args.sort, args.descending)
    except (FileNotFoundError, ValueError) as error:
        print(f"orientflow-compare: {error}", file=sys.stderr)
        return 2
    render = {"text": to_text, "markdown": to_markdown, "csv": to_csv}[args.format]
    try:
        sys.stdout.write(render(rows) if rows else "no runs found\n")
        sys.stdout.flush()
    except BrokenPipeError:  # piped into a reader that stopped, e.g. `| head`
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    try:
        if args.csv:
            Path(args.csv).write_text(to_csv(rows))
        if args.markdown:
            Path(args.markdown).write_text(to_markdown(rows))
        if args.figure or plots or args.html:
            from orientflow import figures, report

            if args.figure and not figures.plot_comparison(rows, args.figure):
                print("orientflow-compare: no completed, scored run to draw; no figure "
                      "written", file=sys.stderr)
            for metric, key, path in plots:
                path = path or figures.sweep_file_name(metric, key)
                if figures.plot_sweep(rows, metric, key, path):
                    print(f"orientflow-compare: wrote {path}", file=sys.stderr)
                else:
                    print(f"orientflow-compare: no completed run with a {metric} to draw "
                          f"against {key}; {path} not written", file=sys.stderr)
            if args.html:
                report.write_html(rows, args.html, paths=args.paths,
                                  plots=[(metric, key) for metric, key, _ in plots])
                print(f"orientflow-compare: wrote {args.html}", file=sys.stderr)
    except ValueError as error:
        print(f"orientflow-compare: {error}", file=sys.stderr)
        return 2
    except OSError as error:
        print(f"orientflow-compare: cannot write output: {error}", file=sys.stderr)
        return 2
    counts = {s: sum(r["status"] == s for r in rows) for s in STATUSES}
    print(", ".join(f"{n} {s}" for s, n in counts.items() if n) or "0 rows", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
