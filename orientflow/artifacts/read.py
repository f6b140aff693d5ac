"""Reading ``result.h5`` back: every scalar without loading a dataset (:func:`read_summary`,
also in a child process with a time limit for files that may be damaged), one scene's maps
and fields (:func:`read_arrays`) and a fit's history (:func:`read_fit_history`)."""

from __future__ import annotations

import json
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from orientflow.artifacts.hdf5 import read_attrs
from orientflow.artifacts.record import SCHEMA
from orientflow.errors import ArtifactError
from orientflow.isolation import run_isolated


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
            attrs = read_attrs(h5)
            if attrs.get("schema") != SCHEMA:
                raise ArtifactError(f"{str(path)!r} is not an orientflow result (no "
                                    f"schema={SCHEMA!r} attribute)")
            node = "/timings"
            summary: dict[str, Any] = {"attrs": attrs,
                                       "timings": read_attrs(_local(h5, "timings", path))}
            summary["law"] = None
            if _has(h5, "law", path):
                node = "/law"
                summary["law"] = {**read_attrs(_local(h5, "law", path)),
                                  "parameters": read_attrs(_local(h5, "law/parameters", path))}
            summary["fit"] = None
            if _has(h5, "fit", path):
                node = "/fit"
                summary["fit"] = {**read_attrs(_local(h5, "fit", path)), "best_parameters":
                                  read_attrs(_local(h5, "fit/best_parameters", path))}
                if _has(h5, "fit/uncertainty", path):
                    node = "/fit/uncertainty"
                    summary["fit"]["uncertainty"] = read_attrs(
                        _local(h5, "fit/uncertainty", path))
            scenes = []
            node = "/scenes"
            for key in sorted(_local(h5, "scenes", path)):
                node = f"/scenes/{key}"
                group = _local(h5, f"scenes/{key}", path)
                entry = read_attrs(group)
                for sub in ("provenance", "timings", "diagnostics", "scores", "grain"):
                    entry[sub] = read_attrs(_local(group, sub, path)) \
                        if _has(group, sub, path) else None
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


def _local(group: Any, relative: str, path: Path) -> Any:
    """The object at ``relative`` below ``group``, reached through hard links only: a result
    is written with hard links, and a soft or external link (at any depth) would show
    another file's (or another scene's) values as this run's, so it is refused unread."""
    import h5py

    node = group
    for name in relative.split("/"):
        link = node.get(name, getlink=True)
        if link is None:
            raise KeyError(f"'{node.name.rstrip('/')}/{name}' does not exist")
        if not isinstance(link, h5py.HardLink):
            target = f"{link.filename}:{link.path}" if isinstance(link, h5py.ExternalLink) \
                else getattr(link, "path", "")
            kind = {h5py.ExternalLink: "an external link", h5py.SoftLink: "a soft link"}.get(
                type(link), f"a {type(link).__name__}")
            raise ArtifactError(f"result file {str(path)!r} holds {kind} at "
                                f"'{node.name.rstrip('/')}/{name}' "
                                f"(to {target!r}); links are not followed: a run's result "
                                "holds its own values")
        node = node[name]
    return node


def _has(group: Any, relative: str, path: Path) -> bool:
    """Whether ``relative`` exists below ``group`` (``in`` would follow a link to see)."""
    try:
        _local(group, relative, path)
    except KeyError:
        return False
    return True


# Seconds a summary may take to read before the file is declared damaged (reading only
# attributes takes milliseconds; a hostile file can make HDF5 loop for ever).
SUMMARY_TIMEOUT_S = 30.0


def read_summary_isolated(path: str | Path, timeout_s: float | None = None
                          ) -> dict[str, Any]:
    """:func:`read_summary` in a child process with a time limit (default
    ``SUMMARY_TIMEOUT_S``), for files that may be damaged (``orientflow-compare`` reads
    every result under a directory this way).

    Raises:
        ArtifactError: as :func:`read_summary`, or the reader hung or crashed, or ``path``
            is a symbolic link or not a regular file.
    """
    if Path(path).is_symlink():
        # A link would show another run's (or any file's) data as this run's: not followed.
        raise ArtifactError(f"result file {str(path)!r} is a symbolic link (to "
                            f"{os.readlink(path)!r}); links are not followed: a run's "
                            f"result.h5 is its own file")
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
