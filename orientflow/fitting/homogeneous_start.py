"""The thesis's own optimization start: linear-zeta fitted to homogeneous steady states.

Before fitting the hopper, the thesis fits the linear-zeta law (eq. 3.21) to the homogeneous
data of Nadler et al. -- ``(r_g, lam, psi, zeta)`` of a few grain shapes sheared to a
homogeneous steady state -- and uses the result as the start of the optimization (its
Figs. 3.3 and 3.4).  Those DEM values are not reproduced in the thesis; what is published is
their fit, eq. 2.15 (``lam(r_g)``, ``psi(r_g)`` on r_g in [-0.6, -0.2] and [0.2, 0.7]).  So the
data are rebuilt from it: for each shape ratio, ``lam`` and ``psi`` from eq. 2.15, and ``zeta``
the ordering of the model's own steady state in simple shear
(:func:`orientflow.homogeneous_steady_state`, independent of the shear rate because the
model is rate-independent).  Eq. 3.21 is linear in its parameters at fixed zeta, so the fit
is two linear least-squares problems: ``lam / r_g = lam_a zeta + lam_b (1 - zeta)`` and
``psi = psi_a zeta |r_g| + psi_b (1 - zeta) |r_g| + psi_c``.

:func:`homogeneous_start` returns the fitted law and the data; the workflow
``homogeneous_start`` (``orientflow +experiment=homogeneous_start``,
:mod:`orientflow.experiment.workflows.homogeneous_start`) tabulates it, scores the start law
on the run's scenes, and the app draws the two figures
(:func:`orientflow.figures.plot_homogeneous_start`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from orientflow.fitting.results import markdown_row, parameter_cells
from orientflow.homogeneous import homogeneous_steady_state
from orientflow.laws.linear_zeta import LinearZeta
from orientflow.laws.nadler import Nadler
from orientflow.tensors import zeta

# Shape ratios of the homogeneous data: the ranges eq. 2.15 was fitted on, in steps of 0.1.
NADLER_R_G = (-0.6, -0.5, -0.4, -0.3, -0.2, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7)
SIMPLE_SHEAR = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])  # 1/s


@dataclass
class HomogeneousStart:
    """The start law fitted to homogeneous steady states, and what it was fitted to.

    Attributes:
        law: the fitted :class:`~orientflow.laws.LinearZeta`.
        r_g, lam, psi, zeta: the data, each ``(n,)``: eq. 2.15's lam and psi and the steady
            state's ordering (eq. 3.18) in simple shear.
        lam_fit, psi_fit: the fitted law's lam and psi at the data, ``(n,)``.
        rms_lam, rms_psi: root-mean-square residuals of the two fits.
    """

    law: LinearZeta
    r_g: np.ndarray
    lam: np.ndarray
    psi: np.ndarray
    zeta: np.ndarray
    lam_fit: np.ndarray
    psi_fit: np.ndarray
    rms_lam: float = field(init=False)
    rms_psi: float = field(init=False)

    def __post_init__(self) -> None:
        self.rms_lam = float(np.sqrt(np.mean((self.lam_fit - self.lam) ** 2)))
        self.rms_psi = float(np.sqrt(np.mean((self.psi_fit - self.psi) ** 2)))

    def markdown(self) -> str:
        """The data and the fitted parameters as Markdown tables."""
        names = list(self.law.parameters)
        table1 = LinearZeta().values
        lines = [
            "**Linear-zeta (eq. 3.21) fitted to homogeneous steady states** (lam, psi of "
            "Nadler et al., eq. 2.15; zeta of the model's steady state in simple shear)",
            "",
            "| | " + " | ".join(names) + " | rms lam | rms psi |",
            "|---" * (len(names) + 3) + "|",
            markdown_row("homogeneous start (this fit)", [
                *parameter_cells(self.law.values, names), f"{self.rms_lam:.3g}",
                f"{self.rms_psi:.3g}"]),
            markdown_row("thesis Table 4.1 (hopper fit)", parameter_cells(table1, names))
            + " | |",
            "",
            "| r_g | zeta (steady shear) | lam (eq. 2.15) | lam fitted | psi (eq. 2.15) | "
            "psi fitted |",
            "|---|---|---|---|---|---|",
        ]
        for k in range(self.r_g.size):
            lines.append(f"| {self.r_g[k]:+.2f} | {self.zeta[k]:.4f} | {self.lam[k]:.4f} | "
                         f"{self.lam_fit[k]:.4f} | {self.psi[k]:.4f} | {self.psi_fit[k]:.4f} |")
        lines += ["", "Start a fit from it with: `" + self.overrides() + "`"]
        return "\n".join(lines) + "\n"

    def overrides(self) -> str:
        """The start law as app overrides, e.g. for ``+experiment=thesis``."""
        return "law=linear_zeta " + " ".join(f"law.{k}={v:.6g}"
                                             for k, v in self.law.values.items())

    def scalars(self) -> dict[str, float]:
        return {**{f"start_{k}": v for k, v in self.law.values.items()},
                "rms_lam": self.rms_lam, "rms_psi": self.rms_psi}


def homogeneous_data(r_g_values: tuple[float, ...] = NADLER_R_G,
                     velocity_gradient: np.ndarray = SIMPLE_SHEAR
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(r_g, lam, psi, zeta)``, each ``(n,)``: eq. 2.15 and the steady-state ordering.

    Args:
        r_g_values: shape ratios (default: eq. 2.15's fitting ranges in steps of 0.1).
        velocity_gradient: the homogeneous flow, ``(3, 3)`` in 1/s (default simple shear
            ``u = y``; the steady state does not depend on its magnitude).
    """
    r_g = np.asarray(r_g_values, dtype=float)
    nadler = Nadler()
    lam = np.array([float(nadler(r, np.eye(3) / 3)[0]) for r in r_g])
    psi = np.array([float(nadler(r, np.eye(3) / 3)[1]) for r in r_g])
    ordering = np.array([float(zeta(homogeneous_steady_state(velocity_gradient, lam_k, psi_k)))
                         for lam_k, psi_k in zip(lam, psi, strict=True)])
    return r_g, lam, psi, ordering


