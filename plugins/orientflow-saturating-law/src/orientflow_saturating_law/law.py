"""A parameter law nonlinear in both the ordering zeta and the shape ratio r_g.

The thesis's future work (section 5.2) asks for laws beyond linear in zeta.  This one also
keeps the model in the range the thesis expects (eq. 3.20: ``|lam| < 1``, ``psi > 0``) for
every parameter value inside the bounds, which the linear-zeta law of Table 4.1 does not:

    lam = tanh(r_g (lam_a + lam_b (1 - zeta)^2))
    psi = psi_a exp(-psi_r r_g^2) (1 + psi_b (1 - zeta)^2)

With ``lam_b = psi_b = 0`` it is an A-independent law shaped like Nadler et al.'s (eq. 2.15):
``lam_a = 1.83`` matches Nadler's lam for rice (r_g = 0.634) and ``psi_a = 0.85``,
``psi_r = 4`` are Nadler's psi.  ``lam_b`` and ``psi_b`` let poorly ordered regions (small
zeta) align faster or diffuse more.
"""

from __future__ import annotations

import numpy as np

from orientflow.laws import Law, LawInputs, Parameter


class SaturatingZeta(Law):
    """``lam = tanh(r_g (lam_a + lam_b (1 - zeta)^2))``,
    ``psi = psi_a exp(-psi_r r_g^2) (1 + psi_b (1 - zeta)^2)``, zeta = zeta(A) per node.

    Bounds keep ``psi > 0`` (``psi_a > 0``, ``psi_b > -1``); ``|lam| < 1`` holds always.
    """

    parameters = {
        "lam_a": Parameter(1.83, 0.0, 10.0),
        "lam_b": Parameter(0.0, -5.0, 5.0),
        "psi_a": Parameter(0.85, 1e-3, 5.0),
        "psi_r": Parameter(4.0, 0.0, 20.0),
        "psi_b": Parameter(0.0, -0.99, 5.0),
    }
    # What compute() reads (orientflow.laws.INPUTS); reading anything else fails naming it.
    inputs = ("r_g", "zeta")

    def compute(self, x: LawInputs) -> tuple[np.ndarray, np.ndarray]:
        """``(lam, psi)`` over the nodes of ``x`` (zeta's shape)."""
        v, r_g = self.values, x.r_g
        disorder = (1.0 - x.zeta) ** 2
        lam = np.tanh(r_g * (v["lam_a"] + v["lam_b"] * disorder))
        psi = v["psi_a"] * np.exp(-v["psi_r"] * r_g**2) * (1.0 + v["psi_b"] * disorder)
        return lam, psi
