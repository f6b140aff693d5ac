"""Shared fixtures of the test suite.  Add fixtures; do not rewrite others'."""

from __future__ import annotations

import numpy as np
import pytest

from orientflow.laws import Law, Parameter


class FixedLaw(Law):
    """Constant ``(lam, psi)``: the law of the exact results (Jeffery orbits, linearisation)."""

    parameters = {"lam": Parameter(0.5, -1.0, 1.0), "psi": Parameter(0.0, 0.0, 10.0)}
    inputs = ("r_g",)

    def compute(self, x):
        return np.asarray(self.values["lam"]), np.asarray(self.values["psi"])


@pytest.fixture
def fixed_law():
    """The class :class:`FixedLaw`: ``fixed_law(lam=..., psi=...)``."""
    return FixedLaw


def random_orientation(rng: np.random.Generator, size: tuple[int, ...] = ()) -> np.ndarray:
    """Random realisable orientation tensors ``(*size, 3, 3)``: symmetric, PSD, trace 1."""
    X = rng.normal(size=(*size, 3, 3))
    A = X @ np.swapaxes(X, -1, -2)
    return A / np.trace(A, axis1=-2, axis2=-1)[..., None, None]


@pytest.fixture
def random_A():
    """The function :func:`random_orientation`."""
    return random_orientation


# -- CPU time per test (`--cpu-durations=N`) ----------------------------------------------
# pytest's --durations reports wall time, which other processes on a shared machine inflate;
# CPU time (this process and the subprocesses it waited for: CLI runs, worker pools) is the
# steadier measure of what a test costs (docs/testing.md).


def pytest_addoption(parser):
    parser.addoption("--cpu-durations", type=int, default=None, metavar="N",
                     help="list the N tests (and test files) that took the most CPU time "
                          "(0: all), with the CPU sum of the tests that ran and of those "
                          "marked slow")


def _cpu_seconds() -> float:
    import resource

    own, children = (resource.getrusage(who) for who in (resource.RUSAGE_SELF,
                                                          resource.RUSAGE_CHILDREN))
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


_CPU: dict[str, tuple[float, bool]] = {}


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    if item.config.getoption("--cpu-durations") is None:
        yield
        return
    start = _cpu_seconds()
    yield
    _CPU[item.nodeid] = (_cpu_seconds() - start, item.get_closest_marker("slow") is not None)


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    count = config.getoption("--cpu-durations")
    if count is None or not _CPU:
        return
    ranked = sorted(_CPU.items(), key=lambda kv: -kv[1][0])
    terminalreporter.section("CPU time per test (setup + call + teardown, with subprocesses)")
    for nodeid, (seconds, slow) in ranked[:count or None]:
        terminalreporter.write_line(f"{seconds:7.2f}s {'slow ' if slow else '     '}{nodeid}")
    by_file: dict[str, float] = {}
    for nodeid, (seconds, _) in _CPU.items():
        by_file[nodeid.split("::", 1)[0]] = by_file.get(nodeid.split("::", 1)[0], 0.0) + seconds
    terminalreporter.section("CPU time per test file")
    for path, seconds in sorted(by_file.items(), key=lambda kv: -kv[1])[:count or None]:
        terminalreporter.write_line(f"{seconds:7.2f}s {path}")
    total = sum(s for s, _ in _CPU.values())
    slow = sum(s for s, marked in _CPU.values() if marked)
    terminalreporter.write_line(f"total {total:.1f} s of CPU in {len(_CPU)} tests; marked "
                                f"slow: {slow:.1f} s")
