"""Synthetic radiographs -> orientflow.imaging.measure -> a fitted law, against known truth.

A sequence the tests never use (another hopper: outlet 15 mm; 20,000 rice grains; seed 11;
512 x 512 px at 0.25 mm, 100 frames at 100 Hz; Jeffery's equation with rotary diffusion
psi = 0.5, so the true law is lam = Jeffery's lambda, psi = 0.5 at every node) is rendered
by orientflow.imaging.synthetic, measured (calibration matched to the stack, then
orientation and velocity) and compared with its truth (orientflow.imaging.accuracy).  Then:

- the **noise floor**: E_A of the true law on the same grid and window with the truth in
  place of every measurement (velocity, Q, the inlet's 3D tensors): the model's own error
  (quadratic closure, grid, the truth's sampling);
- the true law's E_A on the measured scene, at its true parameters and fitted (lam_b and
  psi_c of LinearZeta free, from lam_b = psi_c = 1, Nelder-Mead);
- the CPU time of measuring the stack (orientation and velocity, the calibration apart),
  pinned to one core when run under ``taskset -c 0``, with the machine's load.

    nice taskset -c 0 .venv/bin/python benchmarks/imaging_end_to_end.py      # ~3-5 min
    .venv/bin/python benchmarks/imaging_end_to_end.py --quick                 # CI size, no fit
Markdown to stdout and benchmarks/out/imaging_end_to_end.md, figure imaging_end_to_end.png.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np
from _common import OUT, header, markdown_table, publish, quick_argument

from orientflow.fitting.driver import fit
from orientflow.imaging import synthetic
from orientflow.imaging.accuracy import accuracy, truth_on_nodes
from orientflow.imaging.calibration import calibrate_for
from orientflow.imaging.measure import MeasureSettings, measure
from orientflow.imaging.velocity import PIVSettings
from orientflow.laws import LinearZeta
from orientflow.optimizers import NelderMead
from orientflow.projections import from_symmetry_axis, traceless_form
from orientflow.scenes.hopper import kinematic_hopper
from orientflow.scenes.importers import from_arrays
from orientflow.schemes import solve
from orientflow.scores import score

# The full sequence (seed 23, this hopper) was not used to develop the method: the flow
# scale and the patch size were chosen on seed 11's sequence (20,000 grains in the
# 130 mm / 15 mm hopper at B = 2, 10 mm/s).
FULL = {"grain": "rice", "n_grains": 24000, "n_frames": 100, "shape": (512, 512),
        "pixel_size_mm": 0.25, "fps_hz": 100.0, "depth_mm": 15.0, "seed": 23, "cell_px": 16,
        "rotary_diffusion_psi": 0.5}
FULL_HOPPER = {"width": 140.0, "outlet_width": 20.0, "B": 2.5, "nx": 84, "ny": 100,
               "mean_velocity": 8.0}
QUICK = {"grain": "rice", "n_grains": 3000, "n_frames": 10, "shape": (256, 256),
         "pixel_size_mm": 0.5, "fps_hz": 50.0, "depth_mm": 10.0, "seed": 11, "cell_px": 16,
         "rotary_diffusion_psi": 0.5}
QUICK_HOPPER = {"width": 130.0, "outlet_width": 15.0, "nx": 78, "ny": 100}


def true_law(r_g: float, psi: float) -> LinearZeta:
    """Jeffery's lambda and a constant psi as a LinearZeta law (lam_a = lam_b, psi_a = psi_b
    = 0)."""
    lam_over_r = synthetic.jeffery_lambda(r_g) / r_g
    return LinearZeta(lam_a=lam_over_r, lam_b=lam_over_r, psi_a=0.0, psi_b=0.0, psi_c=psi)


def truth_scene(measured, truth):
    """The measured scene's grid and window with the truth everywhere: the true velocity,
    the truth's Q (spectral convention) as the measurement and the truth's 3D tensors as the
    inlet.  The true law's E_A on it is the floor no measurement can beat (the model's own
    error on this grid: quadratic closure, discretisation, the truth's sampling)."""
    scene = measured.scene
    on_nodes = truth_on_nodes(measured, truth)
    known = np.isfinite(on_nodes.A).all(axis=(-2, -1))
    A2D = np.where(known[..., None, None], on_nodes.A2D, 0.5 * np.eye(2))
    Q = from_symmetry_axis(traceless_form(A2D), scene.r_g, "spectral")
    valid = (np.ones(scene.shape, bool) if scene.measurement_valid is None
             else np.asarray(scene.measurement_valid, bool)) & known
    inlet = np.where(known[0, :, None, None], on_nodes.A[0], scene.A_inlet)
    return from_arrays(scene.x, scene.y, on_nodes.u_mm_s, on_nodes.v_mm_s, Q[..., 0, 0],
                       Q[..., 0, 1], scene.r_g, convention="spectral", name="truth",
                       window=scene.window, measurement_valid=valid, A_inlet=inlet)


def e_a(scene, law) -> float:
    return float(score(solve(scene, law), scene).e_a)


