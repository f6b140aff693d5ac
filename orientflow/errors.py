"""The errors orientflow raises for things a user can fix, in one hierarchy.

Every error a user can fix (a bad override, a malformed scene file, a march that fails, an
unreadable result, a reference that cannot be computed) is an :class:`OrientflowError`: its
message is one sentence naming the input and what is wrong, and the command-line tools print
it as one line.  Anything else that escapes -- including a bare ``ValueError`` or ``OSError``
from numpy, h5py or scipy -- is a bug, and the tools show its traceback.

The subclasses keep their historical bases (``SceneError`` and ``ConfigError`` are
``ValueError`` s, ``SolverError`` and ``ArtifactError`` ``RuntimeError`` s) so code that
caught those keeps working.  This module imports nothing from orientflow: every layer may
raise these.
"""

from __future__ import annotations

import math
import numbers
import os
import stat
from typing import Any


class OrientflowError(Exception):
    """A problem a user can fix; the message is one sentence naming the input."""


class SceneError(OrientflowError, ValueError):
    """A scene's data is malformed; the message names the input and what is wrong.

    ``field`` names the offending input (a Scene attribute, which is also its dataset name
    in a scene file) and ``detail`` says what is wrong, so a file loader can name both.
    """

    def __init__(self, message: str, field: str = "", detail: str = "") -> None:
        super().__init__(message)
        self.field = field
        self.detail = detail or message


class SolverError(OrientflowError, RuntimeError):
    """A march failed; the message names the scheme, the row and the column."""


class ConfigError(OrientflowError, ValueError):
    """A config value a user chose is wrong; the message names the key and what is wrong."""


class ArtifactError(OrientflowError, RuntimeError):
    """A result file is missing, unreadable or not an orientflow result."""


class ReferenceError(OrientflowError, ValueError):
    """A reference cannot be computed for this scene or these settings."""


class FitInterrupted(OrientflowError):
    """A fit was stopped by the user (Ctrl-C); ``partial`` holds the fit so far.

    ``partial`` is a :class:`~orientflow.fitting.FitResult` of the evaluations completed
    before the interruption (``stop_reason == "interrupted"``), or None if none completed.
    """

    def __init__(self, message: str, partial: object = None) -> None:
        super().__init__(message)
        self.partial = partial


__all__ = ["ArtifactError", "ConfigError", "FitInterrupted", "OrientflowError",
           "ReferenceError", "SceneError", "SolverError"]


def reason(error: BaseException) -> str:
    """A library error in a few words for a user's message: its type and the first line of
    its text (``"OSError: Unable to open file"``)."""
    text = str(error).splitlines()[0] if str(error).strip() else ""
    return f"{type(error).__name__}: {text}" if text else type(error).__name__


def require_file(path: Any, where: str, error: type[OrientflowError]) -> None:
    """Raise ``error`` (``"<where> does not exist or is not a file"``, or that it cannot be
    reached, e.g. through a directory this process may not search) unless ``path`` is a
    regular file."""
    try:
        regular = stat.S_ISREG(os.stat(path).st_mode)
    except FileNotFoundError:
        regular = False
    except OSError as cause:  # EACCES on the way, ENAMETOOLONG, ELOOP, ...
        raise error(f"{where} cannot be reached ({cause.strerror or reason(cause)})") from None
    if not regular:
        raise error(f"{where} does not exist or is not a file")


def check_number(name: str, value: Any, *, low: float | None = None,
                 high: float | None = None, low_open: bool = False, high_open: bool = False,
                 integer: bool = False) -> None:
    """Refuse ``value`` (the option ``name``) unless it is a finite number in the range.

    Raises:
        ConfigError: one sentence naming ``name``, the rule and the value.
    """
    kind = numbers.Integral if integer else numbers.Real
    if isinstance(value, bool) or not isinstance(value, kind) or not math.isfinite(value):
        raise ConfigError(f"{name} must be a finite {'integer' if integer else 'number'}, "
                          f"got {value!r}")
    number = float(value)
    if low is not None and (number <= low if low_open else number < low):
        raise ConfigError(f"{name} must be {'>' if low_open else '>='} {low:g}, got {value!r}")
    if high is not None and (number >= high if high_open else number > high):
        raise ConfigError(f"{name} must be {'<' if high_open else '<='} {high:g}, "
                          f"got {value!r}")


def check_choice(name: str, value: object, choices: tuple[object, ...]) -> None:
    """Refuse ``value`` (the option ``name``) unless it is one of ``choices``."""
    if value not in choices:
        raise ConfigError(f"{name} must be one of {list(choices)}, got {value!r}")
