"""The ``orientflow`` command run inside the test process: ``main()`` with its arguments,
its exit status, and what it printed, as a finished subprocess would report them.

A CLI subprocess costs an interpreter start and the imports (about 3 s of CPU) before it does
anything; the tests whose subject is what the command does (the run directory it writes, the
exit status and the one sentence of a bad input) call ``main`` here instead, and keep real
processes for what only a process shows (signals, orphans, the console script itself, two
runs started together).
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import signal
import subprocess
import sys
from pathlib import Path


def orientflow(args: list[str], cwd: str | Path,
               env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    """Run ``orientflow *args`` in this process from ``cwd``; ``env`` replaces the
    environment for the run.  Returns what :func:`subprocess.run` would (returncode,
    stdout, stderr); the process's cwd, argv, environment, logging and signal handlers are
    restored (a command sets its own SIGINT/SIGTERM handling; left behind, an ignored
    SIGINT is inherited by every later subprocess of the test worker, whose Ctrl-C tests
    then fail)."""
    from orientflow import app

    root = logging.getLogger()
    saved_handlers, saved_level = list(root.handlers), root.level
    saved_raise = logging.raiseExceptions
    saved_argv, saved_cwd, saved_env = sys.argv, os.getcwd(), dict(os.environ)
    saved_signals = {number: signal.getsignal(number)
                     for number in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    out, err = io.StringIO(), io.StringIO()
    returncode: int = 0
    try:
        os.chdir(cwd)
        if env is not None:
            os.environ.clear()
            os.environ.update(env)
        sys.argv = ["orientflow", *args]
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                app.main()
            except SystemExit as stop:
                code = stop.code
                returncode = code if isinstance(code, int) else (0 if code is None else 1)
    finally:
        for number, handler in saved_signals.items():
            signal.signal(number, handler)
        sys.argv = saved_argv
        os.chdir(saved_cwd)
        os.environ.clear()
        os.environ.update(saved_env)
        logging.raiseExceptions = saved_raise
        # Hydra configured logging for the run (a console handler on our buffer, a file
        # handler in the run directory): close what it added, put back what was there.
        for handler in root.handlers:
            if handler not in saved_handlers:
                handler.close()
        root.handlers[:] = saved_handlers
        root.setLevel(saved_level)
    return subprocess.CompletedProcess(["orientflow", *args], returncode, out.getvalue(),
                                       err.getvalue())
