"""Values as HDF5 stores them: attributes that never fail to write (text made HDF5-safe,
big integers and nested values as JSON), datasets that state their unit, and attributes
read back as Python values."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from typing import Any

import numpy as np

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


def attr_value(value: Any) -> Any:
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


def attr_name(key: Any, taken: Mapping[str, Any]) -> str:
    """An attribute name for ``key``: HDF5-safe text, ``"(empty)"`` for an empty key, and a
    ``#n`` suffix where sanitising made two keys equal."""
    name = hdf5_text(str(key)) or "(empty)"
    base, count = name, 1
    while name in taken:
        count += 1
        name = f"{base}#{count}"
    return name


def set_attrs(node: Any, values: Mapping[str, Any]) -> None:
    """Write ``values`` as attributes of ``node`` (:func:`attr_value`, :func:`attr_name`)."""
    written: dict[str, Any] = {}
    for key, value in values.items():
        name = attr_name(key, written)
        written[name] = value
        node.attrs[name] = attr_value(value)


def dataset(group: Any, name: str, data: np.ndarray, unit: str = "",
            description: str = "") -> None:
    """Write ``data`` as dataset ``name`` of ``group`` (gzip when large) with its unit."""
    data = np.asarray(data)
    options = {"compression": "gzip", "compression_opts": 4} if data.size > 256 else {}
    dataset = group.create_dataset(name, data=data, **options)
    # Every dataset says its unit (docs/artifacts.md); masks are "bool", pure numbers "1".
    dataset.attrs["unit"] = unit or ("bool" if data.dtype == bool else "1")
    if description:
        dataset.attrs["description"] = description



# Free text that may start with "[" or "{" and must not be parsed as JSON.
_TEXT_ATTRS = ("config_yaml", "error", "repr", "description")


def read_attrs(node: Any) -> dict[str, Any]:
    """The attributes of ``node`` as Python values (JSON text parsed back)."""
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
