"""Axisymmetric scenes (issue 13): convergence orders, planar-vs-axisymmetric solve time, and
the hoop term's effect on orientation near the orifice.

    taskset -c 1 nice .venv/bin/python benchmarks/axisymmetric.py convergence
    taskset -c 1 nice .venv/bin/python benchmarks/axisymmetric.py timing --repeats 21
    nice .venv/bin/python benchmarks/axisymmetric.py figure
    nice .venv/bin/python benchmarks/axisymmetric.py packaged
    .venv/bin/python benchmarks/axisymmetric.py smoke        # tiny arguments, seconds

``convergence``: the default scheme (``semi_lagrangian``) on the analytic silo
(:func:`orientflow.kinematic_silo`) and conical hopper (:func:`orientflow.conical_hopper`),
each on a ladder of grids over the same region (spacing 3.424, 1.712, 0.856, 0.428 mm),
against the streamline reference (:mod:`orientflow.reference`) at the nodes of the coarsest
grid inside the analysis region; with the exact velocity gradient and with the finite
differences of the gridded velocity (the axis stencils included).  Observed order
``log2(e(h) / e(h/2))``.

``timing``: one solve of the thesis-size grid (78 x 119 nodes) with the default scheme, planar
(:func:`orientflow.kinematic_hopper`) and axisymmetric (:func:`orientflow.kinematic_silo`
with 78 columns from the axis), interleaved, medians of wall and CPU time.

``packaged``: E_A of the truth law and of Nadler on the packaged silos, as shipped (noisy
velocity, lifted inlet) and with the clean velocity and/or the truth's inlet instead.

``figure``: the silo's velocity field solved twice, with its hoop rate ``u/r`` (axisymmetric)
and without it (the same r-z field taken as planar, mirrored across the axis), near the
orifice; ``docs/figures/axisymmetric_hoop_effect.png``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from functools import partial
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _common  # noqa: E402

import orientflow as of  # noqa: E402
from orientflow.kinematics import kinematics_of  # noqa: E402
from orientflow.reference import reference_solution, solution_error  # noqa: E402

SCHEME = "semi_lagrangian"
FIGURE = Path(__file__).resolve().parents[1] / "docs" / "figures" / "axisymmetric_hoop_effect.png"
COARSE = 3.424  # mm, the coarsest spacing of the ladder


def _silo(level: int, coarse: float = COARSE, columns: int = 19, rows: int = 59) -> of.Scene:
    """The silo of radius ``columns * coarse`` (65.06 mm) refined ``2**level`` times."""
    k = 2**level
    return of.kinematic_silo(radius=columns * coarse, orifice_radius=5.0, B=2.0,
                             nx=columns * k + 1, ny=rows * k + 1, spacing=coarse / k,
                             height_above_orifice=1.712, window=None,
                             name=f"silo_h{coarse / k:g}")


def _cone(level: int, coarse: float = COARSE, columns: int = 19, rows: int = 59) -> of.Scene:
    k = 2**level
    return of.conical_hopper(half_angle_deg=30.0, outlet_radius=8.0, nx=columns * k + 1,
                             ny=rows * k + 1, spacing=coarse / k, window=None,
                             name=f"cone_h{coarse / k:g}")


def _region(scene: of.Scene, step: int) -> np.ndarray:
    """Reference nodes: every ``step``-th node (the coarse grid's) with r <= 27.4 mm, below
    the top 5 coarse rows and above the bottom 4 (the silo window of the packaged scenes)."""
    mask = np.zeros(scene.shape, bool)
    rows = np.arange(scene.shape[0])
    keep_rows = (rows % step == 0) & (rows >= 2 * step) & (rows <= scene.shape[0] - 1 - 4 * step)
    keep_cols = (np.arange(scene.shape[1]) % step == 0) & (scene.x <= 27.4 + 1e-9)
    mask[np.ix_(keep_rows, keep_cols)] = True
    return mask


def convergence(levels: int, law: of.Law, coarse: float, columns: int, rows: int,
                out: list[str]) -> None:
    cache = _common.OUT / "reference_cache"
    header = ["field", "gradient", "spacing (mm)", "nodes", "mean |A - A_ref|_F",
              "order", "max |A - A_ref|_F", "order", "solve (s)"]
    table = []
    for field, build in (("silo", _silo), ("cone", _cone)):
        finest = build(levels - 1, coarse, columns, rows)
        # Nodes of the coarsest grid, located on every grid of the ladder.
        step = 2 ** (levels - 1)
        nodes_finest = _region(finest, step)
        started = time.perf_counter()
        reference = reference_solution(finest, law, nodes=nodes_finest, cache_dir=cache,
                                       rtol=1e-10, atol=1e-12)
        print(f"{field}: {reference.summary()} in {time.perf_counter() - started:.1f} s",
              file=sys.stderr)
        for exact in (True, False):
            previous = None
            for level in range(levels):
                scene = build(level, coarse, columns, rows)
                k = 2 ** (levels - 1 - level)
                start = time.perf_counter()
                solution = of.solve(scene, law, SCHEME, exact_gradient=exact, gradient=None)
                seconds = time.perf_counter() - start
                # Embed the coarse solution at the finest grid's shared nodes.
                A = np.full((*finest.shape, 3, 3), np.nan)
                valid = np.zeros(finest.shape, bool)
                A[::k, ::k], valid[::k, ::k] = solution.A, solution.valid
                error = solution_error(A, valid, reference, nodes_finest)
                errors = (error.mean_frobenius, error.max_frobenius)
                orders = (["-", "-"] if previous is None else
                          [f"{np.log2(p / e):.2f}" for p, e in zip(previous, errors, strict=True)])
                table.append([field, "exact" if exact else "finite differences",
                              f"{scene.dx:g}", f"{scene.shape[1]} x {scene.shape[0]}",
                              f"{errors[0]:.3e}", orders[0], f"{errors[1]:.3e}", orders[1],
                              f"{seconds:.2f}"])
                previous = errors
                print("  ", table[-1], file=sys.stderr)
        table.append(["", "", "", "", f"({error.n_nodes} nodes compared)", "", "", "", ""])
    out.append(f"Law: {law!r}; scheme {SCHEME}; reference rtol 1e-10.\n")
    out.append(_common.markdown_table(header, table))


def timing(repeats: int, nx: int, ny: int, out: list[str]) -> None:
    from orientflow.gradients import add_velocity_noise

    clean = {"planar": of.kinematic_hopper(nx=nx, ny=ny, window=None),
             "axisymmetric": of.kinematic_silo(nx=nx, ny=ny, window=None)}
    noisy = {key: add_velocity_noise(scene, absolute=0.005, seed=1)
             for key, scene in clean.items()}
    header = ["law", "what is timed", "planar wall ms", "axisymmetric wall ms", "ratio (wall)",
              "planar CPU ms", "axisymmetric CPU ms", "ratio (CPU)"]
    table = []
    for law in (of.Nadler(), of.LinearZeta()):
        for what in ("march (kinematics cached)", "kinematics + march",
                     "kinematics + march, 0.5 % PIV noise"):
            scenes = noisy if "noise" in what else clean
            # Each call (warm-up included) either is handed the scene's kinematics, computed
            # here outside the timing (as a fit does), or computes them itself.
            calls = repeats + 1
            given = not what.startswith("kinematics")
            queues = {key: [(scene, kinematics_of(scene, gradient="auto") if given else None)]
                      * calls for key, scene in scenes.items()}

            def call(queue, law=law):
                scene, kinematics = queue.pop()
                of.solve(scene, law, SCHEME, gradient="auto", kinematics=kinematics)

            timings = _common.interleaved({key: partial(call, queue)
                                           for key, queue in queues.items()}, repeats)
            med = {key: (t.wall_median, t.cpu_median) for key, t in timings.items()}
            table.append([law.name, what, f"{1e3 * med['planar'][0]:.1f}",
                          f"{1e3 * med['axisymmetric'][0]:.1f}",
                          f"{med['axisymmetric'][0] / med['planar'][0]:.2f}",
                          f"{1e3 * med['planar'][1]:.1f}", f"{1e3 * med['axisymmetric'][1]:.1f}",
                          f"{med['axisymmetric'][1] / med['planar'][1]:.2f}"])
            print("  ", table[-1], file=sys.stderr)
    out.append(f"Grid {nx} x {ny} nodes; scheme {SCHEME}; gradient auto (finite differences "
               "on the clean fields; on the noisy ones a Gaussian of about 3 nodes and the "
               f"divergence-free projection); {repeats} interleaved repeats, medians.\n")
    out.append(_common.markdown_table(header, table))


def figure(path: Path, law: of.Law) -> None:
    """The silo with and without its hoop rate, near the orifice."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from orientflow.tensors import zeta

    silo = of.kinematic_silo(orifice_radius=5.0, nx=39, ny=119, window=None)
    with_hoop = of.solve(silo, law, SCHEME, exact_gradient=True)
    # The same r-z field as a planar flow: mirrored across the axis, no hoop rate.
    mirror = np.concatenate
    L = silo.grad_exact.copy()
    L[..., 2, 2] = 0.0
    sign = np.diag([-1.0, 1.0, 1.0])
    L_left = (sign @ L @ sign)[:, :0:-1]
    A_left = (sign @ silo.A_inlet @ sign)[:0:-1]
    planar = of.Scene(x=mirror([-silo.x[:0:-1], silo.x]), y=silo.y,
                      u=mirror([-silo.u[:, :0:-1], silo.u], axis=1),
                      v=mirror([silo.v[:, :0:-1], silo.v], axis=1), r_g=silo.r_g,
                      A_inlet=mirror([A_left, silo.A_inlet]),
                      grad_exact=mirror([L_left, L], axis=1), name="silo field as planar")
    without = of.solve(planar, law, SCHEME, exact_gradient=True)
    A_planar = without.A[:, silo.shape[1] - 1:]
    A_axi = with_hoop.A
    valid = with_hoop.valid & without.valid[:, silo.shape[1] - 1:]
    rows = silo.y >= silo.y[-1] - 100.0
    cols = silo.x <= 40.0
    window = np.ix_(rows, cols)
    extent = [silo.x[cols][0] - silo.dx / 2, silo.x[cols][-1] + silo.dx / 2,
              silo.y[rows][-1] + silo.dy / 2, silo.y[rows][0] - silo.dy / 2]
    fig, axes = plt.subplots(2, 3, figsize=(11.0, 9.0), constrained_layout=True)
    quantities = [("zeta (3D ordering)", zeta(A_axi), zeta(A_planar), "viridis", (0, 1)),
                  ("A_theta_theta (hoop share)", A_axi[..., 2, 2], A_planar[..., 2, 2],
                   "magma", (0, 0.5))]
    for row, (title, axi, flat, cmap, (low, high)) in enumerate(quantities):
        difference = axi - flat
        spread = float(np.abs(difference[window][valid[window]]).max())
        panels = (("axisymmetric (with u/r)", axi, cmap, low, high),
                  ("same r-z field as planar (no u/r)", flat, cmap, low, high),
                  ("axisymmetric minus planar", difference, "RdBu_r", -spread, spread))
        for column, (label, values, colours, vmin, vmax) in enumerate(panels):
            ax = axes[row, column]
            image = ax.imshow(np.ma.masked_where(~valid[window], values[window]),
                              extent=extent, cmap=colours, vmin=vmin, vmax=vmax,
                              interpolation="nearest")
            ax.set_title(f"{label}\n{title}", fontsize=9)
            ax.axvline(0.0, color="k", linestyle="-.", linewidth=1.0)
            ax.plot([0, 5.0], [silo.y[-1] + 1.712] * 2, color="k", linewidth=5,
                    solid_capstyle="butt", clip_on=False)
            ax.set_xlabel("r (mm, from the axis)")
            ax.set_ylabel("y (mm, downward)")
            fig.colorbar(image, ax=ax, shrink=0.8)
    fig.suptitle(f"Hoop term near the orifice: kinematic silo R = {silo.x[-1]:.1f} mm, "
                 f"R0 = 5 mm, B = 2 mm, {law.name}, r_g = {silo.r_g:.3f} (axis dash-dot, "
                 "orifice black)", fontsize=10)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    near = valid & (silo.y[:, None] >= silo.y[-1] - 20.0) & (silo.x[None, :] <= 10.0)
    shown = np.zeros_like(valid)
    shown[window] = valid[window]
    shown_zeta = float(np.abs(zeta(A_axi) - zeta(A_planar))[shown].max())
    shown_hoop = float(np.abs(A_axi[..., 2, 2] - A_planar[..., 2, 2])[shown].max())
    d_zeta = np.abs(zeta(A_axi) - zeta(A_planar))[near]
    d_hoop = np.abs(A_axi[..., 2, 2] - A_planar[..., 2, 2])[near]
    print(f"wrote {path}; within 20 mm of the floor and 10 mm of the axis ({near.sum()} "
          f"nodes): |d zeta| mean {d_zeta.mean():.3f} max {d_zeta.max():.3f}; "
          f"|d A_theta_theta| mean {d_hoop.mean():.3f} max {d_hoop.max():.3f}; over the "
          f"figure's region max |d zeta| {shown_zeta:.3f}, max |d A_theta_theta| "
          f"{shown_hoop:.3f}; on the axis "
          f"at the last row zeta {zeta(A_axi)[-1, 0]:.3f} (axisymmetric) vs "
          f"{zeta(A_planar)[-1, 0]:.3f} (planar)")


def packaged(out: list[str]) -> None:
    from orientflow.synthetic.generate import GRAINS
    from orientflow.synthetic.generate_axisymmetric import (
        AXISYMMETRIC_SPECS,
        silo_scene,
        synthesize_silo,
        truth_law,
    )

    truth = truth_law()
    header = ["scene", "law", "as shipped", "clean velocity", "truth inlet",
              "clean velocity + truth inlet"]
    table = []
    for name, (grain, diameter, seed) in AXISYMMETRIC_SPECS.items():
        shipped = of.load_scene(name)
        clean = synthesize_silo(GRAINS[grain], diameter, truth=truth, seed=seed, name=name,
                                velocity_noise_mm_s=0.0)
        inlet = silo_scene(GRAINS[grain], diameter).A_inlet
        variants = (shipped, clean, dataclasses.replace(shipped, A_inlet=inlet),
                    dataclasses.replace(clean, A_inlet=inlet))
        for law in (truth, of.Nadler()):
            e_a = [of.score(of.solve(scene, law, SCHEME, on_failure="mask"), scene).e_a
                   for scene in variants]
            table.append([name, law.name, *(f"{100 * e:.2f} %" for e in e_a)])
            print("  ", table[-1], file=sys.stderr)
    out.append(f"E_A (T form) over the window; scheme {SCHEME}, gradient auto.\n")
    out.append(_common.markdown_table(header, table))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("what", choices=("convergence", "timing", "figure", "packaged", "smoke"))
    parser.add_argument("--levels", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=21)
    args = parser.parse_args(argv)
    out = [f"Machine: {_common.machine()}; {_common.stamp()}.\n"]
    if args.what == "convergence":
        convergence(args.levels, of.Nadler(), COARSE, 19, 59, out)
    elif args.what == "timing":
        timing(args.repeats, 78, 119, out)
    elif args.what == "packaged":
        packaged(out)
    elif args.what == "figure":
        figure(FIGURE, of.Nadler())
        return
    else:  # smoke: tiny grids, no cache written outside benchmarks/out
        convergence(2, of.Nadler(), 6.848, 5, 12, out)
        timing(1, 12, 20, out)
    print("\n".join(out))


if __name__ == "__main__":
    main()
