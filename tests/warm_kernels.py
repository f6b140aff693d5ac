"""Compile the numba kernels into numba's on-disk cache: ``python tests/warm_kernels.py PART``.

Run by ``tests/conftest.py`` once per ``-n`` session, before the xdist workers start, when
the cache misses a kernel (a fresh clone): the workers and the processes they start then
load the compiled kernels from the cache instead of each compiling them (about 40 s of CPU
for the march kernels, 8 s for the imaging ones, in every process that starts before the
first has written the cache).  ``PART`` is ``schemes`` (both compiled schemes, each with a
law that does not depend on A, which takes the fused whole-march loop, and one that does,
which takes the stage kernels) or ``imaging`` (a tiny synthetic radiograph sequence and a
Jeffery step of three grains); the two run side by side.  The grids are tiny: only the
argument types matter to numba.
"""

from __future__ import annotations

import sys


def schemes() -> None:
    import orientflow as of
    from orientflow.scenes.hopper import kinematic_hopper
    from orientflow.schemes import kernels

    scene = kinematic_hopper(nx=12, ny=19, spacing=1.712 * 77 / 11, window=None)
    with kernels.forced(True):
        for name in ("explicit", "semi_lagrangian"):
            for law in (of.Nadler(), of.LinearZeta()):
                of.solve(scene, law, of.schemes.make_scheme(name))


def imaging() -> None:
    import numpy as np

    from orientflow.imaging import grains, synthetic
    from orientflow.scenes.hopper import kinematic_hopper

    grains.jeffery_step(np.eye(3), np.zeros((3, 2, 2)), 0.5, 0.1)  # turn_axes

    synthetic.synthesize(kinematic_hopper(nx=20, ny=26), grain="rice", n_grains=50,
                         n_frames=2, shape=(32, 32), pixel_size_mm=0.5, fps_hz=50.0,
                         depth_mm=10.0, seed=0, cell_px=16)


if __name__ == "__main__":
    {"schemes": schemes, "imaging": imaging}[sys.argv[1]]()
