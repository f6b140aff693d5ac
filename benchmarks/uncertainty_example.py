"""Local uncertainty of the twins of tests/test_uncertainty.py at the truth: one grain (a
flat direction) and two grains (all determined), sandwich against Gauss-Newton s.e.

    .venv/bin/python benchmarks/uncertainty_example.py
"""

from __future__ import annotations

import numpy as np

from orientflow.fitting import uncertainty
from orientflow.fitting.driver import fit
from orientflow.laws import LinearZeta
from orientflow.optimizers import NelderMead

TRUTH = LinearZeta(lam_a=0.6, lam_b=1.2, psi_a=-0.5, psi_b=-1.0, psi_c=1.1)
SOLVE = {"scheme": "crank_nicolson_linear"}


class Replay(NelderMead):
    """Evaluates the truth only: the local analysis at a chosen point."""

    name = "nelder_mead"

    def _run(self, evaluations, x0, lower, upper):
        evaluations.batch(x0[None, :])
        return "replayed"


def main() -> None:
    for label, cases, seed in (("one grain (rice)", [("rice", 0.634, 10.0)], 1),
                               ("two grains (rice, lentil)", [("rice", 0.634, 10.0),
                                                              ("lentil", -0.475, 10.0)], 2)):
        scenes = uncertainty.twin_scenes(TRUTH, cases, noise=0.02, seed=seed,
                                         solve_options=SOLVE)
        result = fit(scenes, TRUTH, Replay(budget=1), solve_options=SOLVE,
                     progress_interval_s=None)
        local = result.uncertainty
        print(f"## {label}, mean Err at the truth\n\n{local.summary()}\n")
        print(local.table_markdown())
        for warning in local.warnings():
            print(f"- {warning}")
        gn = np.sqrt(np.diag(local.covariance_gauss_newton))
        with np.errstate(invalid="ignore"):
            print(f"\nsandwich / Gauss-Newton s.e.: {np.round(local.standard_errors / gn, 2)}"
                  f"; {local.n_evaluations} law evaluations, {local.wall_time_s:.2f} s\n")


if __name__ == "__main__":
    main()
