"""The thesis-faithful baseline: backward Euler with ``scipy.optimize.fsolve`` per row.

It exists to be measured against (MATLAB's fsolve in the thesis): fsolve (MINPACK hybrd)
builds a dense finite-difference Jacobian of the whole row, O((nx m)^2) work per row.
"""

from __future__ import annotations

import numpy as np

from orientflow.errors import ConfigError
from orientflow.schemes.base import StatelessScheme, StepResult
from orientflow.schemes.problem import RowProblem
from orientflow.schemes.spaces import PreparedRow


class ImplicitFsolve(StatelessScheme):
    """Backward Euler in y, each row's system solved by ``fsolve`` with its defaults.

    Args:
        tol: fsolve's ``xtol`` (relative).
    """

    name = "implicit_fsolve"
    order = 1
    implicit = True

    def __init__(self, tol: float = 1e-10) -> None:
        if not (isinstance(tol, (int, float)) and np.isfinite(tol) and tol > 0):
            raise ConfigError(f"scheme tol must be a finite number > 0, got {tol!r}")
        self.tol = float(tol)

    def options(self) -> dict[str, float]:
        return {"tol": self.tol}

    def step(self, problem: RowProblem, s_old: np.ndarray, old: PreparedRow,
             new: PreparedRow, h: float, state: None) -> tuple[StepResult, None]:
        shape = s_old.shape

        def residual(flat: np.ndarray) -> np.ndarray:
            s = flat.reshape(shape)
            return (s - s_old - h * problem.G(s, *new)).ravel()

        from scipy.optimize import fsolve  # lazily: scipy.optimize is slow to import

        solution, info, status, message = fsolve(residual, s_old.ravel(), xtol=self.tol,
                                                 full_output=True)
        worst = int(np.argmax(np.abs(info["fvec"]).reshape(shape).max(axis=1)))
        return StepResult(solution.reshape(shape), int(info["nfev"]), status == 1,
                          "" if status == 1 else f"fsolve: {message}", worst), None
