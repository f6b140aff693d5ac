"""The truth law of the packaged SYNTHETIC scenes: a nonlinear law of their own.

It is deliberately none of the laws orientflow ships (Nadler et al., linear-zeta, the
example plugin's saturating law): every shipped law only approximates it, so comparing them
on the packaged scenes means something, and a fit cannot reach the noise floor by
construction.  It lives with the scene generator and is not registered as a law of the app
(``conf/law/``): it is for validation of the scenes, not a model to use.

    s(zeta)   = lam_0 + lam_1 zeta
    lam       = r_g s / sqrt(1 + (r_g s)^2)                      (|lam| < 1, sign of r_g)
    psi       = psi_0 + psi_1 (1 - zeta)^psi_q / (1 + psi_r r_g^2)   (psi >= psi_0 > 0)

``lam`` saturates algebraically in ``r_g s`` (neither Nadler's atan nor a tanh) and grows with
the ordering (ordered regions align harder); ``psi`` decays with the ordering as a power
(diffusion is strongest where grains are disordered) and with the grain's elongation.  Both
are nonlinear in zeta and in r_g and stay inside the thesis's expectation (eq. 3.20).
"""

from __future__ import annotations

import numpy as np

from orientflow.laws.base import Law, Parameter
from orientflow.laws.inputs import LawInputs


class SceneTruth(Law):
    """``lam = r_g s / sqrt(1 + (r_g s)^2)`` with ``s = lam_0 + lam_1 zeta``;
    ``psi = psi_0 + psi_1 (1 - zeta)^psi_q / (1 + psi_r r_g^2)``; zeta = zeta(A) per node.

    Defaults are the packaged scenes' truth.  Bounds keep ``|lam| < 1`` and ``psi > 0``.
    """

    parameters = {
        "lam_0": Parameter(3.0, 0.0, 10.0),
        "lam_1": Parameter(2.5, -2.0, 10.0),
        "psi_0": Parameter(0.1, 1e-3, 2.0),
        "psi_1": Parameter(1.0, 0.0, 5.0),
        "psi_q": Parameter(1.5, 0.5, 4.0),
        "psi_r": Parameter(4.0, 0.0, 20.0),
    }
    inputs = ("r_g", "zeta")

    def compute(self, x: LawInputs) -> tuple[np.ndarray, np.ndarray]:
        """``(lam, psi)``, each of the nodes' shape, from ``r_g`` and the ordering zeta."""
        v, r_g = self.values, x.r_g
        ordering = np.clip(x.zeta, 0.0, 1.0)
        stretch = r_g * (v["lam_0"] + v["lam_1"] * ordering)
        lam = stretch / np.sqrt(1.0 + stretch**2)
        psi = v["psi_0"] + v["psi_1"] * (1.0 - ordering) ** v["psi_q"] / (1.0 + v["psi_r"]
                                                                          * r_g**2)
        return lam, psi


DEFAULT_TRUTH = SceneTruth()
