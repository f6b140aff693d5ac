"""Core speed: one solve on the 78 x 119 thesis grid, compiled kernels against the numpy path.

Regenerates the "Core speed" table of docs/benchmarks.md:

    taskset -c 1 .venv/bin/python benchmarks/core_speed.py [--repeats 30] [--fsolve-repeats 3]
    taskset -c 0 .venv/bin/python benchmarks/core_speed.py --laws [--repeats 15]  # docs/speed.md
    taskset -c 0 .venv/bin/python benchmarks/core_speed.py --phases [--repeats 30]  # the same
    .venv/bin/python benchmarks/core_speed.py --quick      # smoke run, tiny grid

Every row is one ``orientflow.solve`` on ``orientflow.kinematic_hopper()`` (planar,
check=True, so the realisability check is timed too) for the app's default scheme (read from
``conf/``, so the benchmark follows the default) and every other fast scheme, Nadler and
linear-zeta.  Schemes with a compiled step are timed twice, compiled and with the numpy path
(``orientflow.schemes.kernels.forced``), in the same rounds; the others run as a single
solve does by default.  Within a law every
variant runs round-robin (one call of each per round, ``_common.interleaved``), so a slow
phase of the machine hits all alike; the tables give CPU-time (``process_time``) and
wall-time medians, and the ratios are of medians measured in this one run.
``implicit_fsolve`` runs in the same rounds, fewer times.  The compile cost is measured in
fresh processes: with an empty numba cache (compile) and again with the cache it wrote
(load).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import (
    default_scheme,
    interleaved,
    machine,
    markdown_table,
    quick_argument,
    ratio,
    stamp,
)

import orientflow as of
from orientflow.schemes import kernels, make_scheme

FAST_SCHEMES = ("explicit", "heun", "implicit", "crank_nicolson", "implicit_linear",
                "crank_nicolson_linear", "semi_lagrangian")
ROOT = Path(__file__).resolve().parents[1]


def path(function, use_kernels: bool):
    """``function`` run with the compiled kernels on (every march) or off."""
    def call():
        with kernels.forced(use_kernels):
            return function()
    return call


def compile_cost() -> dict[str, float]:
    """CPU seconds of the first compiled solves (Nadler, then linear-zeta: the fused and the
    stepwise march) per compiled scheme in a fresh process: with an empty cache
    (``compile``) and with the cache the first process wrote (``load``).  The first scheme's
    figure includes importing numba and the kernels both schemes share."""
    script = (
        "import json, time, orientflow as of\n"
        "scene = of.kinematic_hopper(nx=20, ny=25, spacing=6.9)\n"
        "out = {}\n"
        "for name in ('explicit', 'semi_lagrangian'):\n"
        "    start = time.process_time()\n"
        "    of.solve(scene, of.Nadler(), name, on_failure='mask', compiled=True)\n"
        "    of.solve(scene, of.LinearZeta(), name, on_failure='mask', compiled=True)\n"
        "    out[name] = time.process_time() - start\n"
        "print(json.dumps(out))\n")
    result = {}
    with tempfile.TemporaryDirectory() as cache:
        environment = {**os.environ, "NUMBA_CACHE_DIR": cache}
        for phase in ("compile", "load"):
            done = subprocess.run([sys.executable, "-c", script], env=environment,
                                  capture_output=True, text=True, check=True)
            for name, seconds in json.loads(done.stdout).items():
                result[f"{name} {phase}"] = seconds
    return result


LOAD_SCRIPT = """
import os, sys, time
start = time.process_time()
import orientflow as of
from orientflow.schemes import kernels
scene = of.kinematic_hopper()
law = getattr(of, sys.argv[1])()
imported = time.process_time()
for _ in range(int(sys.argv[3])):
    of.solve(scene, law, on_failure="mask", compiled=sys.argv[2] == "compiled")
