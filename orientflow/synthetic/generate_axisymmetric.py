"""The packaged SYNTHETIC axisymmetric scenes: flat-bottomed silos with a central orifice.

Each is built like a measurement arrives (the planar scenes' recipe,
:mod:`orientflow.synthetic.generate`), in the r-z half-plane of a swirl-free silo
(docs/model.md section 10):

* geometry: a cylindrical silo of 130 mm diameter (the thesis hopper's width) with a flat
  floor and a central orifice of 10 or 15 mm diameter; grid 39 x 119 at 1.712 mm from the
  axis (column 0) to the wall, the last row 1.712 mm above the floor; the analysis window
  :data:`~orientflow.scenes.silo.SILO_WINDOW` (rows 5..110, r <= 27.4 mm);
* velocity: the kinematic model in cylindrical coordinates
  (:func:`~orientflow.scenes.silo.silo_velocity`, B one volume-equivalent grain diameter,
  mean downward velocity 10 mm/s), then PIV-like additive noise
  (:func:`orientflow.gradients.piv_noise`) of :data:`VELOCITY_NOISE_MM_S`, seeded: the
  planar scenes' absolute level relative to the bulk flow (the orifice is (R/R0)^2 times
  faster than the bulk in a silo, so a fraction of the *maximum* speed would bury the bulk);
* truth: the planar scenes' truth law, solved from a 3D inlet regular on the axis
  (``A_rr = A_theta_theta``) with the exact gradient of the clean field on a twice finer grid
  with another scheme (``crank_nicolson``);
* measurement: **2D only**, the truth projected on the r-z plane (eq. 4.1), written as Q in
  the long-axis convention, plus Gaussian noise of sigma 0.02 on Q11 and Q12 (seeded).  This
  is the orientation in the meridional plane, as a tomographic slice through the axis would
  give it; a radiograph through the whole silo integrates along the line of sight, and that
  forward model is not built here;
* inlet: lifted from the measured (noisy) first row by the importers' default lift.

No conclusion about real rice or lentils can be drawn from these scenes.

Run ``python -m orientflow.synthetic.generate_axisymmetric`` to rewrite their files in
``orientflow/data/``; a test checks that regenerating gives the shipped files.
"""

from __future__ import annotations

import numpy as np

from orientflow.gradients import max_speed, piv_noise
from orientflow.laws.base import Law
from orientflow.projections import from_symmetry_axis, project_2d, traceless_form
from orientflow.scenes.importers import from_arrays
from orientflow.scenes.scene import Scene
from orientflow.scenes.silo import SILO_WINDOW, kinematic_silo
from orientflow.schemes.march import solve
from orientflow.synthetic.generate import (
    GRAINS,
    NOISE_SIGMA,
    Grain,
    synthetic_provenance,
    truth_law,
    write_packaged,
)

GENERATOR_VERSION = 1
TRUTH_SCHEME = "crank_nicolson"
TRUTH_REFINEMENT = 2
SILO_DIAMETER_MM = 130.0
MEAN_VELOCITY_MM_S = 10.0
VELOCITY_NOISE_MM_S = 0.5
# (grain, orifice diameter in mm, seed).
AXISYMMETRIC_SPECS = {
    "silo_rice_10mm": ("rice", 10.0, 401), "silo_rice_15mm": ("rice", 15.0, 402),
    "silo_lentil_10mm": ("lentil", 10.0, 501), "silo_lentil_15mm": ("lentil", 15.0, 502),
}
# Inlet eigenvalues (along the tilted horizontal, along the tilted vertical, hoop): grains
# lying mostly horizontally with no preferred horizontal direction on the axis.  Rice: the
# symmetry (long) axis horizontal, shared by the radial and hoop directions; lentils: the
# symmetry axis (the thickness) vertical.  Both have A_rr = A_theta_theta on the axis.
AXISYMMETRIC_INLETS = {"rice": (0.45, 0.10, 0.45), "lentil": (0.20, 0.60, 0.20)}
INLET_TILT = 0.15


def silo_scene(grain: Grain, orifice_diameter: float, refinement: int = 1,
               name: str | None = None) -> Scene:
    """The packaged silo geometry for ``grain``, clean velocity with its exact gradient and
    the truth inlet, on the packaged grid refined ``refinement`` times (its nodes include
    every packaged-grid node)."""
    spacing = 1.712 / refinement
    return kinematic_silo(
        radius=38 * 1.712, orifice_radius=0.5 * orifice_diameter, B=grain.B_mm,
        height_above_orifice=1.712, nx=38 * refinement + 1, ny=118 * refinement + 1,
        spacing=spacing, r_g=grain.r_g, mean_velocity=MEAN_VELOCITY_MM_S,
        inlet_eigenvalues=AXISYMMETRIC_INLETS[grain.key], inlet_tilt=INLET_TILT,
        window=SILO_WINDOW if refinement == 1 else None, name=name)


