"""The parameter law of Nadler et al. (2018), thesis eq. 2.15."""

from __future__ import annotations

import numpy as np

from orientflow.laws.base import Law
from orientflow.laws.inputs import LawInputs


class Nadler(Law):
    """``lam = (2/pi) atan(5.5 r_g)``, ``psi = 0.85 exp(-4 r_g^2)``.

    Fitted on DEM simple shear for r_g in [-0.6, -0.2] and [0.2, 0.7]; no free parameters.
    """

    parameters = {}
    inputs = ("r_g",)

    def compute(self, x: LawInputs) -> tuple[np.ndarray, np.ndarray]:
        r_g = x.r_g
        lam = 2.0 / np.pi * np.arctan(5.5 * r_g)
        psi = 0.85 * np.exp(-4.0 * r_g**2)
        return np.asarray(lam), np.asarray(psi)
