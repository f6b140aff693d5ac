"""Cost of a law that reads the orientation and the flow, against linear-zeta.

Solves one packaged scene (the app's default scheme, exact solver options of a run) with
Nadler (constant), LinearZeta (A-dependent, the baseline; also on the old contract),
FlowType (A- and flow-dependent:
zeta and the flow type) and Spline (A-dependent through a PCHIP curve), interleaved, and
prints medians of CPU and wall time and their ratios to linear-zeta within the same run.

Run: taskset -c 1 nice .venv/bin/python benchmarks/law_speed.py [--repeats 15]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _common  # noqa: E402

import orientflow as of  # noqa: E402
from orientflow.laws import FlowType, LinearZeta, Nadler, Spline  # noqa: E402


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="rice_10mm")
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--compiled", choices=("auto", "on", "off"), default="auto")
    _common.quick_argument(parser)
    args = parser.parse_args(argv)
    if args.quick:
        args.repeats = 1
    scene = of.load_scene(args.scene)
    if args.quick:
        scene = of.kinematic_hopper(ny=12)
    label, options = _common.default_scheme()
    compiled = {"auto": None, "on": True, "off": False}[args.compiled]
    laws = {"nadler": Nadler(), "linear_zeta": LinearZeta(),
            "flow_type": FlowType(lam_b=0.5, lam_f=0.3, psi_f=0.2),
            "spline": Spline(lam0=2.0, psi3=0.3)}
    functions = {name: (lambda law=law: of.solve(scene, law, on_failure="mask",
                                                 compiled=compiled, **options))
                 for name, law in laws.items()}
    timings = _common.interleaved(functions, args.repeats)
    base = timings["linear_zeta"]
    print(f"# law_speed: scene {scene.name} {scene.shape}, scheme {label}, compiled "
          f"{args.compiled}, {args.repeats} interleaved repeats; {_common.machine()}")
    rows = []
    for name, timing in timings.items():
        cpu, wall = _common.ratio(timing, base)
        rows.append([name, f"{timing.cpu_median * 1e3:.1f}", f"{timing.wall_median * 1e3:.1f}",
                     f"{cpu:.2f}", f"{wall:.2f}"])
    print(_common.markdown_table(["law", "CPU median (ms)", "wall median (ms)",
                                  "CPU / linear_zeta", "wall / linear_zeta"], rows))


if __name__ == "__main__":
    main()
