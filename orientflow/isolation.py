"""Read an untrusted file in a child process, so that a hostile file cannot hang or crash
the caller.

The HDF5 library can loop for ever, or crash, on deliberately damaged metadata (a
variable-length string whose heap record is corrupt was found to hang h5py inside C, where
no Python signal reaches it).  :func:`run_isolated` runs the reader in a forked child with a
time limit: an answer comes back as usual, an exception of the reader is re-raised, and a
child that hangs or dies becomes the caller's one-line error.  A fork costs about 10 ms.

A Ctrl-C is the caller's: the child ignores SIGINT, the fork is made with Ctrl-C held back
(a SIGINT inside os.fork's hooks was dropped by Python, see orientflow.lifetime), and an
interrupted caller kills the child at once.
"""

from __future__ import annotations

import signal
import traceback
from collections.abc import Callable
from typing import Any

from orientflow.errors import OrientflowError
from orientflow.lifetime import ctrl_c_held

# Seconds a child that has answered may take to exit before it is killed.
EXIT_GRACE_S = 2.0


class _ChildBug(Exception):
    """An unexpected exception in the child; carries its traceback text."""


def _child(connection: Any, function: Callable[..., Any], args: tuple,
           kwargs: dict[str, Any]) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the caller handles Ctrl-C and kills us
    try:
        connection.send((True, function(*args, **kwargs)))
    except OrientflowError as error:
        connection.send((False, error))
    except BaseException:  # a bug: keep its traceback for the parent to show
        connection.send((False, _ChildBug(traceback.format_exc())))
    finally:
        connection.close()


def run_isolated(function: Callable[..., Any], *args: Any, timeout_s: float, what: str,
                 error: type[OrientflowError], **kwargs: Any) -> Any:
    """``function(*args, **kwargs)`` in a forked child process, with a time limit.

    Args:
        function: the reader (module-level or not: the child is a fork, nothing is pickled
            but the result).
        timeout_s: seconds to wait for the answer.
        what: names the input in messages, e.g. ``"result file 'a/result.h5'"``.
        error: the OrientflowError subclass raised when the child hangs or dies.

    Raises:
        error: the child did not answer within ``timeout_s`` (it is killed) or died.
        OrientflowError: re-raised from the reader.
        RuntimeError: the reader had a bug; the message holds the child's traceback.
    """
    # Imported here: multiprocessing costs about 2.5 ms of CPU, and a run that reads only
    # packaged files never forks a reader.
    import multiprocessing

    if multiprocessing.current_process().daemon:
        # A daemonic worker (e.g. of a multiprocessing pool) may not start children: read
        # in-process there; such workers only read files their parent already vetted.
        return function(*args, **kwargs)
    context = multiprocessing.get_context("fork")
    receiver, sender = context.Pipe(duplex=False)
    process = context.Process(target=_child, args=(sender, function, args, kwargs))
    try:
        try:
            with ctrl_c_held():
                process.start()
        finally:
            sender.close()
        if not receiver.poll(timeout_s):
            process.kill()
            raise error(f"{what} could not be read within {timeout_s:g} s (damaged or hostile "
                        "file: the reader was stopped)")
        try:
            ok, value = receiver.recv()
        except (EOFError, OSError):
            process.join()
            raise error(f"{what} could not be read: the reader died (exit code "
                        f"{process.exitcode}); the file is damaged") from None
    except BaseException:  # Ctrl-C (or the errors above): the child is not waited for
        if process.pid is not None:
            process.kill()
        raise
    finally:
        receiver.close()
        # Once the answer is in (or the child was killed), the child has nothing left to do
        # but exit; it can still hang there (a hostile HDF5 file that HDF5 loops on while
        # closing it at exit), so it gets a moment and is then killed, never waited for.
        if process.pid is not None:
            process.join(EXIT_GRACE_S)
            if process.is_alive():
                process.kill()
                process.join()
    if ok:
        return value
    if isinstance(value, _ChildBug):
        raise RuntimeError(f"reading {what} failed in a child process:\n{value.args[0]}")
    raise value