def homogeneous_start(r_g_values: tuple[float, ...] = NADLER_R_G,
                      velocity_gradient: np.ndarray = SIMPLE_SHEAR) -> HomogeneousStart:
    """Fit eq. 3.21 to the homogeneous data of :func:`homogeneous_data` (least squares).

    ``lam`` is fitted as ``lam = (lam_a zeta + lam_b (1 - zeta)) r_g`` and ``psi`` as
    ``psi = (psi_a zeta + psi_b (1 - zeta)) |r_g| + psi_c``, each by linear least squares
    in its parameters (residuals in units of lam and psi).
    """
    r_g, lam, psi, ordering = homogeneous_data(r_g_values, velocity_gradient)
    lam_design = np.stack([ordering * r_g, (1.0 - ordering) * r_g], axis=1)
    (lam_a, lam_b), *_ = np.linalg.lstsq(lam_design, lam, rcond=None)
    psi_design = np.stack([ordering * np.abs(r_g), (1.0 - ordering) * np.abs(r_g),
                           np.ones_like(r_g)], axis=1)
    (psi_a, psi_b, psi_c), *_ = np.linalg.lstsq(psi_design, psi, rcond=None)
    law = LinearZeta(lam_a=lam_a, lam_b=lam_b, psi_a=psi_a, psi_b=psi_b, psi_c=psi_c)
    return HomogeneousStart(law=law, r_g=r_g, lam=lam, psi=psi, zeta=ordering,
                            lam_fit=lam_design @ [lam_a, lam_b],
                            psi_fit=psi_design @ [psi_a, psi_b, psi_c])
