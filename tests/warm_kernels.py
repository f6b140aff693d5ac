"""Compile the numba kernels into numba's on-disk cache: ``python tests/warm_kernels.py
[--markers DIR] PART...``.

Run by ``tests/conftest.py`` once per ``-n`` session, before the xdist workers start, when
the cache misses a kernel (a fresh clone): the workers and the processes they start then
load the compiled kernels from the cache instead of each compiling them (about 25 s of CPU
for the march kernels, 8 s for the imaging ones, in every process that starts before the
first has written the cache).  The parts, in the order of ``PARTS``:

- ``explicit``, ``semi_lagrangian``: each scheme's stage kernels (a law that depends on A
  and has no compiled form, as a plugin law, marches with them);
- ``march``: the whole-march loop (a law that does not depend on A) of both schemes, which
  calls the stage kernels: it waits for the two parts above to be in the cache (their
  markers in ``DIR``), so it compiles only itself;
- ``imaging``: a tiny synthetic radiograph sequence and a Jeffery step of three grains.

The conftest runs ``explicit imaging`` and ``semi_lagrangian march`` side by side, one
process on each core.  The grids are tiny: only the argument types matter to numba.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

WAIT_S = 300.0  # the longest the march part waits for the stage kernels (then compiles them)


def _scene():
    from orientflow.scenes.hopper import kinematic_hopper

    return kinematic_hopper(nx=12, ny=19, spacing=1.712 * 77 / 11, window=None)


def _solve(scheme: str, law) -> None:
    import orientflow as of
    from orientflow.schemes import kernels

    with kernels.forced(True):
        of.solve(_scene(), law, of.schemes.make_scheme(scheme))


def _plugin_law():
    """Linear-zeta as a plugin would define it (its own ``compute``): a law of A that the
    kernels cannot evaluate themselves, so its march takes the stage kernels."""
    import orientflow as of

    class PluginLinearZeta(of.LinearZeta):
        def compute(self, x):
            return super().compute(x)

    return PluginLinearZeta()


def explicit() -> None:
    _solve("explicit", _plugin_law())


def semi_lagrangian() -> None:
    _solve("semi_lagrangian", _plugin_law())


def march() -> None:
    import orientflow as of

    for scheme in ("explicit", "semi_lagrangian"):
        for law in (of.Nadler(), of.LinearZeta()):
            _solve(scheme, law)


def imaging() -> None:
    import numpy as np

    from orientflow.imaging import grains, synthetic
    from orientflow.scenes.hopper import kinematic_hopper

    grains.jeffery_step(np.eye(3), np.zeros((3, 2, 2)), 0.5, 0.1)  # turn_axes

    synthetic.synthesize(kinematic_hopper(nx=20, ny=26), grain="rice", n_grains=50,
                         n_frames=2, shape=(32, 32), pixel_size_mm=0.5, fps_hz=50.0,
                         depth_mm=10.0, seed=0, cell_px=16)


PARTS = {"explicit": explicit, "semi_lagrangian": semi_lagrangian, "march": march,
         "imaging": imaging}
NEEDS = {"march": ("explicit", "semi_lagrangian")}  # parts whose kernels a part calls


def main(arguments: list[str]) -> None:
    markers = None
    if arguments[:1] == ["--markers"]:
        markers, arguments = Path(arguments[1]), arguments[2:]
    for part in arguments:
        deadline = time.monotonic() + WAIT_S
        while markers is not None and time.monotonic() < deadline and not all(
                (markers / f"{needed}.done").exists() for needed in NEEDS.get(part, ())):
            time.sleep(0.1)
        try:
            PARTS[part]()
        finally:  # a part that failed: the one waiting for it compiles what it lacks
            if markers is not None:
                (markers / f"{part}.done").touch()


if __name__ == "__main__":
    main(sys.argv[1:])
