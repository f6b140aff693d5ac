"""Packaged SYNTHETIC scenes: load and generation time, and how far each law is from the truth.

For every packaged scene: the time to load it, the time to regenerate it, the E_A that the
measurement noise alone causes (noisy against noise-free truth measurement), and E_A / Err of
the Nadler law, the linear-zeta law at Table 4.1 and the truth law itself
(orientflow.synthetic.truth.SceneTruth), each solved as the app does by default: the app's
default scheme and gradient estimator on the noisy velocity, the inlet's out-of-plane
fraction estimated for that law.  The truth law's own E_A is the noise floor (measurement
noise, velocity noise, lift, grid and scheme).  Prints a markdown table for docs.

    taskset -c 0 .venv/bin/python benchmarks/packaged_scenes.py [--scheme NAME]
"""

from __future__ import annotations

import argparse
import platform

import numpy as np
from _common import quick_argument, timed

import orientflow as of
from orientflow.projections import to_symmetry_axis, visual_form
from orientflow.scenes import PACKAGED_SCENES
from orientflow.synthetic import generate


def noise_only_e_a(name: str, scene: of.Scene) -> float:
    clean = generate.validation_scene(scene)
    window = scene.window_mask()

    def as_T(s: of.Scene) -> np.ndarray:
        return visual_form(to_symmetry_axis(s.measurement[window], s.r_g,
                                            s.measurement_convention))

    T_noisy, T_clean = as_T(scene), as_T(clean)
    return float(np.mean(np.linalg.norm(T_noisy - T_clean, axis=(1, 2))
                         / np.linalg.norm(T_noisy, axis=(1, 2))))


def main(argv: list[str] | None = None) -> None:
    from orientflow.app import compose_config
    from orientflow.experiment.build import build_scheme, solve_options
    from orientflow.fitting.inlet import prepare_inlets
    from orientflow.synthetic.truth import SceneTruth

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scheme", default=None, help="default: the app's")
    quick_argument(parser)  # the first scene only
    parser.add_argument("names", nargs="*", default=list(PACKAGED_SCENES))
    args = parser.parse_args(argv)
    if args.quick:
        args.names = args.names[:1]
    cfg, choices = compose_config([])
    options = solve_options(cfg, build_scheme(cfg.scheme))
    if args.scheme:
        options["scheme"] = of.schemes.make_scheme(args.scheme)
    laws = {"Nadler": of.Nadler(), "linear-zeta T4.1": of.LinearZeta(),
            "truth law": SceneTruth(**generate.TRUTH_PARAMETERS)}
    print(f"machine: {platform.processor() or platform.machine()}, python "
          f"{platform.python_version()}, numpy {np.__version__}; scheme "
          f"{args.scheme or choices.get('scheme')}, gradient {cfg.gradient._target_}\n")
    header = ["scene", "load ms", "generate s", "E_A noise only"]
    header += [f"E_A {law} (f)" for law in laws] + [f"Err {law}" for law in laws]
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for name in args.names:
        _, load_time, scene = timed(lambda name=name: of.load_scene(name), repeats=5)
        _, generate_time, _ = timed(lambda name=name: generate.packaged(name), repeats=1)
        e_a, err = [], []
        for law in laws.values():
            prepared = prepare_inlets([scene], law, options, "fit")[0]
            scores = of.score(of.solve(prepared, law, **options), prepared)
            fraction = prepared.provenance["inlet_lift"]["fraction"]
            e_a.append(f"{100 * scores.e_a:.2f} % ({fraction:.2f})")
            err.append(f"{scores.err:.1f}")
        row = [name, f"{1000 * load_time:.1f}", f"{generate_time:.2f}",
               f"{100 * noise_only_e_a(name, scene):.2f} %", *e_a, *err]
        print("| " + " | ".join(row) + " |", flush=True)
    print(f"\nSYNTHETIC scenes (generator version {generate.GENERATOR_VERSION}): truth "
          f"SceneTruth {generate.TRUTH_PARAMETERS}, Crank-Nicolson on a grid refined x2 with "
          f"the clean velocity; measurement noise sigma {generate.NOISE_SIGMA} on Q11, Q12; "
          f"PIV-like velocity noise {100 * generate.VELOCITY_NOISE:g} % of max |v|; inlet "
          "lifted from the measured first row, f estimated per law (in brackets). E_A and "
          "Err over the thesis window. No conclusion about real grains follows.")


if __name__ == "__main__":
    main()
