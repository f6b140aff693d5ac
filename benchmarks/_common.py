"""Shared pieces of the issue-6 benchmarks: scenes, the physical analysis window, timing."""

from __future__ import annotations

import platform
import subprocess
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

import orientflow as of
from orientflow.scenes.hopper import RICE_R_G

LENTIL_R_G = (4.5 - 1.6) / (4.5 + 1.6)  # oblate: minus this
THESIS_SPACING = 1.712
OUT = Path(__file__).resolve().parent / "out"

# The thesis window (rows 5..110, columns 25..55, 1-based) as a physical region, so that
# every grid of a resolution ladder scores the same part of the hopper: X is the offset from
# the outlet centre, `above` the height above the grid's last row, both in mm.
WINDOW_X = (-14.5 * THESIS_SPACING, 15.5 * THESIS_SPACING)
WINDOW_ABOVE_LAST_ROW = ((118 - 109) * THESIS_SPACING, (118 - 4) * THESIS_SPACING)

GRAINS = {"rice": RICE_R_G, "lentil": -LENTIL_R_G}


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
    import os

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


def markdown_table(header: list[str], rows: list[list]) -> str:
    """A GitHub markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)
