"""Shared pieces of the benchmarks: scenes, the physical analysis window, timing that holds
under noise (CPU and wall time, interleaved repeats, medians, ratios within one run)."""

from __future__ import annotations

import functools
import os
import platform
import resource
import statistics
import subprocess
import time
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

import orientflow as of
from orientflow.scenes.hopper import RICE_R_G

LENTIL_R_G = (4.5 - 1.6) / (4.5 + 1.6)  # oblate: minus this
THESIS_SPACING = 1.712
# Where benchmarks write results and caches: the git-ignored benchmarks/out/, or the folder
# named by ORIENTFLOW_BENCHMARK_OUT (the smoke test's temporary one, so that a --quick run
# never overwrites real results).
OUT = Path(os.environ.get("ORIENTFLOW_BENCHMARK_OUT") or Path(__file__).resolve().parent / "out")
# For timed children: the environment as in a user's shell.  With PYTHONDONTWRITEBYTECODE
# set (as in some development shells) every process compiles every orientflow module again
# (an editable install has no .pyc until a run writes them): about 0.2 s of a minimal run.
USER_ENVIRONMENT = {key: value for key, value in os.environ.items()
                    if key != "PYTHONDONTWRITEBYTECODE"}
# Child-script code that times functions in place: timed(owner, name, label) replaces
# owner.name by a wrapper adding its CPU s (time.process_time) to spent[label]; the script
# defines `spent` (label -> 0.0) and imports time first.
CPU_TIMER = """
def timed(owner, name, label):
    function = getattr(owner, name)
    def call(*args, **kwargs):
        cpu = time.process_time()
        try:
            return function(*args, **kwargs)
        finally:
            spent[label] += time.process_time() - cpu
    setattr(owner, name, call)
"""
# Set to 0 to keep one_core() from pinning (the smoke test does).
PIN_VARIABLE = "ORIENTFLOW_BENCHMARK_PIN"

# The thesis window (rows 5..110, columns 25..55, 1-based) as a physical region, so that
# every grid of a resolution ladder scores the same part of the hopper: X is the offset from
# the outlet centre, `above` the height above the grid's last row, both in mm.
WINDOW_X = (-14.5 * THESIS_SPACING, 15.5 * THESIS_SPACING)
WINDOW_ABOVE_LAST_ROW = ((118 - 109) * THESIS_SPACING, (118 - 4) * THESIS_SPACING)

GRAINS = {"rice": RICE_R_G, "lentil": -LENTIL_R_G}
# The thesis's four hopper scenes as (grain, outlet width mm) for :func:`scene`, and the two
# shipped laws of its Chapter 4 by name.
SCENES = [("rice", 10.0), ("rice", 15.0), ("lentil", 10.0), ("lentil", 15.0)]
LAWS = {"nadler": of.Nadler, "linear_zeta": of.LinearZeta}


def scene(grain: str, outlet_width: float, coarsening: float = 1.0, **options) -> of.Scene:
    """An analytic hopper scene on the thesis grid coarsened by ``coarsening`` (0.5 refines).

    The physical extent stays that of the thesis grid (to the nearest node).
    """
    nx = int(round(77 / coarsening)) + 1
    ny = int(round(118 / coarsening)) + 1
    tag = f"{grain}-{outlet_width:g}mm-x{coarsening:g}"
    return of.kinematic_hopper(outlet_width=outlet_width, r_g=options.pop("r_g", GRAINS[grain]),
                               nx=nx, ny=ny, spacing=THESIS_SPACING * coarsening,
                               name=options.pop("name", tag), **options)


def physical_window(scene: of.Scene) -> np.ndarray:
    """``(ny, nx)`` mask of the nodes inside the physical thesis window."""
    X = scene.x - scene.x.mean()
    above = scene.y[-1] - scene.y
    in_x = (X >= WINDOW_X[0] - 1e-9) & (X <= WINDOW_X[1] + 1e-9)
    in_y = (above >= WINDOW_ABOVE_LAST_ROW[0] - 1e-9) & (above <= WINDOW_ABOVE_LAST_ROW[1] + 1e-9)
    return in_y[:, None] & in_x[None, :]


def timed(function, repeats: int) -> tuple[float, float, object]:
    """Median and minimum wall time (s) of ``repeats`` calls, and the last result.

    On a shared machine the minimum is the steadier estimate of the undisturbed time.
    """
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - start)
    return float(np.median(times)), float(np.min(times)), result


def machine() -> str:
    """CPU model, cores, Python and numpy versions, and the CPU affinity of this process."""
    model = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        affinity = sorted(os.sched_getaffinity(0))
    except AttributeError:
        affinity = []
    return (f"{model}, {os.cpu_count()} cores (this run pinned to {affinity}), "
            f"Python {platform.python_version()}, numpy {np.__version__}")


def stamp() -> str:
    """UTC date and time, and the git commit of the checkout (with '+dirty' if modified)."""
    commit = "unknown"
    try:
        commit = subprocess.run(["git", "describe", "--always", "--dirty=+dirty"],
                                capture_output=True, text=True, check=True,
                                cwd=Path(__file__).parent).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        pass
    return f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, commit {commit}"


