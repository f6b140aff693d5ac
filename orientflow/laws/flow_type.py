"""A parameter law that sees the flow: lam and psi depend on the flow-type parameter.

Why: Nadler et al.'s law (docs/model.md section 2) was fitted to discrete-element
simulations of simple shear, a single flow type, yet a hopper flow ranges from nearly pure
extension on the axis above the outlet to shear near the stagnant zones.  The thesis's
future work (section 5.2, "Orientation of rod-like grains in hopper flows", the MSc thesis
orientflow implements) asks for parameters that depend on "the rate of deformation".  This
law keeps a Nadler-shaped law at simple shear (flow type 0) and lets an optimizer ask the
data whether grains align faster (``lam_f``) or are knocked out of alignment more or less
(``psi_f``) where the flow is extensional (flow type -> 1) or rotational (-> -1).
"""

from __future__ import annotations

import numpy as np

from orientflow.laws.base import Law, Parameter
from orientflow.laws.inputs import LawInputs


class FlowType(Law):
    """``lam = tanh(r_g (lam_a + lam_b (1 - zeta) + lam_f xi))``,
    ``psi = psi_a exp(-psi_r r_g^2) (1 + psi_f xi)``, with the flow type
    ``xi = (|D'| - |W|) / (|D'| + |W|)`` (-1 rotation, 0 simple shear, 1 extension) and the
    ordering ``zeta`` at each node.

    The defaults are Nadler's law at every flow type to within 0.3 % for rice (r_g = 0.634:
    ``tanh(1.83 r_g) = 0.821`` vs ``(2/pi) atan(5.5 r_g) = 0.823``; psi is Nadler's).
    The bounds keep ``|lam| < 1`` and ``psi > 0`` for every value inside; the sign part of
    thesis eq. 3.20 (``lam r_g > 0``) holds where ``lam_a + lam_b (1 - zeta) + lam_f xi > 0``
    (always at the defaults; a fit with ``fit.constraints=penalty`` keeps it).
    """

    parameters = {
        "lam_a": Parameter(1.83, 0.0, 10.0),
        "lam_b": Parameter(0.0, -5.0, 5.0),
        "lam_f": Parameter(0.0, -5.0, 5.0),
        "psi_a": Parameter(0.85, 1e-3, 5.0),
        "psi_r": Parameter(4.0, 0.0, 20.0),
        "psi_f": Parameter(0.0, -0.99, 0.99),
    }
    inputs = ("r_g", "zeta", "flow_type")

    def compute(self, x: LawInputs) -> tuple[np.ndarray, np.ndarray]:
        """``(lam, psi)`` over the nodes of ``x`` (the broadcast shape of zeta and xi)."""
        v, r_g, xi = self.values, x.r_g, x.flow_type
        lam = np.tanh(r_g * (v["lam_a"] + v["lam_b"] * (1.0 - x.zeta) + v["lam_f"] * xi))
        psi = v["psi_a"] * np.exp(-v["psi_r"] * r_g**2) * (1.0 + v["psi_f"] * xi)
        return lam, psi

    def compiled_form(self) -> tuple[str, np.ndarray] | None:
        """``("flow_type", [lam_a, lam_b, lam_f, psi_a, psi_r, psi_f])`` (see
        :meth:`Law.compiled_form`)."""
        if not self._computes_as(FlowType):
            return None
        return "flow_type", self.vector()
