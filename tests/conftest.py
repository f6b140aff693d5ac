"""Shared fixtures of the test suite.  Add fixtures; do not rewrite others'."""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
import tempfile
from pathlib import Path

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


# -- Where the tests of `-n 2 --dist loadfile` run ----------------------------------------
# loadfile keeps a file on one worker, so that its module fixtures are built once; but a
# heavy file whose tests share nothing then holds one worker while the other idles (the
# benchmark smoke runs, about 150 s of CPU, were the suite's critical path).  The tests of
# these files share no fixture or state beyond the test module, so each test is sent to
# whichever worker is free.
INDEPENDENT_TESTS = {"tests/test_benchmarks_smoke.py", "tests/test_app.py"}
# The files of most CPU, most first (docs/testing.md, measured on fresh clones): handed out
# first, so that the run does not end with one worker in a long file while the other idles;
# the many small units (other files, then the independent tests one by one) fill in after.
# xdist would otherwise order files by their number of tests, which put the few long tests
# of test_uncertainty.py and test_twins.py last.
HEAVY_FIRST = ("tests/test_uncertainty.py", "tests/test_fuzz.py", "tests/test_reliability_cli.py",
               "tests/test_scenes_packaged.py", "tests/test_app_cli.py", "tests/test_sweeps.py",
               "tests/test_fitting.py", "tests/test_reliability.py", "tests/test_orphans.py",
               "tests/test_twins.py", "tests/test_fitting_thesis.py", "tests/test_lifts.py")


def pytest_collection_modifyitems(session, config, items):
    def rank(item) -> int:
        path = item.nodeid.split("::", 1)[0]
        if path in HEAVY_FIRST:
            return HEAVY_FIRST.index(path)
        return len(HEAVY_FIRST) + (path in INDEPENDENT_TESTS)

    items.sort(key=rank)  # stable: a file's tests keep their order


@pytest.hookimpl(tryfirst=True)
def pytest_xdist_make_scheduler(config, log):
    if config.getvalue("dist") != "loadfile":
        return None
    from xdist.scheduler import LoadFileScheduling

    # The order of the collection (pytest_collection_modifyitems above), not xdist's.
    config.option.loadscopereorder = False

    class FileOrTestScheduling(LoadFileScheduling):
        def _split_scope(self, nodeid: str) -> str:
            path = nodeid.split("::", 1)[0]
            return nodeid if path in INDEPENDENT_TESTS else path

    return FileOrTestScheduling(config, log)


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


# Measured in the process that runs the test (an xdist worker or the only process) and sent
# with the teardown report, so the summary works under `-n 2` too (xdist ships
# user_properties to the controller).
_START: dict[str, float] = {}
_CPU: dict[str, tuple[float, bool]] = {}
_WALL_BY_FILE: dict[str, float] = {}
_WALL_BY_WORKER: dict[str, float] = {}


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    if item.config.getoption("--cpu-durations") is not None:
        _START[item.nodeid] = _cpu_seconds()
    yield


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    if call.when == "teardown" and item.nodeid in _START:
        outcome.get_result().user_properties.append(
            ("cpu_seconds", _cpu_seconds() - _START.pop(item.nodeid)))


def pytest_runtest_logreport(report):
    path = report.nodeid.split("::", 1)[0]
    _WALL_BY_FILE[path] = _WALL_BY_FILE.get(path, 0.0) + report.duration
    worker = getattr(getattr(report, "node", None), "workerinput", {}).get("workerid", "main")
    _WALL_BY_WORKER[worker] = _WALL_BY_WORKER.get(worker, 0.0) + report.duration
    for name, value in report.user_properties:
        if name == "cpu_seconds":
            _CPU[report.nodeid] = (value, "slow" in report.keywords)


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
    terminalreporter.section("CPU and wall time per test file (wall: setup + call + teardown)")
    for path, seconds in sorted(by_file.items(), key=lambda kv: -kv[1])[:count or None]:
        terminalreporter.write_line(f"{seconds:7.2f}s CPU {_WALL_BY_FILE.get(path, 0.0):7.2f}s "
                                    f"wall {path}")
    total = sum(s for s, _ in _CPU.values())
    slow = sum(s for s, marked in _CPU.values() if marked)
    terminalreporter.write_line(f"total {total:.1f} s of CPU in {len(_CPU)} tests; marked "
                                f"slow: {slow:.1f} s")
    # With --dist loadfile a file stays on one worker: the busiest worker is the critical path.
    terminalreporter.write_line("wall time of tests per worker: " + ", ".join(
        f"{worker} {seconds:.1f} s" for worker, seconds in sorted(_WALL_BY_WORKER.items())))


# -- numba's cache warmed once, before the workers start -----------------------------------
# On a fresh clone numba's on-disk cache is empty, and every process that needs a kernel
# before another has written it compiles it (about 25 s of CPU for the march kernels): both
# workers and the benchmark and CLI subprocesses they start.  So the controller of an `-n`
# run first compiles them all once (tests/warm_kernels.py) when the cache misses one, in two
# processes side by side: the explicit stage kernels then the imaging ones, and the
# semi-Lagrangian stage kernels then the whole-march loop that calls both schemes' (it waits
# for the explicit ones).  With the cache warm this costs a look at the cache folder only.
ROOT = Path(__file__).resolve().parents[1]
KERNEL_SOURCES = {"schemes": sorted((ROOT / "orientflow/schemes/kernels").glob("*.py")),
                  "imaging": [ROOT / "orientflow/imaging/_splat.py"]}
WARM_UP = {"schemes": (["explicit"], ["semi_lagrangian", "march"]), "imaging": (["imaging"], [])}


def _kernels_missing(part: str) -> bool:
    """Whether numba's cache lacks (or holds a stale index of) a kernel of ``part``."""
    from orientflow.schemes import kernels

    indexes = {path.name.split("-", 1)[0]: path.stat().st_mtime
               for path in Path(kernels.cache_directory()).glob("*/*.nbi")}
    for source in KERNEL_SOURCES[part]:
        for name in re.findall(r"^@jit\s*\ndef (\w+)", source.read_text(), re.MULTILINE):
            if indexes.get(f"{source.stem}.{name}", -1.0) < source.stat().st_mtime:
                return True
    return False


def pytest_sessionstart(session):
    config = session.config
    from orientflow.schemes import kernels

    if (hasattr(config, "workerinput") or not config.getoption("numprocesses", None)
            or kernels.mode() == "never" or importlib.util.find_spec("numba") is None):
        return
    first: list[str] = []
    second: list[str] = []
    for part, (one, other) in WARM_UP.items():
        if _kernels_missing(part):
            first, second = first + one, second + other
    with tempfile.TemporaryDirectory() as markers:
        started = [subprocess.Popen([sys.executable, str(ROOT / "tests/warm_kernels.py"),
                                     "--markers", markers, *parts])
                   for parts in (first, second) if parts]
        for process in started:
            process.wait()