def figure(measured, truth, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from orientflow.projections import ordering_2d, principal_angle, to_symmetry_axis, visual_form

    scene = measured.scene
    on_nodes = truth_on_nodes(measured, truth)
    T = visual_form(to_symmetry_axis(scene.measurement, scene.r_g, "spectral"))
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    extent = (scene.x[0], scene.x[-1], scene.y[-1], scene.y[0])
    speed = np.hypot(scene.v, scene.u)
    image = axes[0].imshow(speed - np.hypot(on_nodes.u_mm_s, on_nodes.v_mm_s), extent=extent,
                           cmap="RdBu_r")
    axes[0].set_title("measured - true speed, mm/s")
    fig.colorbar(image, ax=axes[0])
    axes[1].quiver(scene.x, scene.y, np.cos(principal_angle(on_nodes.A2D)),
                   np.sin(principal_angle(on_nodes.A2D)), color="k", pivot="mid",
                   headwidth=0, headlength=0, headaxislength=0, label="truth")
    axes[1].quiver(scene.x, scene.y, np.cos(principal_angle(T)), np.sin(principal_angle(T)),
                   color="r", pivot="mid", headwidth=0, headlength=0, headaxislength=0,
                   alpha=0.7, label="measured")
    axes[1].invert_yaxis()
    axes[1].set_aspect("equal")
    axes[1].legend(loc="lower right", fontsize=8)
    axes[1].set_title("symmetry axes (black: truth, red: measured)")
    valid = (np.ones(scene.shape, bool) if scene.measurement_valid is None
             else np.asarray(scene.measurement_valid, bool))
    axes[2].scatter(ordering_2d(on_nodes.A2D)[valid], ordering_2d(T)[valid], s=6)
    axes[2].plot([0, 1], [0, 1], "k--", lw=1)
    axes[2].set_xlabel("true 2D order")
    axes[2].set_ylabel("calibrated |Q|")
    axes[2].set_title("calibrated |Q| against the truth")
    for axis in axes[:2]:
        axis.set_xlabel("x, mm")
        axis.set_ylabel("y, mm (down)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    quick_argument(parser)  # CI size (256 x 256, 3,000 grains, 10 frames), no fit
    parser.add_argument("--budget", type=int, default=60, help="fit evaluations")
    parser.add_argument("--patch", type=int, default=MeasureSettings().patch_px,
                        help="orientation patch, px")
    parser.add_argument("--orientation", choices=("jeffery", "model"), default="jeffery",
                        help="grains turned by Jeffery's equation with rotary diffusion, or "
                        "sampled from the true law's own solution A on the hopper (the floor "
                        "then holds no closure error)")
    parser.add_argument("--no-fit", action="store_true", help="skip the fit")
    parser.add_argument("--sequence", help="load the sequence from this stem if it exists, "
                        "else synthesise and save it there")
    args = parser.parse_args()
    options = QUICK if args.quick else FULL
    psi = float(options["rotary_diffusion_psi"])
    hopper_options = QUICK_HOPPER if args.quick else FULL_HOPPER
    hopper = kinematic_hopper(**hopper_options)  # type: ignore[arg-type]

    start = time.process_time()
    if args.sequence and synthetic.sequence_paths(args.sequence)[0].exists():
        sequence = synthetic.load(args.sequence)
    else:
        if args.orientation == "model":
            model_A = solve(hopper, true_law(hopper.r_g, psi)).A
            options = {key: value for key, value in options.items()
                       if key != "rotary_diffusion_psi"}
            sequence = synthetic.synthesize(hopper, orientation=model_A, **options)
        else:
            sequence = synthetic.synthesize(hopper, **options)
        if args.sequence:
            synthetic.save(sequence, args.sequence)
    synth_cpu = time.process_time() - start
    print(f"synthesised {sequence.frames.shape} in {synth_cpu:.1f} s CPU", file=sys.stderr)
    pixel, fps = options["pixel_size_mm"], options["fps_hz"]

    start = time.process_time()
    calibration = calibrate_for(sequence.frames, grain="rice", pixel_size_mm=pixel,
                                depth_mm=options["depth_mm"], flat=sequence.open_beam,
                                patch_px=args.patch, fps_hz=fps)
    calibration_cpu = time.process_time() - start
    load_before = os.getloadavg()[0]
    # --quick: four frame pairs per gap (tests/test_imaging.py's CI-sized measurement), not
    # eight: the velocimetry was most of the quick run's CPU.
    piv = PIVSettings(pairs_per_gap=4) if args.quick else PIVSettings()
    start, wall = time.process_time(), time.perf_counter()
    measured = measure(sequence.frames, pixel_size_mm=pixel, fps_hz=fps, grain="rice",
                       flat=sequence.open_beam, calibration=calibration, name="measured",
                       settings=MeasureSettings(patch_px=args.patch, piv=piv))
    measure_cpu, measure_wall = time.process_time() - start, time.perf_counter() - wall
    load_after = os.getloadavg()[0]
    errors = accuracy(measured, sequence.truth)
    print(json.dumps(errors), file=sys.stderr)

    law = true_law(measured.scene.r_g, psi)
    floor = e_a(truth_scene(measured, sequence.truth), law)
    at_truth = e_a(measured.scene, law)
    fitted_row = ["(not run: --quick or --no-fit)"] * 3
    fitted_value = float("nan")
    if not (args.quick or args.no_fit):
        start_law = LinearZeta(**{**law.values, "lam_b": 1.0, "psi_c": 1.0})
        result = fit([measured.scene], start_law, NelderMead(budget=args.budget), objective="e_a",
                     free=["lam_b", "psi_c"], uncertainty=False, progress_interval_s=None,
                     solve_options={"on_failure": "mask"})
        fitted_value = float(result.best_value)
        best = result.best_law.values
        fitted_row = [f"{best['lam_b'] * measured.scene.r_g:.3f}", f"{best['psi_c']:.3f}",
                      f"{100 * fitted_value:.2f} %"]

    lines = header("nice taskset -c 0 .venv/bin/python benchmarks/imaging_end_to_end.py"
                   + (f" --sequence {args.sequence}" if args.sequence else "")
                   + (" --quick" if args.quick else "")
                   + (f" --patch {args.patch}" if args.patch != MeasureSettings().patch_px
                      else "") + (" --orientation model" if args.orientation == "model" else "")
                   + (" --no-fit" if args.no_fit else ""))
    provenance = measured.scene.provenance
    lines += [f"Sequence: {options['shape'][0]} x {options['shape'][1]} px at {pixel} mm, "
              f"{options['n_frames']} frames at {fps:g} Hz, {options['n_grains']} rice grains, "
              f"kinematic hopper {hopper_options}, seed {options['seed']}, "
              + (f"Jeffery + rotary diffusion psi = {psi}" if args.orientation == "jeffery"
                 else f"axes sampled from the true law's solution (lam Jeffery's, psi = {psi})")
              + f"; synthesised in {synth_cpu:.1f} s CPU.", "",
              f"Measuring (orientation + velocity): **{measure_cpu:.1f} s CPU** "
              f"({measure_wall:.1f} s wall; orientation "
              f"{measured.timings_s['orientation']:.1f} s, velocity "
              f"{measured.timings_s['velocity']:.1f} s; frame gaps "
              f"{provenance['velocity']['frame_gaps']}); load average {load_before:.1f} before, "
              f"{load_after:.1f} after.  Calibration (matched to the stack): "
              f"{calibration_cpu:.1f} s CPU for {calibration.conditions['n_grains']} grains "
              f"per {calibration.conditions['patches']} x {calibration.conditions['patches']} "
              f"patches of {args.patch} px; flow scale {calibration.scale:.3f} "
              f"({calibration.accuracy.get('flow')}); spectral |Q| "
              f"{' / '.join(f'{v:.3f}' for v in calibration.spectral)} "
              f"at orders {' / '.join(f'{v:g}' for v in calibration.order)}; accuracy per "
              f"patch rms {calibration.accuracy['rms']} (largest {calibration.accuracy['max_abs']})"
              f" over {calibration.accuracy['frames_averaged']} frames.", ""]
    lines.append(markdown_table(
        ["quantity", "measured", "target"],
        [["velocity rms error / max speed (flowing nodes in the window)",
          f"{100 * errors['velocity_rms_over_max_speed']:.1f} % "
          f"({errors['velocity_nodes']} nodes, max {errors['max_speed_mm_s']:.0f} mm/s)",
          "<= 10 %"],
         ["mean axial-angle error where the true order > 0.2",
          f"{errors['angle_mean_abs_rad']:.3f} rad ({errors['angle_nodes']} nodes)",
          "<= 0.15 rad"],
         ["calibrated \\|Q\\| - true order: mean / mean abs / rms",
          f"{errors['order_mean_error']:+.3f} / {errors['order_mean_abs_error']:.3f} / "
          f"{errors['order_rms_error']:.3f} ({errors['order_nodes']} nodes, true mean "
          f"{errors['true_order_mean']:.2f})", "mean abs <= 0.1"],
         ["E_A, true law on the truth (noise floor)", f"{100 * floor:.2f} %", ""],
         ["E_A, true law at true parameters, measured Q", f"{100 * at_truth:.2f} %",
          "<= floor + 2 pp"],
         ["E_A, true law fitted to the measured scene", fitted_row[2], "<= floor + 2 pp"],
         ["recovered lam (true " f"{synthetic.jeffery_lambda(measured.scene.r_g):.3f})",
          fitted_row[0], ""],
         ["recovered psi (true " f"{psi})", fitted_row[1], ""]]))
    OUT.mkdir(parents=True, exist_ok=True)
    name = ("imaging_end_to_end" + ("_quick" if args.quick else "")
            + (f"_patch{args.patch}" if args.patch != MeasureSettings().patch_px else "")
            + ("_model" if args.orientation == "model" else ""))
    figure(measured, sequence.truth, OUT / f"{name}.png")
    publish("\n".join(lines) + "\n", f"{name}.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
