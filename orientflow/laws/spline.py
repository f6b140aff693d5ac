"""A data-driven parameter law: lam and psi as smooth splines of the ordering zeta.

Instead of choosing a formula, let the data say what shape the law should have: the fit
parameters are the values of ``lam / r_g`` and of ``psi`` at a few fixed knots in zeta
(docs/laws.md), bounded, joined by a shape-preserving cubic (``shape="monotone"``, PCHIP:
no overshoot between knots, monotone where the knot values are) or a natural cubic spline
(``shape="free"``).  A smoothness penalty on the knot values' second differences, added to
the fit objective through :meth:`Law.penalty`, keeps neighbouring knots from fitting noise.

The dependence on r_g is the linear-zeta law's (docs/model.md section 2): lam scales with
r_g, psi does not, so rice and lentils fitted jointly share one pair of curves.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from orientflow.errors import ConfigError
from orientflow.laws.base import Law, Parameter
from orientflow.laws.inputs import LawInputs

KNOTS = (0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0)  # zeta at the knots
# Defaults: Nadler's law for rice (lam / r_g = 0.823 / 0.634, psi = 0.85 exp(-4 r_g^2)).
_LAM_DEFAULT, _PSI_DEFAULT = 1.3, 0.17


def _knot_parameters(prefix: str, default: float, lower: float, upper: float
                     ) -> dict[str, Parameter]:
    return {f"{prefix}{k}": Parameter(default, lower, upper) for k in range(len(KNOTS))}


class Spline(Law):
    """``lam = r_g f(zeta)``, ``psi = g(zeta)``; f, g cubic through the knot values
    ``lam0..lam3`` and ``psi0..psi3`` at zeta = 0, 1/3, 2/3, 1.

    Args:
        smoothness: weight of the penalty ``sum (second differences)^2`` of each curve's
            knot values, in units of the fit objective (0 switches it off).
        shape: ``"monotone"`` (PCHIP, shape-preserving) or ``"free"`` (natural cubic).
        **values: the knot values (bounds: f in [0, 4], g in [0, 3], so psi >= 0 and the
            semi-Lagrangian march stays realisable).
    """

    parameters = {**_knot_parameters("lam", _LAM_DEFAULT, 0.0, 4.0),
                  **_knot_parameters("psi", _PSI_DEFAULT, 0.0, 3.0)}
    inputs = ("r_g", "zeta")

    def __init__(self, smoothness: float = 0.01, shape: str = "monotone",
                 **values: float) -> None:
        super().__init__(**values)
        if shape not in ("monotone", "free"):
            raise ConfigError(f"law Spline: shape must be 'monotone' or 'free', got {shape!r}")
        if not (np.isfinite(smoothness) and smoothness >= 0):
            raise ConfigError(f"law Spline: smoothness must be a number >= 0, got "
                              f"{smoothness!r}")
        # Imported here: scipy.interpolate pulls in scipy.optimize and more, about 0.25 s of
        # CPU that a run with another law need not pay (docs/speed.md).
        from scipy.interpolate import CubicSpline, PchipInterpolator

        self.smoothness, self.shape = float(smoothness), shape
        knots = np.asarray(KNOTS)
        self.lam_knots = np.array([self.values[f"lam{k}"] for k in range(len(KNOTS))])
        self.psi_knots = np.array([self.values[f"psi{k}"] for k in range(len(KNOTS))])
        if shape == "monotone":
            self._f, self._g = (PchipInterpolator(knots, y) for y in (self.lam_knots,
                                                                      self.psi_knots))
        else:
            self._f, self._g = (CubicSpline(knots, y, bc_type="natural") for y in (
                self.lam_knots, self.psi_knots))

    def with_vector(self, vector: np.ndarray) -> Spline:
        """The same law (smoothness, shape) with the knot values of ``vector``."""
        return type(self)(smoothness=self.smoothness, shape=self.shape,
                          **dict(zip(self.parameters, map(float, vector), strict=True)))

    def options(self) -> dict[str, Any]:
        return {"smoothness": self.smoothness, "shape": self.shape}

    def penalty(self) -> float:
        """``smoothness * sum(second differences of the knot values)^2`` over both curves."""
        curvature = np.diff(self.lam_knots, 2) ** 2 + np.diff(self.psi_knots, 2) ** 2
        return self.smoothness * float(curvature.sum())

    def curves(self, zeta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(f(zeta), g(zeta))``: lam / r_g and psi at orderings ``zeta`` in [0, 1]."""
        ordering = np.clip(zeta, 0.0, 1.0)
        return self._f(ordering), self._g(ordering)

    def compute(self, x: LawInputs) -> tuple[np.ndarray, np.ndarray]:
        """``(lam, psi)`` over the nodes of ``x`` (zeta's shape)."""
        f, g = self.curves(x.zeta)
        return x.r_g * f, g

    def compiled_form(self) -> tuple[str, np.ndarray] | None:
        """``("piecewise_cubic", [n_knots, knots, f's coefficients, g's coefficients])``:
        the two curves' local cubics ``(4, n_knots - 1)`` (scipy's ``PPoly`` layout, highest
        power first), flattened row-major (see :meth:`Law.compiled_form`)."""
        if not self._computes_as(Spline) or type(self).curves is not Spline.curves:
            return None
        knots = np.asarray(self._f.x, dtype=float)
        return "piecewise_cubic", np.concatenate([[knots.size], knots, np.ravel(self._f.c),
                                                  np.ravel(self._g.c)])
