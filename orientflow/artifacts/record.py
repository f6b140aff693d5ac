"""What a run writes (:class:`RunRecord`), the schema's names (file name, statuses) and the
provenance of the process that writes it (:func:`environment`)."""

from __future__ import annotations

import platform
import subprocess
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from orientflow.version import __version__

if TYPE_CHECKING:
    from orientflow.experiment.run import SceneRecord
    from orientflow.fitting.results import FitResult
    from orientflow.laws.base import Law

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
    where = Path(root) if root is not None else Path(__file__).resolve().parents[2]
    if not (where / ".git").exists():  # not the top of a work tree: no git process needed
        return "unknown", None
    try:
        # One process for both (a run records this as it starts): the header gives the
        # commit, every other line is a changed tracked file.
        status = subprocess.run(["git", "-C", str(where), "status", "--porcelain=v2",
                                 "--branch", "--untracked-files=no"], check=True,
                                capture_output=True, text=True, timeout=10).stdout
    except (OSError, subprocess.SubprocessError):
        return "unknown", None
    lines = status.splitlines()
    commit = next((line.split()[2] for line in lines if line.startswith("# branch.oid ")),
                  "(initial)")
    if commit == "(initial)":
        return "unknown", None
    return commit, any(not line.startswith("#") for line in lines)


def environment() -> dict[str, str | bool]:
    """Versions and host of this process: orientflow, git commit, python, numpy, host."""
    commit, dirty = git_commit()
    out: dict[str, str | bool] = {
        "orientflow_version": __version__, "git_commit": commit,
        "python_version": platform.python_version(), "numpy_version": np.__version__,
        "hostname": platform.node(), "platform": platform.platform(),
    }
    if dirty is not None:
        out["git_dirty"] = dirty
    return out

