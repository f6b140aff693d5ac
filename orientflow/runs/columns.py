"""The run table's columns: which there are, their headers, which hold numbers, and how a
user names one (:func:`resolve_column`) to filter or sort by it.

A row is a plain dict (:mod:`orientflow.runs.read` makes them).  Its table columns are
:data:`COLUMNS` (headers :data:`HEADERS`) plus the swept keys, which
:func:`orientflow.runs.read.add_swept_columns` puts after :data:`SWEPT_AFTER`.
"""

from __future__ import annotations

import fnmatch
import math
import re
from collections.abc import Sequence
from typing import Any

from orientflow.experiment.config import CHOICE_GROUPS
from orientflow.naming import short_keys

COLUMNS = ("run", "scene", "geometry", "law", "scheme", "closure", "optimizer", "err",
           "e_a_percent", "solve_s", "non_realisable", "masked", "parameters", "inlet_f",
           "inlet_f_se", "status", "error")
HEADERS = {"run": "run", "scene": "scene", "geometry": "geometry", "law": "law",
           "scheme": "scheme", "closure": "closure",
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
# The config groups (orientflow.experiment.config.CHOICE_GROUPS) that have a column of
# their own; the others (gradient, output) show as swept keys when overridden.
CHOICE_COLUMNS = tuple(group for group in CHOICE_GROUPS if group in COLUMNS)


def cell_text(value: Any) -> str:
    """A cell as printed: floats to 4 significant digits, NaN empty, anything else ``str``."""
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.4g}"
    return str(value)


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
        rows = [r for r in rows if fnmatch.fnmatchcase(cell_text(r.get(column, "")), pattern)]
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
    return sorted(rows, key=lambda r: cell_text(r.get(key, "")), reverse=descending)

