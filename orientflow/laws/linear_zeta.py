"""The thesis's linear-zeta generalisation of the parameter law, eq. 3.21."""

from __future__ import annotations

import numpy as np

from orientflow.laws.base import Law, Parameter
from orientflow.laws.inputs import LawInputs


class LinearZeta(Law):
    """``lam = (lam_a zeta + lam_b (1 - zeta)) r_g``,
    ``psi = (psi_a zeta + psi_b (1 - zeta)) |r_g| + psi_c``, with ``zeta = zeta(A)`` per node.

    Defaults are the fitted values of thesis Table 4.1.  Bounds are wide, only to keep an
    optimizer in a region where the model is meaningful; the thesis's own expectation
    (eq. 3.20: |lam| < 1, psi > 0) is not imposed here because Table 4.1 violates it.
    """

    parameters = {
        "lam_a": Parameter(0.17609, -5.0, 5.0),
        "lam_b": Parameter(2.1336, -5.0, 5.0),
        "psi_a": Parameter(-1.1723, -5.0, 5.0),
        "psi_b": Parameter(-1.4416, -5.0, 5.0),
        "psi_c": Parameter(1.3951, -5.0, 5.0),
    }
    inputs = ("r_g", "zeta")

    def compute(self, x: LawInputs) -> tuple[np.ndarray, np.ndarray]:
        r_g, ordering = x.r_g, x.zeta
        v = self.values
        # (a zeta + b (1 - zeta)) r = b r + (a - b) r zeta: two array operations, not five.
        lam = (v["lam_a"] - v["lam_b"]) * r_g * ordering
        lam += v["lam_b"] * r_g
        psi = (v["psi_a"] - v["psi_b"]) * abs(r_g) * ordering
        psi += v["psi_b"] * abs(r_g) + v["psi_c"]
        return lam, psi

    def compiled_form(self) -> tuple[str, np.ndarray] | None:
        """``("linear_zeta", [lam_a, lam_b, psi_a, psi_b, psi_c])`` (see
        :meth:`Law.compiled_form`)."""
        if not self._computes_as(LinearZeta):
            return None
        return "linear_zeta", self.vector()
