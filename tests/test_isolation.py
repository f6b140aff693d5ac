"""The isolated reader: an answer comes back even when the child then hangs on its way out;
a Ctrl-C while it forks is not lost."""

from __future__ import annotations

import multiprocessing
import time
from multiprocessing import util

import pytest
from fork_interrupt import interrupt_at_next_fork

from orientflow.errors import ArtifactError
from orientflow.isolation import EXIT_GRACE_S, run_isolated


def _answer_then_hang_at_exit() -> str:
    # A finalizer of the child's exit that never ends, as HDF5 closing a hostile file did.
    util.Finalize(None, time.sleep, args=(600,), exitpriority=0)
    return "answer"


def _hang() -> str:
    time.sleep(600)
    return "never"


def test_an_answer_is_returned_when_the_child_hangs_after_it():
    start = time.monotonic()
    assert run_isolated(_answer_then_hang_at_exit, timeout_s=30, what="test file",
                        error=ArtifactError) == "answer"
    assert time.monotonic() - start < EXIT_GRACE_S + 5


def test_a_child_that_does_not_answer_is_stopped_at_the_time_limit():
    start = time.monotonic()
    with pytest.raises(ArtifactError, match="could not be read within 0.5 s"):
        run_isolated(_hang, timeout_s=0.5, what="test file", error=ArtifactError)
    assert time.monotonic() - start < 5


def test_a_ctrl_c_while_the_reader_forks_is_not_lost_and_kills_the_child():
    # Python drops a KeyboardInterrupt raised in an at-fork hook ("Exception ignored"): the
    # Ctrl-C was lost and the caller read on.  It must come out, and the child must not be
    # waited for (it would read for 600 s).
    start = time.monotonic()
    with pytest.raises(KeyboardInterrupt), interrupt_at_next_fork():
        run_isolated(_hang, timeout_s=30, what="test file", error=ArtifactError)
    assert time.monotonic() - start < EXIT_GRACE_S
    assert not multiprocessing.active_children()