def header(command: str, date_note: str = "") -> list[str]:
    """The lines a summary starts with: the command (markdown code), the machine, the date and
    commit (followed by ``date_note``), and an empty line."""
    return [f"Command: `{command}`  ", f"Machine: {machine()}  ", f"Date: {stamp()}{date_note}",
            ""]


def publish(text: str, name: str | None = None) -> None:
    """Print ``text``; with ``name``, also write it to ``OUT / name``."""
    if name is not None:
        OUT.mkdir(parents=True, exist_ok=True)
        (OUT / name).write_text(text)
    print(text)


def markdown_table(header: list[str], rows: list[list]) -> str:
    """A GitHub markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


@dataclass
class Timing:
    """Repeated timings of one callable: wall (``perf_counter``) and CPU (``process_time``)
    seconds per call, in the order measured."""

    wall: list[float] = field(default_factory=list)
    cpu: list[float] = field(default_factory=list)
    result: object = None

    @property
    def wall_median(self) -> float:
        return statistics.median(self.wall)

    @property
    def cpu_median(self) -> float:
        return statistics.median(self.cpu)

    @property
    def wall_min(self) -> float:
        return min(self.wall)

    @property
    def cpu_min(self) -> float:
        return min(self.cpu)

    @property
    def repeats(self) -> int:
        return len(self.wall)


def measure(function: Callable[[], object], timing: Timing) -> None:
    """Call ``function`` once and append its wall and CPU seconds to ``timing``."""
    start_cpu, start = time.process_time(), time.perf_counter()
    timing.result = function()
    timing.wall.append(time.perf_counter() - start)
    timing.cpu.append(time.process_time() - start_cpu)


def interleaved(functions: dict[str, Callable[[], object]], repeats: int | dict[str, int],
                warm_up: bool = True) -> dict[str, Timing]:
    """Time every function ``repeats`` times, round-robin (one call of each per round), so
    that a slow phase of the machine hits all of them alike; ratios of the medians are then
    meaningful within one run.  ``repeats`` may differ per function (a slow baseline gets
    fewer rounds; it still runs inside the same rounds as the others).  One untimed call of
    each first (imports, compilation, caches) when ``warm_up``."""
    counts = repeats if isinstance(repeats, dict) else dict.fromkeys(functions, repeats)
    timings = {name: Timing() for name in functions}
    if warm_up:
        for function in functions.values():
            function()
    for round_ in range(max(counts.values())):
        for name, function in functions.items():
            if round_ < counts[name]:
                measure(function, timings[name])
    return timings


def run_child(command: list[str], **options) -> tuple[float, float,
                                                   subprocess.CompletedProcess]:
    """``(wall s, CPU s, completed process)`` of ``subprocess.run(command, **options)``; the
    CPU time is the child's and its own children's (``RUSAGE_CHILDREN``: interpreter start,
    imports, workers), user plus system."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run(command, **options)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime), done


def ratio(slow: Timing, fast: Timing) -> tuple[float, float]:
    """``(CPU-time ratio, wall-time ratio)`` of the medians, slow over fast."""
    return slow.cpu_median / fast.cpu_median, slow.wall_median / fast.wall_median


@contextmanager
def one_core():
    """Pin this process to one core (its highest allowed one) inside the block, on Linux;
    not when ``ORIENTFLOW_BENCHMARK_PIN`` is ``0`` (the smoke runs of
    tests/test_benchmarks_smoke.py: their times mean nothing, and pinned they held both test
    workers on the same core, or pinned the test worker running them in-process)."""
    if not hasattr(os, "sched_setaffinity") or os.environ.get(PIN_VARIABLE) == "0":
        yield
        return
    affinity = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {max(affinity)})
    try:
        yield
    finally:
        os.sched_setaffinity(0, affinity)


def quick_argument(parser) -> None:
    """Add ``--quick`` (also spelt ``--smoke``): tiny arguments, for the smoke test that keeps
    every benchmark running (tests/test_benchmarks_smoke.py; numbers from it mean nothing)."""
    parser.add_argument("--quick", "--smoke", dest="quick", action="store_true",
                        help="tiny arguments: a smoke run (the numbers mean nothing)")


def default_scheme() -> tuple[str, dict]:
    """The app's default scheme as ``conf/`` sets it: ``(label, solve options)`` with the
    options ``{"scheme": name, **scheme options}`` (benchmarks follow the default)."""
    label, options = _composed_default_scheme()
    return label, dict(options)


@functools.cache
def _composed_default_scheme() -> tuple[str, dict]:
    # Composing the app's config costs about a second of CPU (Hydra), and conf/ does not
    # change within a run: compose it once per process.
    from orientflow.app import compose_config
    from orientflow.experiment.build import build_scheme

    cfg, _ = compose_config([])
    scheme = build_scheme(cfg.scheme)
    options = {k: v for k, v in cfg.scheme.items() if not str(k).startswith("_")}
    label = scheme.name + "".join(f"/{k}={v}" for k, v in options.items())
    return label, {"scheme": scheme.name, **options}
