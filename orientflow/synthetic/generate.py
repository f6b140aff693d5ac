"""The packaged SYNTHETIC scenes: how they are made, and the script that regenerates them.

Each packaged scene is built the way a measurement arrives (docs/scene-format.md, "The
packaged scenes are SYNTHETIC"):

* geometry: the thesis's (130 mm wide hopper, slot outlet at the bottom centre, 78 x 119 grid
  at 1.712 mm, the thesis's analysis window);
* velocity: the kinematic model with **wall friction** (:func:`hopper_velocity`: a boundary
  layer of two grain diameters, 30 % slip), then **PIV-like noise**
  (:func:`orientflow.gradients.piv_noise`, additive, 0.5 % of max |v|, seeded); the clean
  field and its exact gradient are stored apart, in ``validation``;
* truth: the orientation field of :class:`~orientflow.synthetic.truth.SceneTruth`, a nonlinear
  law of its own (none of the shipped laws), solved from a known 3D inlet of grains lying
  mostly horizontally, on a twice finer grid with another scheme and the exact gradient of
  the clean field; stored in ``validation`` (``A_truth``, ``A_inlet_truth``);
* measurement: **2D only**, the truth projected (eq. 4.1), written as Q in the long-axis
  convention, plus Gaussian noise of sigma 0.02 on Q11 and Q12 (seeded);
* inlet: **lifted from the measured (noisy) first row** by the default round-trip lift,
  exactly as an importer does for a user's data.

No conclusion about real rice or lentils can be drawn from these scenes.

Run ``python -m orientflow.synthetic.generate`` to rewrite ``orientflow/data/*.h5``; the tests
check that regenerating gives the shipped files.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from orientflow.gradients import piv_noise
from orientflow.laws.base import Law
from orientflow.projections import from_symmetry_axis, project_2d, traceless_form
from orientflow.scenes.hopper import RICE_R_G, inlet_orientation, kinematic_hopper
from orientflow.scenes.importers import from_arrays
from orientflow.scenes.io import save_scene
from orientflow.scenes.scene import THESIS_WINDOW, Scene, SceneError
from orientflow.schemes.march import solve
from orientflow.synthetic.truth import SceneTruth
from orientflow.version import __version__

GENERATOR_VERSION = 2
NOISE_SIGMA = 0.02
# PIV-like velocity noise: additive, a fraction of max |v| (a fraction of a pixel per frame,
# the same everywhere, so it dominates where grains are slow).
VELOCITY_NOISE = 0.005
# Wall friction: a boundary layer this many volume-equivalent grain diameters thick, with
# this share of the frictionless velocity kept at the wall.
WALL_LAYER_GRAINS = 2.0
WALL_SLIP = 0.3
TRUTH_SCHEME = "crank_nicolson"
TRUTH_REFINEMENT = 2
# The truth is a nonlinear law of its own (orientflow.synthetic.truth), none of the shipped
# laws, inside the thesis's expectation |lam| < 1, psi > 0 (eq. 3.20).
TRUTH_PARAMETERS = dict(SceneTruth().values)


@dataclass(frozen=True)
class Grain:
    """A grain of thesis Table 2.1 and the inlet state it starts in.

    Attributes:
        key: short name used in scene names.
        material, shape: description.
        axis_mm: length along the symmetry axis, mm.
        diameter_mm: the other diameter, mm.
        inlet_eigenvalues: (in-plane major, in-plane minor, out-of-plane) of the inlet A.
        inlet_axis_angle: direction of the inlet's in-plane major axis of A, radians from x.
    """

    key: str
    material: str
    shape: str
    axis_mm: float
    diameter_mm: float
    inlet_eigenvalues: tuple[float, float, float]
    inlet_axis_angle: float

    @property
    def r_g(self) -> float:
        """Shape ratio ``(l - d)/(l + d)`` (eq. 2.14), l along the symmetry axis."""
        return (self.axis_mm - self.diameter_mm) / (self.axis_mm + self.diameter_mm)

    @property
    def equivalent_diameter_mm(self) -> float:
        """Diameter of the sphere of equal volume, ``(l d^2)^(1/3)``, mm."""
        return float((self.axis_mm * self.diameter_mm**2) ** (1.0 / 3.0))

    @property
    def B_mm(self) -> float:
        """Kinematic constant B: one volume-equivalent grain diameter, rounded to 0.01 mm."""
        return round(self.equivalent_diameter_mm, 2)

    def metadata(self) -> dict:
        minor, major = sorted((self.axis_mm, self.diameter_mm))
        return {"material": self.material, "shape": self.shape, "minor_mm": minor,
                "major_mm": major, "symmetry_axis_mm": self.axis_mm,
                "equivalent_diameter_mm": round(self.equivalent_diameter_mm, 4)}


# Grains lie mostly horizontally after filling: rice with its long (symmetry) axis
# horizontal; lentils flat, so their symmetry axis (the thickness) is vertical.
GRAINS = {
    "rice": Grain("rice", "jasmine rice", "prolate", 6.7, 1.5, (0.55, 0.10, 0.35), 0.0),
    "lentil": Grain("lentil", "red lentils", "oblate", 1.6, 4.5, (0.60, 0.20, 0.20),
                    0.5 * np.pi),
    "beads_3mm": Grain("beads_3mm", "3 mm glass beads", "near-spherical", 3.1, 2.9,
                       (0.40, 0.28, 0.32), 0.0),
}
INLET_TILT = 0.15
SCENE_SPECS = {
    "rice_10mm": ("rice", 10.0, 101), "rice_12mm": ("rice", 12.0, 102),
    "rice_15mm": ("rice", 15.0, 103), "lentil_10mm": ("lentil", 10.0, 201),
    "lentil_12mm": ("lentil", 12.0, 202), "lentil_15mm": ("lentil", 15.0, 203),
    "beads_3mm_10mm": ("beads_3mm", 10.0, 301),
}


def inlet(X: np.ndarray, width: float, grain: Grain) -> np.ndarray:
    """Inlet tensors ``(nx, 3, 3)`` at offsets X (mm) for ``grain``: see :class:`Grain`."""
    A = inlet_orientation(X, width, grain.inlet_eigenvalues, INLET_TILT)
    c, s = np.cos(grain.inlet_axis_angle), np.sin(grain.inlet_axis_angle)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return R @ A @ R.T


def hopper_scene(grain: Grain, outlet_width: float, refinement: int = 1,
                 name: str | None = None, wall_friction: bool = True) -> Scene:
    """The thesis-geometry hopper for ``grain`` without measurement, on the thesis grid
    refined ``refinement`` times (its nodes include every thesis-grid node), clean velocity
    with its exact gradient, wall friction unless ``wall_friction=False``, truth inlet."""
    spacing = 1.712 / refinement
    wall_layer = (round(WALL_LAYER_GRAINS * grain.equivalent_diameter_mm, 2) if wall_friction
                  else None)
    scene = kinematic_hopper(
        outlet_width=outlet_width, B=grain.B_mm, r_g=grain.r_g, spacing=spacing,
        nx=77 * refinement + 1, ny=118 * refinement + 1, height_above_outlet=1.712, name=name,
        window=THESIS_WINDOW if refinement == 1 else None, wall_layer=wall_layer,
        wall_slip=WALL_SLIP if wall_friction else 1.0)
    scene.A_inlet = inlet(scene.x - scene.x.mean(), 130.0, grain)
    return scene


def synthesize(
    grain: Grain,
    outlet_width: float,
    *,
    truth: Law,
    seed: int,
    truth_scheme: str = TRUTH_SCHEME,
    refinement: int = TRUTH_REFINEMENT,
    noise_sigma: float = NOISE_SIGMA,
    velocity_noise: float = VELOCITY_NOISE,
    wall_friction: bool = True,
    inlet_from: str = "measurement",
    convention: str = "long_axis",
    name: str | None = None,
) -> Scene:
    """A synthetic scene built like a measurement of a declared truth.

    The truth law is solved from the grain's 3D inlet with ``truth_scheme`` and the exact
    gradient of the clean velocity on the grid refined ``refinement`` times, sampled at the
    thesis-grid nodes, projected to 2D (eq. 4.1), written as Q (traceless, ``|Q|_F`` = 2D
    eigenvalue gap) in ``convention``, and independent Gaussian noise of standard deviation
    ``noise_sigma`` is added to Q11 and Q12 (``Q22 = -Q11``) with
    ``numpy.random.default_rng(seed)``.  The velocity gets PIV-like noise
    (:func:`orientflow.gradients.piv_noise`, additive ``velocity_noise`` times max |v|,
    generator ``numpy.random.default_rng([seed, 1])``).  The inlet is lifted from the
    measured first row by the default lift (``inlet_from="measurement"``), or is the truth's
    own (``"truth"``, for noise-free checks).  The clean velocity, its exact gradient and
    the 3D truth are kept in ``validation``; ``grad_exact`` is set only when the velocity is
    clean (an exact gradient of a noisy field does not exist).
    """
    if inlet_from not in ("measurement", "truth"):
        raise ValueError(f"inlet_from must be 'measurement' or 'truth', got {inlet_from!r}")
    name = name or f"{grain.key}_{outlet_width:g}mm"
    clean = hopper_scene(grain, outlet_width, 1, name, wall_friction)
    fine = hopper_scene(grain, outlet_width, refinement, None, wall_friction)
    solution = solve(fine, truth, truth_scheme, exact_gradient=True, on_failure="raise")
    A_truth = solution.A[::refinement, ::refinement]
    Q = from_symmetry_axis(traceless_form(project_2d(A_truth)), grain.r_g, convention)
    rng = np.random.default_rng(seed)
    noise = noise_sigma * rng.standard_normal((*clean.shape, 2))
    q11, q12 = Q[..., 0, 0] + noise[..., 0], Q[..., 0, 1] + noise[..., 1]
    if velocity_noise > 0:
        u, v = piv_noise(clean.u, clean.v, absolute=velocity_noise,
                         seed=np.random.default_rng([seed, 1]))
    else:
        u, v = clean.u, clean.v
    held = solution.stagnant[::refinement, ::refinement]
    provenance = synthetic_provenance(clean, "orientflow.synthetic.generate.synthesize",
                                      GENERATOR_VERSION)
    provenance.update({
        "B_rule": "B = one volume-equivalent grain diameter (l d^2)^(1/3), rounded to 0.01 mm",
        "velocity": {
            "model": "kinematic model (Mullins; Nedderman and Tuzun), cosine series, "
                     + ("with wall friction: boundary layer v0 (1 - phi) + c(z), phi = "
                        "(1 - slip) cosh(X/layer)/cosh(W/(2 layer)), flux kept, u = 0 on the "
                        "walls (orientflow.scenes.hopper.hopper_velocity)"
                        if wall_friction else "shear-free walls"),
            **({"wall_layer_rule": f"{WALL_LAYER_GRAINS:g} volume-equivalent grain diameters, "
                                   "rounded to 0.01 mm",
                "wall_layer_mm": provenance.get("wall_layer_mm"), "wall_slip": WALL_SLIP}
               if wall_friction else {}),
            "clean_field": "validation/u_clean, validation/v_clean, exact gradient "
                           "validation/grad_clean",
        },
        "velocity_noise": ({"model": "PIV-like, orientflow.gradients.piv_noise: additive "
                                     "Gaussian on u and v, independent per node and component",
                            "absolute_fraction_of_max_speed": velocity_noise,
                            "multiplicative": 0.0, "seed": [seed, 1]}
                           if velocity_noise > 0 else {"model": "none (clean velocity)"}),
        "truth": {"law": truth.name, "module": type(truth).__module__,
                  "parameters": dict(truth.values), "scheme": truth_scheme,
                  "refinement": refinement, "exact_gradient": True,
                  "velocity": "clean field", "n_stagnant_nodes_held": int(held.sum()),
                  "stored": "validation/A_truth (ny, nx, 3, 3), validation/A_inlet_truth"},
        "noise": {"kind": "gaussian", "sigma": noise_sigma, "seed": seed,
                  "components": "Q11 and Q12 independently (Q22 = -Q11)"},
        "inlet": {"source": ("lifted from the measured (noisy) first row by the default "
                             "round-trip lift, as an importer does; see inlet_lift"
                             if inlet_from == "measurement" else "truth inlet, noise-free"),
                  "truth_inlet": {"eigenvalues": list(grain.inlet_eigenvalues),
                                  "axis_angle_rad": grain.inlet_axis_angle,
                                  "tilt_rad": INLET_TILT}},
        "measurement": "Q = sqrt(2) (A_2D - I/2) of the truth, A_2D by eq. 4.1, "
                       f"{convention} convention, 2D only",
    })
    if clean.grad_exact is None:
        raise SceneError(f"synthetic scene {name!r}: the clean scene has no exact gradient")
    validation = {"u_clean": clean.u, "v_clean": clean.v, "grad_clean": clean.grad_exact,
                  "A_truth": A_truth, "A_inlet_truth": clean.A_inlet}
    scene = from_arrays(clean.x, clean.y, u, v, q11, q12, grain.r_g, convention=convention,
                        name=name, window=clean.window,
                        A_inlet=clean.A_inlet if inlet_from == "truth" else None,
                        grain=grain.metadata(), provenance=provenance,
                        where=f"synthetic scene {name!r}")
    scene.validation = validation
    if velocity_noise == 0:
        scene.grad_exact = clean.grad_exact
    return scene


def validation_scene(scene: Scene) -> Scene:
    """The noise-free twin of a packaged scene: clean velocity with its exact gradient, the
    truth's 3D inlet and the truth's projected field as measurement, for validation."""
    import dataclasses

    needed = ("u_clean", "v_clean", "grad_clean", "A_truth", "A_inlet_truth")
    missing = [key for key in needed if key not in scene.validation]
    if missing:
        raise ValueError(f"scene {scene.name!r} has no validation data {missing}")
    data = scene.validation
    Q = from_symmetry_axis(traceless_form(project_2d(data["A_truth"])), scene.r_g,
                           scene.measurement_convention)
    provenance = {**scene.provenance, "validation_twin": "clean velocity, truth inlet, "
                                                        "noise-free truth as measurement"}
    return dataclasses.replace(scene, u=data["u_clean"], v=data["v_clean"],
                               grad_exact=data["grad_clean"], A_inlet=data["A_inlet_truth"],
                               measurement=Q, name=f"{scene.name}_validation",
                               provenance=provenance)


def analytic_twin(truth: Law, r_g: float = RICE_R_G, *, refinement: int = TRUTH_REFINEMENT,
                  truth_scheme: str = TRUTH_SCHEME, **hopper_options) -> dict[str, np.ndarray]:
    """The arrays of an analytic twin as a user would bring them: a plain ``.npz`` content.

    The exact 3D field of ``truth`` on :func:`~orientflow.scenes.hopper.kinematic_hopper`
    (thesis grid by default) is solved with ``truth_scheme`` and the exact velocity gradient
    on a grid ``refinement`` times finer, sampled at the coarse nodes, projected to 2D
    (eq. 4.1) and written as ``Q11, Q12`` in the symmetry-axis convention, noise-free.  No 3D
    inlet and no exact gradient are included: an importer must lift the inlet from row 0
    and the solver differentiate u and v, as for a measurement.

    Args:
        truth: the generating law.
        r_g: shape ratio.
        refinement, truth_scheme: how the truth is solved.
        **hopper_options: passed to ``kinematic_hopper`` (``nx``, ``ny`` and ``spacing``
            give the coarse grid; the fine grid refines it).

    Returns:
        ``{"x", "y", "u", "v", "Q11", "Q12", "r_g", "convention", "window", "A_truth"}``;
        ``A_truth`` ``(ny, nx, 3, 3)`` is for validation only (drop it before saving to
        mimic a measurement).
    """
    coarse = kinematic_hopper(r_g=r_g, **hopper_options)
    nx, ny = coarse.shape[1], coarse.shape[0]
    spacing = coarse.dx
    options = {k: v for k, v in hopper_options.items() if k not in ("nx", "ny", "spacing",
                                                                    "window")}
    fine = kinematic_hopper(r_g=r_g, nx=(nx - 1) * refinement + 1,
                            ny=(ny - 1) * refinement + 1, spacing=spacing / refinement,
                            window=None, **options)
    A = solve(fine, truth, truth_scheme, exact_gradient=True,
              on_failure="raise").A[::refinement, ::refinement]
    Q = traceless_form(project_2d(A))
    arrays = {"x": coarse.x, "y": coarse.y, "u": coarse.u, "v": coarse.v,
              "Q11": Q[..., 0, 0], "Q12": Q[..., 0, 1], "r_g": np.array(r_g),
              "convention": np.array("symmetry_axis"), "A_truth": A}
    if coarse.window is not None:
        arrays["window"] = np.array(coarse.window)
    return arrays


def synthetic_provenance(clean: Scene, generator: str, version: int) -> dict[str, Any]:
    """The head of a synthetic scene's provenance: the analytic scene ``clean``'s (without
    its inlet entries, which the truth's replace), marked SYNTHETIC, and the generator
    (``module.function``, version ``version``) that made it."""
    provenance = {key: value for key, value in clean.provenance.items()
                  if not key.startswith("inlet_")}
    provenance.update({
        "synthetic": True,
        "notice": "SYNTHETIC scene: the measurement is generated by the declared truth model; "
                  "no conclusion about real grains can be drawn from it",
        "generator": generator,
        "command": f"python -m {generator.rsplit('.', 1)[0]}",
        "generator_version": version, "orientflow_version": __version__,
    })
    return provenance


def truth_law() -> Law:
    """The truth law of the packaged scenes (:class:`~orientflow.synthetic.truth.SceneTruth`)."""
    return SceneTruth(**TRUTH_PARAMETERS)


def packaged(name: str) -> Scene:
    """Regenerate the packaged scene ``name`` (a key of ``SCENE_SPECS``)."""
    grain_key, outlet_width, seed = SCENE_SPECS[name]
    return synthesize(GRAINS[grain_key], outlet_width, truth=truth_law(), seed=seed, name=name)


def write_packaged(make: Callable[[str], Scene], names: Iterable[str], description: str,
                   argv: list[str] | None = None) -> None:
    """The command that rewrites packaged scene files: ``make(name)`` for every name given
    on the command line (default all of ``names``), into ``--out`` (default
    orientflow/data/), one ``<name>.h5`` each."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--out", type=Path, default=Path(__file__).parents[1] / "data")
    parser.add_argument("names", nargs="*", default=list(names))
    args = parser.parse_args(argv)
    for name in args.names:
        path = save_scene(make(name), args.out / f"{name}.h5")
        print(f"wrote {path} ({path.stat().st_size / 1024:.0f} KiB)")


def main(argv: list[str] | None = None) -> None:
    """Rewrite the packaged scene files (default: into orientflow/data/)."""
    write_packaged(packaged, SCENE_SPECS, __doc__.splitlines()[0], argv)


if __name__ == "__main__":
    main()