print(imported - start, time.process_time() - imported, "numba" in sys.modules)
"""


def load_cost(rounds: int) -> list[str]:
    """What a single solve would pay for the kernels: fresh processes (the numba cache warm),
    alternating, each importing orientflow and then solving the thesis grid 1 or 11 times on
    the numpy path or compiled; medians of the solve phase's CPU seconds.  The one-solve
    difference is the load (numba's import and the kernels of one scheme) net of the march
    it saves; the slopes give the saving per solve, so their ratio is the break-even."""
    # Compile (or check) the kernels first, so the timed processes only load them.
    subprocess.run([sys.executable, "-c", LOAD_SCRIPT, "Nadler", "compiled", "1"], check=True,
                   capture_output=True)
    lines = []
    for law in ("Nadler", "LinearZeta"):
        cases = [(path, n) for path in ("numpy", "compiled") for n in (1, 11)]
        seconds: dict[tuple[str, int], list[float]] = {case: [] for case in cases}
        for _ in range(rounds):
            for path, n in cases:
                done = subprocess.run([sys.executable, "-c", LOAD_SCRIPT, law, path, str(n)],
                                      check=True, capture_output=True, text=True)
                seconds[(path, n)].append(float(done.stdout.split()[1]))
        median = {case: float(np.median(values)) for case, values in seconds.items()}
        numpy_slope = (median[("numpy", 11)] - median[("numpy", 1)]) / 10
        compiled_slope = (median[("compiled", 11)] - median[("compiled", 1)]) / 10
        load = median[("compiled", 1)] - compiled_slope  # the first compiled solve's extra
        saving = numpy_slope - compiled_slope
        lines.append(
            f"- {law}: one solve {1e3 * median[('numpy', 1)]:.0f} ms numpy, "
            f"{1e3 * median[('compiled', 1)]:.0f} ms compiled (numba import and kernel load "
            f"included); per further solve {1e3 * numpy_slope:.1f} ms numpy, "
            f"{1e3 * compiled_slope:.1f} ms compiled; load {load:.2f} s, repaid after "
            f"{load / saving:.1f} thesis-grid solves ({load / saving * scene_work():.0f} "
            f"node-steps); {rounds} alternating processes per case, CPU medians")
    return lines


def law_variants(scene: of.Scene) -> dict[str, dict[str, object]]:
    """The shipped laws, each solved by the default scheme compiled and on the numpy path,
    and by the yardstick: the explicit scheme on the numpy path (a naive march)."""
    label, options = default_scheme()
    options = dict(options)
    default = make_scheme(options.pop("scheme"), **options)
    laws = {"Nadler": of.Nadler(), "LinearZeta": of.LinearZeta(),
            "FlowType": of.FlowType(lam_b=0.5, lam_f=0.3, psi_f=0.2),
            "Spline": of.Spline(lam0=2.0, lam2=1.1, psi3=0.3)}
    variants: dict[str, dict[str, object]] = {}
    for name, law in laws.items():
        variants[name] = {
            f"{label} compiled": path(lambda law=law: of.solve(scene, law, default,
                                                               on_failure="mask"), True),
            f"{label} [numpy]": path(lambda law=law: of.solve(scene, law, default,
                                                              on_failure="mask"), False),
            "explicit [numpy] (yardstick)": path(lambda law=law: of.solve(
                scene, law, "explicit", on_failure="mask"), False)}
    return variants


def law_ratios(scene: of.Scene, repeats: int, warm_up: bool = True
               ) -> tuple[list[list], list[str]]:
    """Every law's variants (:func:`law_variants`) interleaved in one process: table rows
    and the ratios of CPU-time medians (wall beside): compiled / yardstick, and each law's
    compiled march over Nadler's."""
    variants = law_variants(scene)
    functions = {f"{law}: {label}": function for law, group in variants.items()
                 for label, function in group.items()}
    timings = interleaved(functions, repeats, warm_up)  # type: ignore[arg-type]
    rows, lines = [], []
    compiled_label = next(iter(variants["Nadler"]))
    for law, group in variants.items():
        labels = [f"{law}: {label}" for label in group]
        compiled, numpy_path, yardstick = (timings[label] for label in labels)
        for label in labels:
            timing = timings[label]
            rows.append([law, label.split(": ", 1)[1], f"{1e3 * timing.cpu_median:.2f}",
                         f"{1e3 * timing.wall_median:.2f}", timing.repeats])
        cpu, wall = ratio(compiled, yardstick)
        over_nadler = ratio(compiled, timings[f"Nadler: {compiled_label}"])
        difference = np.abs(compiled.result.A - numpy_path.result.A)
        lines.append(f"- {law}: compiled / yardstick {cpu:.3f} (CPU), {wall:.3f} (wall); "
                     f"compiled / Nadler compiled {over_nadler[0]:.2f} (CPU), "
                     f"{over_nadler[1]:.2f} (wall); max |A compiled - A numpy| "
                     f"{np.nanmax(difference):.1e}")
    return rows, lines


def scene_work() -> int:
    """Node-steps of one solve of ``kinematic_hopper()`` (nodes per row x steps)."""
    ny, nx = of.kinematic_hopper().shape
    return nx * (ny - 1)


def print_law_ratios(args: argparse.Namespace) -> None:
    """The ``--laws`` table (see :func:`law_ratios`)."""
    # The quick run (the smoke test) times one untimed-before call of each variant: its
    # numbers mean nothing, it only shows every variant runs.
    repeats = 1 if args.quick else args.repeats
    scene = (of.kinematic_hopper(nx=20, ny=25, spacing=6.9) if args.quick
             else of.kinematic_hopper())
    rows, lines = law_ratios(scene, repeats, warm_up=not args.quick)
    ny, nx = scene.shape
    affinity = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    pinning = f"taskset -c {','.join(map(str, affinity))} " if len(affinity) == 1 else ""
    print(f"Command: `{pinning}.venv/bin/python benchmarks/core_speed.py --laws "
          + ("--quick" if args.quick else f"--repeats {repeats}") + "`  ")
    print(f"Machine: {machine()}  \nDate: {stamp()}\n")
    print(f"One `orientflow.solve` on `kinematic_hopper()` ({nx} x {ny} nodes, planar, "
          "check=True, on_failure='mask') per call, every variant of every law in the same "
          "interleaved rounds; ms per solve.\n")
    print(markdown_table(["law", "variant", "CPU median ms", "wall median ms", "repeats"],
                         rows))
    print()
    print("\n".join(lines))


def phase_split(scene: of.Scene, repeats: int) -> list[str]:
    """CPU per compiled Nadler solve of ``scene`` (default scheme) and of its phases: the
    set-up (``numpy_march.set_up``), the one ``march_rows`` call and ``finish``, summed by
    timers put around those functions for ``repeats`` solves after a warm-up solve."""
    from orientflow.schemes import compiled_march, march
    from orientflow.schemes.kernels import march as kernels_march

    spent: dict[str, float] = {}
    targets = [(march, "set_up"), (kernels_march, "march_rows"), (compiled_march, "finish")]
    originals = [getattr(module, name) for module, name in targets]

    def timed(name, function):
        def call(*args, **kwargs):
            start = time.process_time()
            try:
                return function(*args, **kwargs)
            finally:
                spent[name] = spent.get(name, 0.0) + time.process_time() - start
        return call

    for (module, name), original in zip(targets, originals, strict=True):
        setattr(module, name, timed(name, original))
    try:
        with kernels.forced(True):
            of.solve(scene, of.Nadler(), on_failure="mask")
            spent.clear()
            start = time.process_time()
            for _ in range(repeats):
                of.solve(scene, of.Nadler(), on_failure="mask")
            total = time.process_time() - start
    finally:
        for (module, name), original in zip(targets, originals, strict=True):
            setattr(module, name, original)
    parts = ", ".join(f"{name} {1e3 * spent.get(name, 0.0) / repeats:.2f}"
                      for _, name in targets)
    return [f"- Nadler compiled, CPU ms per solve ({repeats} solves): {1e3 * total / repeats:.2f}"
            f" in all; {parts}"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30, help="timed solves per variant")
    parser.add_argument("--fsolve-repeats", type=int, default=3, help="timed fsolve solves")
    parser.add_argument("--load", type=int, metavar="ROUNDS",
                        help="only measure the kernel-load cost of single solves, in ROUNDS "
                             "alternating fresh processes per case")
    parser.add_argument("--laws", action="store_true",
                        help="only the shipped laws: the default scheme compiled and numpy "
                             "against the naive explicit numpy march, in one process")
    parser.add_argument("--phases", action="store_true",
                        help="only where a compiled Nadler solve spends its CPU (set-up, "
                             "march_rows, finish)")
    quick_argument(parser)
    args = parser.parse_args()
    if args.laws:
        print_law_ratios(args)
        return
    if args.phases:
        scene = (of.kinematic_hopper(nx=20, ny=25, spacing=6.9) if args.quick
                 else of.kinematic_hopper())
        repeats = 2 if args.quick else args.repeats
        print(f"Command: `.venv/bin/python benchmarks/core_speed.py --phases --repeats "
              f"{repeats}`  \nMachine: {machine()}  \nDate: {stamp()}\n")
        print("\n".join(phase_split(scene, repeats)))
        return
    if args.load:
        print(f"Command: `.venv/bin/python benchmarks/core_speed.py --load {args.load}`  ")
        print(f"Machine: {machine()}  \nDate: {stamp()}\n")
        print("\n".join(load_cost(args.load)))
        return
    if args.quick:
        args.repeats, args.fsolve_repeats = 2, 1
    scene = (of.kinematic_hopper(nx=20, ny=25, spacing=6.9) if args.quick
             else of.kinematic_hopper())
    ny, nx = scene.shape
    default_label, default_options = default_scheme()
    default_options = dict(default_options)
    default = make_scheme(default_options.pop("scheme"), **default_options)
    rows, summary = [], []
    compiled_available = kernels.enabled()
    for law in (of.Nadler(), of.LinearZeta()):
        # on_failure="mask": the explicit schemes return non-realisable nodes on this scene,
        # which the driver masks (and times) instead of stopping.
        variants = {f"default: {default_label}": lambda law=law: of.solve(
            scene, law, default, on_failure="mask")}
        for name in FAST_SCHEMES:
            variants[name] = lambda law=law, name=name: of.solve(scene, law, name,
                                                                 on_failure="mask")
        variants["implicit_fsolve"] = lambda law=law: of.solve(scene, law, "implicit_fsolve",
                                                               on_failure="mask")
        for label in list(variants):
            scheme = default if label.startswith("default") else of.SCHEMES[label]()
            if compiled_available and scheme.compiled_step() is not None:
                variants[f"{label} [numpy]"] = path(variants[label], False)
                variants[label] = path(variants[label], True)
        repeats = {label: args.fsolve_repeats if label == "implicit_fsolve" else args.repeats
                   for label in variants}
        timings = interleaved(variants, repeats)
        for label, timing in timings.items():
            d = timing.result.diagnostics
            per_row = d.newton_iterations / (ny - 1) if d.newton_iterations else 0.0
            rows.append([law.name, label, f"{1e3 * timing.cpu_median:.2f}",
                         f"{1e3 * timing.wall_median:.2f}", f"{1e3 * timing.wall_min:.2f}",
                         timing.repeats, f"{per_row:.2f}", d.n_invalid,
                         d.realisability.n_failing])
        for label in timings:
            if label.endswith(" [numpy]"):
                fast = label.removesuffix(" [numpy]")
                cpu, wall = ratio(timings[label], timings[fast])
                difference = np.abs(timings[label].result.A - timings[fast].result.A).max()
                summary.append(f"- {law.name}, {fast}: numpy path / compiled = {cpu:.2f} "
                               f"(CPU-time medians), {wall:.2f} (wall); max |A difference| "
                               f"{difference:.1e}")
        cpu, wall = ratio(timings["implicit_fsolve"], timings["implicit"])
        summary.append(f"- {law.name}: implicit_fsolve / implicit = {cpu:.0f} (CPU), "
                       f"{wall:.0f} (wall)")
    # (Not in --quick: compiling every kernel from an empty cache takes a while.)
    costs = compile_cost() if compiled_available and not args.quick else {}

    affinity = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    pinning = f"taskset -c {','.join(map(str, affinity))} " if len(affinity) == 1 else ""
    print(f"Command: `{pinning}.venv/bin/python benchmarks/core_speed.py "
          + ("--quick" if args.quick else f"--repeats {args.repeats} --fsolve-repeats "
             f"{args.fsolve_repeats}") + "`  ")
    print(f"Machine: {machine()}  ")
    print(f"Date: {stamp()}; numba "
          + (f"{sys.modules['numba'].__version__}" if compiled_available else "not used")
          + "\n")
    print(f"One `orientflow.solve` on `kinematic_hopper()` ({nx} x {ny} nodes, planar, "
          "check=True, on_failure='mask'), ms per solve; `[numpy]` is the same scheme "
          "with the compiled kernels off. Iterations: Newton (fsolve: function "
          "evaluations; linearised: solves) per row.\n")
    print(markdown_table(["law", "scheme", "CPU median ms", "wall median ms", "wall min ms",
                          "repeats", "iterations/row", "invalid nodes", "non-realisable"],
                         rows))
    print()
    print("\n".join(summary))
    if costs:
        print("\nFirst compiled solves in a fresh process (20 x 25 grid, Nadler then "
              "linear-zeta), CPU s: "
              + ", ".join(f"{name} {seconds:.2f}" for name, seconds in costs.items())
              + " (compile: empty numba cache; load: the cache the first process wrote; the first "
              "scheme's figure includes importing numba and the shared kernels).")


if __name__ == "__main__":
    main()