def synthesize_silo(grain: Grain, orifice_diameter: float, *, truth: Law, seed: int,
                    noise_sigma: float = NOISE_SIGMA,
                    velocity_noise_mm_s: float = VELOCITY_NOISE_MM_S,
                    convention: str = "long_axis", name: str | None = None) -> Scene:
    """A synthetic silo scene built like a measurement of a declared truth (module docstring).

    Q noise from ``numpy.random.default_rng(seed)``, velocity noise from
    ``numpy.random.default_rng([seed, 1])``; ``velocity_noise_mm_s = 0`` keeps the clean
    velocity and its exact gradient.
    """
    name = name or f"silo_{grain.key}_{orifice_diameter:g}mm"
    clean = silo_scene(grain, orifice_diameter, 1, name)
    fine = silo_scene(grain, orifice_diameter, TRUTH_REFINEMENT)
    solution = solve(fine, truth, TRUTH_SCHEME, exact_gradient=True, on_failure="raise")
    A_truth = solution.A[::TRUTH_REFINEMENT, ::TRUTH_REFINEMENT]
    Q = from_symmetry_axis(traceless_form(project_2d(A_truth)), grain.r_g, convention)
    noise = noise_sigma * np.random.default_rng(seed).standard_normal((*clean.shape, 2))
    q11, q12 = Q[..., 0, 0] + noise[..., 0], Q[..., 0, 1] + noise[..., 1]
    u, v = clean.u, clean.v
    fraction = velocity_noise_mm_s / max_speed(clean.u, clean.v)
    if velocity_noise_mm_s > 0:
        u, v = piv_noise(clean.u, clean.v, absolute=fraction,
                         seed=np.random.default_rng([seed, 1]))
    provenance = synthetic_provenance(
        clean, "orientflow.synthetic.generate_axisymmetric.synthesize_silo", GENERATOR_VERSION)
    provenance.update({
        "orifice_diameter_mm": orifice_diameter,
        "B_rule": "B = one volume-equivalent grain diameter (l d^2)^(1/3), rounded to 0.01 mm",
        "velocity": {"model": "kinematic model in cylindrical coordinates, Fourier-Bessel "
                              "series (orientflow.scenes.silo.silo_velocity)"},
        "velocity_noise": ({"model": "PIV-like, orientflow.gradients.piv_noise: additive "
                                     "Gaussian on u and v, independent per node and component",
                            "absolute_mm_s": velocity_noise_mm_s,
                            "absolute_fraction_of_max_speed": fraction, "seed": [seed, 1]}
                           if velocity_noise_mm_s > 0 else {"model": "none (clean velocity)"}),
        "truth": {"law": truth.name, "parameters": dict(truth.values), "scheme": TRUTH_SCHEME,
                  "refinement": TRUTH_REFINEMENT, "exact_gradient": True,
                  "n_stagnant_nodes_held": int(
                      solution.stagnant[::TRUTH_REFINEMENT, ::TRUTH_REFINEMENT].sum()),
                  "inlet": {"eigenvalues": list(AXISYMMETRIC_INLETS[grain.key]),
                            "tilt_rad": INLET_TILT}},
        "noise": {"kind": "gaussian", "sigma": noise_sigma, "seed": seed,
                  "components": "Q11 and Q12 independently (Q22 = -Q11)"},
        "measurement": "Q = sqrt(2) (A_2D - I/2) of the truth in the r-z plane, A_2D by eq. "
                       f"4.1, {convention} convention, 2D only",
    })
    scene = from_arrays(clean.x, clean.y, u, v, q11, q12, grain.r_g, convention=convention,
                        name=name, window=clean.window, grain=grain.metadata(),
                        provenance=provenance, geometry="axisymmetric",
                        where=f"synthetic scene {name!r}")
    if velocity_noise_mm_s == 0:
        scene.grad_exact = clean.grad_exact
    return scene


def packaged_silo(name: str) -> Scene:
    """Regenerate the packaged axisymmetric scene ``name`` (a key of ``AXISYMMETRIC_SPECS``)."""
    grain_key, orifice_diameter, seed = AXISYMMETRIC_SPECS[name]
    return synthesize_silo(GRAINS[grain_key], orifice_diameter, truth=truth_law(), seed=seed,
                           name=name)


def main(argv: list[str] | None = None) -> None:
    """Rewrite the packaged axisymmetric scene files (default: into orientflow/data/)."""
    write_packaged(packaged_silo, AXISYMMETRIC_SPECS, __doc__.splitlines()[0], argv)


if __name__ == "__main__":
    main()
