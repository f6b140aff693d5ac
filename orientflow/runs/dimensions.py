"""What tells runs apart: the dimensions of a set of rows (law, scheme, optimizer, the swept
keys that change results), a row's label by them (:func:`describe`) and what all rows share
(:func:`shared_context`): the labels and titles of the cross-run figures and the report.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from orientflow.naming import short_keys
from orientflow.runs.columns import CHOICE_COLUMNS, COLUMNS, cell_text, columns_of

# Keys that change what a run writes or how fast, never its numbers: they do not make a
# configuration of their own in the figures (the table still shows them).
WRITE_ONLY_KEYS = ("output", "fit.num_workers", "hydra")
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
    return [d for d in dimensions if len({cell_text(r.get(d, "")) for r in rows}) > 1]


def _describe_part(dimension: str, value: Any, names: dict[str, str]) -> str:
    text = cell_text(value)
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
        value = cell_text(rows[0].get(d, ""))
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

