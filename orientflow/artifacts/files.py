"""Files of a run that must never look complete when they are not: ``result.h5`` written
through a temporary file renamed when complete (:func:`write_bytes_atomically`), the stale
partial files of a killed writer, and the failure record a run leaves when it cannot write
its result (:func:`write_failure_record`)."""

from __future__ import annotations

import errno as errno_module
import json
import os
import stat
import sys
from collections.abc import Mapping
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from orientflow.artifacts.hdf5 import to_json
from orientflow.artifacts.record import STATUS_FAILED
from orientflow.errors import ArtifactError
from orientflow.scenes.io import write_atomically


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
        # A link (another run's record) is not followed; a FIFO would block the reader.
        if stat.S_ISREG(os.lstat(directory / FAILURE_NAME).st_mode):
            texts.append((directory / FAILURE_NAME).read_text())
    except (OSError, UnicodeDecodeError):
        pass
    try:
        if not stat.S_ISREG(os.lstat(directory / CLAIM_NAME).st_mode):
            raise OSError("not a regular file")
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

