"""Speed of the synthetic radiographs (orientflow.imaging.synthetic, issue 22 item 5).

Target: 100 frames of 512 x 512 with 20 000 grains in under a minute on one core.  The run
synthesises that stack on the thesis-geometry rice hopper (130 mm wide, 10 mm outlet, wall
friction; 0.25 mm pixels, so the image is the bottom 128 x 128 mm of the hopper; 50 frames
per second) with the default 2 x 2 sub-pixels and, interleaved in the same rounds, with
none (``supersample=1``), and reports per variant the median CPU and wall time of the whole
call, the CPU time of each phase (warm-up flow before the first frame, flow between frames,
splat, transmission, Poisson counts, truth), and the splat's share of the CPU time.

Usage (one core, as in docs/benchmarks.md):

    nice taskset -c 0 .venv/bin/python benchmarks/imaging_synthetic.py [--repeats 3] [--quick]

``--quick`` is the smoke mode (128 x 128, 500 grains, 3 frames, one round).  Writes
``benchmarks/out/imaging_synthetic/{results.json, summary.md}`` and prints the summary.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys

from _common import OUT, Timing, header, markdown_table, measure, one_core, publish, quick_argument

from orientflow.imaging import synthetic
from orientflow.synthetic.generate import GRAINS, hopper_scene

PHASES = ("setup", "warmup", "advance", "splat", "transmit", "counts", "truth")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="timed rounds (default 3)")
    quick_argument(parser)
    args = parser.parse_args()
    if args.quick:
        size, n_grains, n_frames, repeats = 128, 500, 3, 1
    else:
        size, n_grains, n_frames, repeats = 512, 20_000, 100, args.repeats
    scene = hopper_scene(GRAINS["rice"], 10.0)
    options = dict(grain="rice", n_grains=n_grains, n_frames=n_frames, shape=(size, size),
                   pixel_size_mm=0.25, fps_hz=50.0, depth_mm=20.0, seed=1)
    variants = {"supersample 2 (default)": 2, "supersample 1": 1}
    timings = {name: Timing() for name in variants}
    phases: dict[str, list[dict[str, float]]] = {name: [] for name in variants}
    with one_core():
        # One untimed call compiles (or loads) the kernels.
        synthetic.synthesize(scene, **{**options, "n_grains": 50, "n_frames": 2,
                                       "shape": (64, 64)})
        for round_ in range(repeats):
            for name, supersample in variants.items():
                cpu: dict[str, float] = {}

                def run(supersample=supersample, cpu=cpu):
                    return synthetic.synthesize(scene, supersample=supersample,
                                                cpu_seconds=cpu, **options)

                measure(run, timings[name])
                phases[name].append(cpu)
                print(f"round {round_ + 1}/{repeats} {name}: {timings[name].cpu[-1]:.1f} s CPU",
                      file=sys.stderr, flush=True)
    provenance = timings["supersample 2 (default)"].result.provenance  # type: ignore[union-attr]
    rows, results = [], {}
    for name in variants:
        timing = timings[name]
        phase_cpu = {phase: statistics.median(p.get(phase, 0.0) for p in phases[name])
                     for phase in PHASES}
        splat_share = statistics.median(p["splat"] / sum(p.values()) for p in phases[name])
        results[name] = {"cpu_s": timing.cpu, "wall_s": timing.wall, "phase_cpu_s": phase_cpu,
                         "splat_share": splat_share}
        rows.append([name, f"{timing.cpu_median:.1f}", f"{timing.wall_median:.1f}",
                     *(f"{phase_cpu[phase]:.2f}" for phase in PHASES), f"{splat_share:.0%}"])
    base, plain = timings["supersample 2 (default)"], timings["supersample 1"]
    lines = header("nice taskset -c 0 .venv/bin/python benchmarks/imaging_synthetic.py"
                   + (" --quick" if args.quick else ""))
    lines += [
        f"{n_frames} frames of {size} x {size}, {n_grains} rice grains, thesis rice hopper "
        f"(10 mm outlet), 0.25 mm pixels, 50 frames/s; "
        f"{provenance['steps_per_grain_frame']:.2f} steps per grain and frame, warm-up "
        f"{provenance['warmup_s']:.1f} s of flow in {provenance['warmup_steps_per_grain']:.0f} "
        f"steps per grain; {repeats} interleaved rounds, medians; "
        "phases are CPU seconds.", "",
        markdown_table(["variant", "CPU s", "wall s", *PHASES, "splat / total CPU"], rows), "",
        f"CPU-time ratio supersample 2 / 1: {base.cpu_median / plain.cpu_median:.2f} "
        f"(wall {base.wall_median / plain.wall_median:.2f}).",
    ]
    if args.quick:
        lines.append("(--quick: a smoke run; the numbers mean nothing.)")
    out = OUT / "imaging_synthetic"
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(
        {"options": {**options, "shape": [size, size]}, "repeats": repeats, "results": results,
         "steps_per_grain_frame": provenance["steps_per_grain_frame"],
         "warmup_steps_per_grain": provenance["warmup_steps_per_grain"]}, indent=1))
    publish("\n".join(lines) + "\n", "imaging_synthetic/summary.md")


if __name__ == "__main__":
    main()
