"""Work that waits, for the tests of orphaned workers and of the plugin-law time limit
(tests/test_orphans.py, tests/test_overrides.py).  Imported by worker processes, so it lives
in a module of its own (the tests put tests/ on PYTHONPATH); every function records its
process id in ``$ORIENTFLOW_TEST_MARKERS`` when it starts, so a test knows the work runs.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from orientflow.laws import Nadler


def _mark() -> None:
    folder = os.environ.get("ORIENTFLOW_TEST_MARKERS")
    if folder:
        Path(folder, f"{os.getpid()}.started").write_text("")


def sleep_job(seconds: float) -> float:
    """A job of an executor: mark, then sleep."""
    _mark()
    time.sleep(seconds)
    return seconds


class SleepingLaw(Nadler):
    """Nadler's law whose every call first sleeps ``$ORIENTFLOW_TEST_SLEEP_S`` seconds (a
    plugin law that hangs)."""

    def compute(self, x):
        _mark()
        time.sleep(float(os.environ.get("ORIENTFLOW_TEST_SLEEP_S", "600")))
        return super().compute(x)
