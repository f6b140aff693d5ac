"""Packaged SYNTHETIC scenes: load and generation time, and how far each law is from the truth.

For every packaged scene: the time to load it, the time to regenerate it, the E_A that the
measurement noise alone causes (noisy against noise-free truth measurement), and E_A / Err of
the Nadler law, the linear-zeta law at Table 4.1 and the truth law itself solved on the
thesis grid with the implicit scheme (the truth's own E_A is the noise plus the discretisation
difference of grid and scheme).  Prints a markdown table for docs/benchmarks.md.

    taskset -c 0 .venv/bin/python benchmarks/packaged_scenes.py
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

import orientflow as of
from orientflow.projections import to_symmetry_axis, visual_form
from orientflow.scenes import PACKAGED_SCENES, generate


def best_of(function, repeats: int = 5) -> tuple[float, object]:
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - start)
    return min(times), result


def noise_only_e_a(name: str, scene: of.Scene) -> float:
    grain_key, outlet_width, seed = generate.SCENE_SPECS[name]
    clean = generate.synthesize(generate.GRAINS[grain_key], outlet_width,
                                truth=of.LinearZeta(**generate.TRUTH_PARAMETERS), seed=seed,
                                noise_sigma=0.0, name=name)
    window = scene.window_mask()

    def as_T(s: of.Scene) -> np.ndarray:
        return visual_form(to_symmetry_axis(s.measurement[window], s.r_g,
                                            s.measurement_convention))

    T_noisy, T_clean = as_T(scene), as_T(clean)
    return float(np.mean(np.linalg.norm(T_noisy - T_clean, axis=(1, 2))
                         / np.linalg.norm(T_noisy, axis=(1, 2))))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="smoke run: the first scene only (the numbers mean nothing)")
    args = parser.parse_args()
    laws = {"Nadler": of.Nadler(), "linear-zeta T4.1": of.LinearZeta(),
            "truth law": of.LinearZeta(**generate.TRUTH_PARAMETERS)}
    print(f"machine: {platform.processor() or platform.machine()}, python "
          f"{platform.python_version()}, numpy {np.__version__}\n")
    header = ["scene", "load ms", "generate s", "E_A noise only"]
    header += [f"E_A {law}" for law in laws] + [f"Err {law}" for law in laws]
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for name in PACKAGED_SCENES[:1] if args.quick else PACKAGED_SCENES:
        load_time, scene = best_of(lambda name=name: of.load_scene(name))
        generate_time, _ = best_of(lambda name=name: generate.packaged(name), repeats=1)
        e_a, err = [], []
        for law in laws.values():
            scores = of.score(of.solve(scene, law, "implicit"), scene)
            e_a.append(f"{100 * scores.e_a:.2f} %")
            err.append(f"{scores.err:.1f}")
        row = [name, f"{1000 * load_time:.1f}", f"{generate_time:.2f}",
               f"{100 * noise_only_e_a(name, scene):.2f} %", *e_a, *err]
        print("| " + " | ".join(row) + " |")
    print("\nSYNTHETIC scenes: the truth is the linear-zeta law with "
          f"{generate.TRUTH_PARAMETERS}, Crank-Nicolson on a grid refined x2, noise sigma "
          f"{generate.NOISE_SIGMA}; E_A and Err over the thesis window (3286 nodes), implicit "
          "scheme on the thesis grid. No conclusion about real grains follows.")


if __name__ == "__main__":
    main()
