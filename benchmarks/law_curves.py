"""lam(zeta) and psi(zeta) of fitted laws on one figure (docs/laws.md).

Reads the fitted parameters from the ``thesis_tables.md`` of thesis-workflow runs
(``orientflow +experiment=thesis law=NAME``) and plots, for rice (r_g = +0.634) and
lentils (r_g = -0.475), Nadler's law, each fitted law and the packaged scenes' declared truth
law (they are synthetic), at simple shear for a law that reads the flow type (and dashed at
pure extension).

Run: .venv/bin/python benchmarks/law_curves.py --run spline=RUN/thesis_tables.md
         --run linear_zeta=RUN/thesis_tables.md --run flow_type=RUN/thesis_tables.md
         [--out docs/figures/law_curves.png]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _common  # noqa: E402

import orientflow as of  # noqa: E402
from orientflow.laws import FlowRow, FlowType, Law, LinearZeta, Nadler, Spline  # noqa: E402
from orientflow.synthetic.truth import SceneTruth  # noqa: E402

LAWS: dict[str, type[Law]] = {"spline": Spline, "linear_zeta": LinearZeta,
                              "flow_type": FlowType}
GRAINS = {"rice": 0.634, "lentil": -0.475}


def fitted_parameters(tables: Path) -> dict[str, float]:
    """The ``fitted`` row of the parameter table of a thesis run's ``thesis_tables.md``."""
    lines = [line for line in tables.read_text().splitlines() if line.startswith("|")]
    header = next(line for line in lines if line.startswith("| |"))
    fitted = next(line for line in lines if line.startswith("| fitted"))
    names = [c.strip() for c in header.strip("|").split("|")][1:]
    values = [c.strip() for c in fitted.strip("|").split("|")][1:]
    return {n: float(v) for n, v in zip(names, values, strict=True) if not n.startswith("eq.")}


def curves(law: Law, r_g: float, zeta: np.ndarray, flow_type: float = 0.0
           ) -> tuple[np.ndarray, np.ndarray]:
    """``(lam, psi)`` on uniaxial tensors of ordering ``zeta`` (prolate, eigenvalues
    (1 + 2 z)/3, (1 - z)/3, (1 - z)/3), at the given flow type."""
    A = np.zeros((zeta.size, 3, 3))
    A[:, 0, 0] = (1 + 2 * zeta) / 3
    A[:, 1, 1] = A[:, 2, 2] = (1 - zeta) / 3
    strain = np.ones(zeta.size)
    spin = strain * (1 - flow_type) / (1 + flow_type)
    flow = FlowRow(strain, spin, np.full(zeta.size, flow_type))
    lam, psi = law(r_g, A, flow)
    return np.broadcast_to(lam, zeta.shape), np.broadcast_to(psi, zeta.shape)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", action="append", default=[], metavar="LAW=TABLES",
                        help="a fitted law: its config name and the run's thesis_tables.md")
    parser.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "docs"
                                                / "figures" / "law_curves.png"))
    _common.quick_argument(parser)
    args = parser.parse_args(argv)
    if args.quick:
        args.out = str(_common.OUT / "law_curves.png")  # never the docs figure, nor the cwd
    laws: dict[str, Law] = {"Nadler": Nadler()}
    truth = of.load_scene("rice_10mm").provenance["truth"]
    laws["truth of the synthetic scenes (SceneTruth)"] = SceneTruth(**truth["parameters"])
    for item in args.run:
        name, _, tables = item.partition("=")
        parameters = fitted_parameters(Path(tables))
        laws[f"{name}, fitted"] = LAWS[name](**parameters)
        print(f"{name}: {parameters}")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    zeta = np.linspace(0.0, 1.0, 201)
    figure, axes = plt.subplots(2, 2, figsize=(10, 7), sharex=True, constrained_layout=True)
    for column, (grain, r_g) in enumerate(GRAINS.items()):
        for k, (label, law) in enumerate(laws.items()):
            colour = f"C{k}"
            lam, psi = curves(law, r_g, zeta)
            axes[0, column].plot(zeta, lam, color=colour, label=label)
            axes[1, column].plot(zeta, psi, color=colour, label=label)
            if law.depends_on_flow:
                lam, psi = curves(law, r_g, zeta, flow_type=0.99)
                axes[0, column].plot(zeta, lam, color=colour, ls="--",
                                     label=f"{label}, pure extension")
                axes[1, column].plot(zeta, psi, color=colour, ls="--")
        axes[0, column].set_title(f"{grain} (r_g = {r_g:+.3f})")
        axes[1, column].set_xlabel("zeta (ordering)")
    axes[0, 0].set_ylabel("lam")
    axes[1, 0].set_ylabel("psi")
    axes[0, 1].legend(fontsize=7)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
