"""What the compiled kernels cost a single solve: numba's import and the cached kernels' load,
against the numpy solve they replace, per compiled scheme, on the thesis grid and a small scene.

    taskset -c 0 nice .venv/bin/python benchmarks/kernel_load.py [--rounds 5]
    .venv/bin/python benchmarks/kernel_load.py --quick     # smoke: small scene, one round

Fresh processes (the numba cache written first, so they only load it), alternating the numpy
and the compiled path, one process per (scene, scheme, path) and round.  Each imports
orientflow, builds the scene, then on the compiled path imports numba (timed) and solves:

- Nadler's first compiled solve (timed: the cached kernels' load and one march), then
  ``--repeats`` more of Nadler and of linear-zeta (the fused whole-march loop, steady);
- a law without a compiled form (a subclass of linear-zeta that computes in Python, as a
  plugin law does): its first compiled solve loads the stage kernels the stepwise march
  calls (numba already imported, the fused loop loaded, as after a fit), then steady solves.

The compiled process also times numba's own set-up (its target context's first refresh, which
a first compile or cache load does once per process) apart from the kernels' load.  The numpy
path's process solves the same, first solve and steady ones.  From the CPU medians
(``process_time``; wall beside): a single solve in a process without numba costs ``numba
import + numba set-up + first compiled`` against ``first numpy``; once numba and the kernels
are loaded (after a fit), a further single solve costs ``steady compiled`` against ``steady
numpy``; the stage-kernel load is what a plugin law's first compiled solve adds after a fit.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile

from _common import header, markdown_table, quick_argument

SCHEMES = ("semi_lagrangian", "explicit")
SCENES = {"thesis": "of.kinematic_hopper()",
          "small": "of.kinematic_hopper(nx=20, ny=25, spacing=6.9)"}

CHILD = """
import json, statistics, sys, time
cpu, wall = time.process_time, time.perf_counter
import orientflow as of
scene = {scene}
scheme, path, repeats = {scheme!r}, {path!r}, {repeats!r}
compiled = path == "compiled"
out = {{}}

def timed(key, function):
    start_cpu, start = cpu(), wall()
    function()
    out.setdefault(key, []).append((cpu() - start_cpu, wall() - start))

class Plain(of.LinearZeta):  # no compiled form: the stepwise march, as a plugin law
    def compute(self, inputs):
        return super().compute(inputs)

def solve(law):
    return lambda: of.solve(scene, law, scheme, on_failure="mask", compiled=compiled)

def numba_set_up():
    # What numba's first compile or cache load does once per process (caching.py's
    # load_overload: target_context.refresh()); it imports scipy.linalg for numba's BLAS check.
    from numba.core.registry import cpu_target
    cpu_target.target_context.refresh()

if compiled:
    timed("numba import", lambda: __import__("numba"))
    timed("numba set-up", numba_set_up)
    out["scipy.linalg"] = [[float("scipy.linalg" in sys.modules)] * 2]
timed("first Nadler", solve(of.Nadler()))
for _ in range(repeats):
    timed("steady Nadler", solve(of.Nadler()))
    timed("steady LinearZeta", solve(of.LinearZeta()))
timed("first plugin-like", solve(Plain()))
for _ in range(repeats):
    timed("steady plugin-like", solve(Plain()))
print(json.dumps({{key: [statistics.median(c for c, _ in v), statistics.median(w for _, w in v)]
                  for key, v in out.items()}}))
"""


def child(scene: str, scheme: str, path: str, repeats: int) -> dict[str, list[float]]:
    """``{phase: [CPU s, wall s]}`` of one fresh process."""
    script = CHILD.format(scene=SCENES[scene], scheme=scheme, path=path, repeats=repeats)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          cwd=tempfile.gettempdir())
    if done.returncode != 0:
        raise RuntimeError(f"the timing process failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5, help="processes per case")
    parser.add_argument("--repeats", type=int, default=5, help="steady solves per law")
    quick_argument(parser)
    args = parser.parse_args()
    rounds, repeats = (1, 1) if args.quick else (args.rounds, args.repeats)
    scenes, schemes = (("small",), SCHEMES[:1]) if args.quick else (tuple(SCENES), SCHEMES)
    # Write (or check) the numba cache first: the timed processes only load it.
    for scheme in schemes:
        child(scenes[0], scheme, "compiled", 0)
    runs: dict[tuple[str, str, str], list[dict[str, list[float]]]] = {}
    for round_ in range(rounds):
        for scene in scenes:
            for scheme in schemes:
                for path in ("numpy", "compiled") if round_ % 2 == 0 else ("compiled", "numpy"):
                    runs.setdefault((scene, scheme, path), []).append(
                        child(scene, scheme, path, repeats))
        print(f"round {round_ + 1}/{rounds} done", file=sys.stderr, flush=True)

    def median(case, phase, kind=0):
        return statistics.median(run[phase][kind] for run in runs[case])

    rows = []
    for scene in scenes:
        for scheme in schemes:
            numpy_case, compiled_case = (scene, scheme, "numpy"), (scene, scheme, "compiled")
            numba_import = median(compiled_case, "numba import")
            numba_set_up = median(compiled_case, "numba set-up")
            first = median(compiled_case, "first Nadler")
            load = first - median(compiled_case, "steady Nadler")
            stage_load = (median(compiled_case, "first plugin-like")
                          - median(compiled_case, "steady plugin-like"))
            single = numba_import + numba_set_up + first
            numpy_first = median(numpy_case, "first Nadler")
            cells = [f"{scene} {scheme}", f"{1e3 * numba_import:.0f}",
                     f"{1e3 * numba_set_up:.0f}", f"{1e3 * load:.0f}",
                     f"{1e3 * single:.0f}", f"{1e3 * numpy_first:.0f}",
                     f"{single / numpy_first:.2f}"]
            for law in ("Nadler", "LinearZeta", "plugin-like"):
                steady = median(compiled_case, f"steady {law}")
                numpy_steady = median(numpy_case, f"steady {law}")
                cells.append(f"{1e3 * steady:.1f} / {1e3 * numpy_steady:.1f} "
                             f"({steady / numpy_steady:.2f})")
            cells.append(f"{1e3 * stage_load:.0f}")
            rows.append(cells)
    command = f".venv/bin/python benchmarks/kernel_load.py {' '.join(sys.argv[1:])}"
    print("\n".join(header(command)))
    print(markdown_table(
        ["scene, scheme", "numba import ms", "numba set-up ms", "kernel load ms",
         "single solve compiled ms (import + set-up + first)", "single solve numpy ms",
         "compiled / numpy, single", "Nadler after a fit: compiled / numpy ms (ratio)",
         "linear-zeta after a fit", "plugin-like law after a fit",
         "stage-kernel load after a fit ms"], rows))
    print(f"\nCPU medians of {rounds} processes per case ({repeats} steady solves per law and "
          "process); numba set-up: its target context's first refresh (once per process, at the "
          "first compile or cache load); kernel load = first compiled Nadler solve - steady one.")
    imported = all(run["scipy.linalg"][0] for case, group in runs.items()
                   if case[2] == "compiled" for run in group)
    print(f"scipy.linalg imported by numba's set-up in every compiled process: {imported}.")
    walls = {case: median(case, "first Nadler", 1) / median(case, "first Nadler")
             for case in runs}
    print(f"Wall / CPU of the first solve: {min(walls.values()):.2f}-"
          f"{max(walls.values()):.2f} (the machine's load).")


if __name__ == "__main__":
    main()
