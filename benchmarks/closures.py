"""Closures against the closure-free orientation distribution: homogeneous flows and hoppers.

Three markdown tables (docs/model.md, section on closures):

1. the distribution solver's convergence in the spherical-harmonic degree against the exact
   Jeffery ensemble (psi = 0, from isotropy);
2. each closure's max |A_closure - A_odf| in homogeneous flows (psi = 0 and psi > 0);
3. each closure's error against the distribution along streamlines of the packaged scenes
   and an analytic hopper: the moment equation with each closure and the distribution's
   equation are marched down the same streamlines (one integration, in y) from the inlet
   tensor's Bingham distribution, with the linear-zeta law at its default (Table 4.1)
   parameters. Packaged scenes are traced through their interpolated velocity and velocity
   gradient (bilinear, of the app's default gradient estimate); the analytic hopper through
   its exact field;
4. every scheme with each closure (``SolveOptions.closure``) on a linear flow, against the
   closed homogeneous solution: the error at 1, 2, 4 substeps and the observed order.

    nice taskset -c 0 .venv/bin/python benchmarks/closures.py [--quick]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _common import quick_argument

import orientflow as of
from orientflow.closures import CLOSURES
from orientflow.homogeneous import homogeneous, odf_solution
from orientflow.kinematics import kinematics_of
from orientflow.odf import SphericalHarmonics, jeffery_ensemble, streamline_march
from orientflow.schemes.numpy_march import march_velocity

SHEAR = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])  # du/dy = 1 /s
# Planar extension at the same |D'| = 0.707 /s as SHEAR, and at twice that.
EXTENSION = np.diag([0.5, -0.5, 0.0])
FLOWS = {"shear 1/s, lam 0.9": (SHEAR, 0.9), "extension 0.5/s, lam 0.634": (EXTENSION, 0.634),
         "extension 1/s, lam 0.634": (2 * EXTENSION, 0.634)}
TIMES = [0.5, 2.0, 6.0]


def convergence_table(degrees: list[int], quick: bool) -> list[str]:
    rows = ["| flow | degree | functions | t = 0.5 | t = 2 | t = 6 |", "|---|---|---|---|---|---|"]
    for name, (L, lam) in list(FLOWS.items())[:1 if quick else None]:
        exact = jeffery_ensemble(L, lam, TIMES, n_polar=400)
        for degree in degrees:
            A = odf_solution(L, lam, 0.0, TIMES, degree=degree)
            errors = np.abs(A - exact).max(axis=(1, 2))
            rows.append(f"| {name} | {degree} | {(degree + 1) * (degree + 2) // 2} | "
                        + " | ".join(f"{e:.1e}" for e in errors) + " |")
    return rows


def homogeneous_table(degree: int, fixed_law, quick: bool) -> list[str]:
    # (flow, psi, end time): the distribution at extension 1/s is resolved to t = 2 only.
    cases = [(name, 0.0, 6.0) for name in FLOWS]
    cases[2] = (cases[2][0], 0.0, 2.0)
    cases += [("shear 1/s, lam 0.9", 0.1, 6.0), ("extension 0.5/s, lam 0.634", 0.1, 6.0)]
    if quick:
        cases = cases[:1]
    header = "| flow | psi | t | " + " | ".join(CLOSURES) + " | odf: degree vs degree - 8 |"
    rows = [header, "|" + "---|" * (len(CLOSURES) + 4)]
    for name, psi, end in cases:
        L, lam = FLOWS[name]
        t = np.linspace(0.0, end, 25)
        A_odf = odf_solution(L, lam, psi, t, degree=degree)
        coarse = odf_solution(L, lam, psi, t, degree=degree - 8)
        law = fixed_law(lam, psi)
        errors = [np.abs(homogeneous(of.tensors.ISOTROPIC, L, law, 0.5, t, closure=closure)
                         - A_odf).max() for closure in CLOSURES]
        rows.append(f"| {name} | {psi:g} | [0, {end:g}] | "
                    + " | ".join(f"{e:.3f}" if e >= 1e-3 else f"{e:.1e}" for e in errors)
                    + f" | {np.abs(A_odf - coarse).max():.1e} |")
    return rows


def exact_table(fixed_law, quick: bool) -> list[str]:
    """Each closure against the exact Jeffery ensemble (psi 0), where the distribution
    solver is not needed (and at extension 1/s, t > 2, not resolved)."""
    # --quick: t = 2, 4, 6 (the exact ensemble's cost grows with the number of times).
    t = np.linspace(0.0, 6.0, 4 if quick else 13)[1:]
    rows = ["| flow | t | " + " | ".join(CLOSURES) + " |", "|" + "---|" * (len(CLOSURES) + 2)]
    for name, (L, lam) in list(FLOWS.items())[:1 if quick else None]:
        exact = jeffery_ensemble(L, lam, t, n_polar=400)
        errors = [np.abs(homogeneous(of.tensors.ISOTROPIC, L, fixed_law(lam, 0.0), 0.5, t,
                                     closure=closure) - exact).max() for closure in CLOSURES]
        rows.append(f"| {name} | (0, 6] | "
                    + " | ".join(f"{e:.3f}" if e >= 1e-3 else f"{e:.1e}" for e in errors)
                    + " |")
    return rows


def scene_field(scene: of.Scene):
    """Bilinear interpolation of the scene's velocity and velocity gradient (the app's
    default gradient estimate), clamped to the grid: ``(x, y) -> (u, v, L)``."""
    kinematics = kinematics_of(scene)
    u = scene.u if kinematics.u is None else kinematics.u
    v = scene.v if kinematics.v is None else kinematics.v
    values = np.concatenate([u[..., None], v[..., None], kinematics.L.reshape(*u.shape, 9)],
                            axis=-1)  # (ny, nx, 11)
    ny, nx = u.shape

    def field(x, y):
        column = np.clip((np.asarray(x) - scene.x[0]) / scene.dx, 0.0, nx - 1.0)
        row = np.clip((np.asarray(y) - scene.y[0]) / scene.dy, 0.0, ny - 1.0)
        i, j = np.minimum(row.astype(int), ny - 2), np.minimum(column.astype(int), nx - 2)
        fy, fx = (row - i)[..., None], (column - j)[..., None]
        out = ((1 - fy) * ((1 - fx) * values[i, j] + fx * values[i, j + 1])
               + fy * ((1 - fx) * values[i + 1, j] + fx * values[i + 1, j + 1]))
        return out[..., 0], out[..., 1], out[..., 2:].reshape(*out.shape[:-1], 3, 3)

    return field


def analytic_field(scene: of.Scene):
    from orientflow.reference import _analytic_field  # the exact field of an analytic scene

    return _analytic_field(scene).velocity


def hopper_rows(name: str, scene: of.Scene, field, n_lines: int, degrees: tuple[int, int],
                law: of.Law, fixed_step: float = 0.1) -> tuple[list[str], float]:
    """One row of Table 3; ``fixed_step`` (mm) is ORF's Runge-Kutta step (ORF is not
    smooth: :data:`orientflow.odf.NOT_SMOOTH`; 0.1 mm agrees with the adaptive march to about
    1e-5 in A on rice_10mm, where that one finishes)."""
    # Streamlines from the central 60 % of the inlet, down to the last row.
    columns = np.linspace(0.2, 0.8, n_lines) * (scene.x.size - 1)
    x0 = np.interp(columns, np.arange(scene.x.size), scene.x)
    A0 = np.stack([np.array([np.interp(x, scene.x, scene.A_inlet[:, i, j]) for i in range(3)
                             for j in range(3)]).reshape(3, 3) for x in x0])
    y = scene.y
    # Streamlines stop where the march's nodes are stagnant (the same threshold).
    stop = march_velocity(scene, kinematics_of(scene), of.SolveOptions())[2]
    started = time.process_time()
    fine = streamline_march(field, x0, y, A0, law, scene.r_g, CLOSURES,
                            basis=SphericalHarmonics(degrees[1]), v_min=stop,
                            fixed_step=fixed_step)
    coarse = streamline_march(field, x0, y, A0, law, scene.r_g, {},
                              basis=SphericalHarmonics(degrees[0]), v_min=stop)
    cpu = time.process_time() - started
    reference = fine.A["odf"]
    flowing = ~fine.stopped  # (m, S): stations before a streamline stopped
    odf_change = np.abs(coarse.A["odf"] - reference).max(axis=(-2, -1))[flowing].max()
    cells = []
    for closure in CLOSURES:
        error = np.where(flowing, np.abs(fine.A[closure] - reference).max(axis=(-2, -1)),
                         np.nan)  # (m, S)
        row, line = np.unravel_index(np.nanargmax(error), error.shape)
        cells.append(f"{np.nanmean(error):.3f} / {np.nanmax(error):.3f} "
                     f"(y {y[row]:.0f}, x {fine.x[row, line]:.0f})")
    slow = int(fine.slow.sum())
    return ([f"| {name} | {n_lines}{f' ({slow} stop)' if slow else ''} | "
             + " | ".join(cells) + f" | {odf_change:.1e} |"], cpu)


LINEAR_FLOW_L = np.array([[0.05, 0.1, 0.0], [-0.02, -0.05, 0.0], [0.0, 0.0, 0.0]])


def _linear_flow_velocity(x, y):
    return 0.05 * (x - 20.0) + 0.1 * y, 3.5 - 0.02 * (x - 20.0) - 0.05 * y


def scheme_table(law, quick: bool) -> list[str]:
    """Each scheme with each closure on a linear flow (constant L, uniform planar inlet),
    against the closed homogeneous solution at the end of one streamline: the error at 1,
    2 and 4 substeps and the observed order."""
    from scipy.integrate import solve_ivp

    nx, ny = 41, 21
    x, y = np.arange(nx) * 1.0, np.linspace(0.0, 20.0, ny)
    u, v = _linear_flow_velocity(*np.meshgrid(x, y))
    A0 = np.array([[0.5, 0.1, 0.0], [0.1, 0.3, 0.0], [0.0, 0.0, 0.2]])
    scene = of.Scene(x=x, y=y, u=u, v=v, r_g=0.5, A_inlet=np.broadcast_to(A0, (nx, 3, 3)),
                     name="linear_flow", grad_exact=np.broadcast_to(LINEAR_FLOW_L,
                                                                    (ny, nx, 3, 3)))
    column = 30
    back = solve_ivp(lambda t, p: -np.array(_linear_flow_velocity(*p)), (0.0, 100.0),
                     [x[column], y[-1]], events=lambda t, p: p[1], rtol=1e-12, atol=1e-12)
    times = np.array([0.0, back.t_events[0][0]])
    closures = ["quadratic", "ibof"] if quick else ["quadratic", "hybrid", "ibof", "orf"]
    schemes = ["semi_lagrangian", "crank_nicolson"] if quick else list(of.SCHEMES)
    rows = ["| closure | effect on A | scheme | error, 1 / 2 / 4 substeps | order |",
            "|---|---|---|---|---|"]
    for closure in closures:
        exact = homogeneous(A0, LINEAR_FLOW_L, law, 0.5, times, closure=closure)[-1]
        effect = np.abs(exact - homogeneous(A0, LINEAR_FLOW_L, law, 0.5, times)[-1]).max()
        for scheme in schemes:
            errors = [np.abs(of.solve(scene, law, scheme, substeps=k, exact_gradient=True,
                                      closure=closure, compiled=False).A[-1, column]
                             - exact).max() for k in (1, 2, 4)]
            rows.append(f"| {closure} | {effect:.3f} | {scheme} | "
                        + " / ".join(f"{e:.1e}" for e in errors)
                        + f" | {np.log2(errors[1] / errors[2]):.2f} |")
    return rows


def cost_table(rounds: int) -> list[str]:
    """CPU of one semi-Lagrangian solve of rice_10mm (linear-zeta at Table 4.1) per closure,
    compiled (quadratic only: the kernels have no other closure) and numpy, interleaved
    rounds after a warm-up, medians; the ratio to the numpy quadratic solve."""
    import statistics

    from orientflow.scenes.io import load_scene

    scene, law = load_scene("rice_10mm"), of.LinearZeta()
    configs = [("quadratic", True), ("quadratic", False), ("hybrid", False), ("ibof", False)]
    cpu: dict[tuple[str, bool], list[float]] = {config: [] for config in configs}
    for closure, compiled in configs:  # warm-up: the kernels' load, first-call caches
        of.solve(scene, law, "semi_lagrangian", closure=closure, compiled=compiled)
    for _ in range(rounds):
        for closure, compiled in configs:
            started = time.process_time()
            of.solve(scene, law, "semi_lagrangian", closure=closure, compiled=compiled)
            cpu[(closure, compiled)].append(time.process_time() - started)
    base = statistics.median(cpu[("quadratic", False)])
    rows = ["| closure | march | CPU (s) | / numpy quadratic |", "|---|---|---|---|"]
    for (closure, compiled), times in cpu.items():
        median = statistics.median(times)
        rows.append(f"| {closure} | {'compiled' if compiled else 'numpy'} | {median:.3f} | "
                    f"{median / base:.2f} |")
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    quick_argument(parser)  # degrees 8/16, one scene, 3 streamlines
    parser.add_argument("--lines", type=int, default=5, help="streamlines per scene")
    parser.add_argument("--part", choices=("all", "homogeneous", "schemes", "hopper", "cost"),
                        default="all",
                        help="which tables (homogeneous: 1 and 2; schemes: 4; hopper: 3; "
                             "cost: a closed solve's CPU, not part of all)")
    parser.add_argument("--rounds", type=int, default=3, help="--part cost: rounds")
    parser.add_argument("--scenes", nargs="*", default=None,
                        help="table 3's scenes (default: the analytic hopper and every "
                             "packaged scene)")
    args = parser.parse_args(argv)
    from orientflow.scenes.io import ALL_PACKAGED_SCENES, load_scene

    class FixedLaw(of.Law):
        """Constant (lam, psi)."""

        parameters = {"lam": of.laws.Parameter(0.5, -1.0, 1.0),
                      "psi": of.laws.Parameter(0.0, 0.0, 10.0)}
        inputs = ("r_g",)

        def compute(self, x):
            return np.asarray(self.values["lam"]), np.asarray(self.values["psi"])

    def fixed_law(lam, psi):
        return FixedLaw(lam=lam, psi=psi)

    if args.part == "cost":
        print("Solve cost: rice_10mm, linear-zeta, semi_lagrangian, median CPU of "
              f"{args.rounds} interleaved rounds\n")
        print("\n".join(cost_table(args.rounds)))
        return
    if args.quick:
        degrees, hopper_degrees, lines = [8, 16], (8, 12), 2
        scenes = {"analytic hopper": of.kinematic_hopper(ny=30)}
    else:
        degrees, hopper_degrees, lines = [8, 16, 24, 32, 40], (12, 16), args.lines
        names = ["analytic hopper", *ALL_PACKAGED_SCENES] if args.scenes is None else args.scenes
        scenes = {name: of.kinematic_hopper() if name == "analytic hopper" else load_scene(name)
                  for name in names}
    if args.part in ("all", "homogeneous"):
        print("Table 1: max |A_odf - A_exact| (psi 0, from isotropy)\n")
        print("\n".join(convergence_table(degrees, args.quick)), flush=True)
        print(f"\nTable 2: max over t of |A_closure - A_odf| (degree {degrees[-1]}; from "
              "isotropy)\n")
        print("\n".join(homogeneous_table(degrees[-1], fixed_law, args.quick)), flush=True)
        print("\nTable 2b: max over t of |A_closure - A_exact|, the exact Jeffery ensemble "
              "(psi 0, from isotropy)\n")
        print("\n".join(exact_table(fixed_law, args.quick)), flush=True)
    if args.part in ("all", "schemes"):
        print("\nTable 4: the schemes with each closure on a linear flow (lam 0.9, psi 0.05, "
              "r_g 0.5), max |A - A_exact| at the end of one streamline\n")
        print("\n".join(scheme_table(fixed_law(0.9, 0.05), args.quick)), flush=True)
    if args.part in ("homogeneous", "schemes"):
        return
    law = of.LinearZeta()
    print(f"\nTable 3: |A_closure - A_odf| along streamlines, mean / max (where, mm), "
          f"law linear-zeta {law.values}, odf degree {hopper_degrees[1]} from the inlet's "
          "Bingham distribution\n")
    print("| scene | streamlines | " + " | ".join(CLOSURES)
          + f" | odf: degree {hopper_degrees[0]} vs {hopper_degrees[1]} |")
    print("|" + "---|" * (len(CLOSURES) + 3))
    cpu_total = 0.0
    for name, scene in scenes.items():
        field = analytic_field(scene) if name == "analytic hopper" else scene_field(scene)
        # --quick: ORF's fixed step 1 mm (the quick hopper's rows are 7 mm apart).
        rows, cpu = hopper_rows(name, scene, field, lines, hopper_degrees, law,
                                fixed_step=1.0 if args.quick else 0.1)
        print("\n".join(rows), flush=True)
        cpu_total += cpu
    print(f"\n(the streamline marches took {cpu_total:.0f} s of CPU)")


if __name__ == "__main__":
    main()
