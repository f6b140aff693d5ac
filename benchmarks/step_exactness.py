"""One semi-Lagrangian reaction step against the exact frozen-coefficient solution (issue 21).

For ``|D'| t`` from 0.01 to 100 (the one-step test's grid and the issue's 0.71, 2.1, 7.1 and
70.7), one reaction step of the numpy path, in the planar and the general space, against
the 9 x 9 matrix exponential of the same linear operator on ``B`` (``A = B / tr B``), over
the flows, laws and starts of ``tests/test_semi_lagrangian_step.py`` (whose reference this
reuses, so the benchmark measures what the test bounds): the largest error in A (absolute,
and relative to the largest entry of the exact A), the largest error in zeta, and the
smallest zeta of the step beside the exact one (a collapsed step would give 0).

Usage:

    .venv/bin/python benchmarks/step_exactness.py

Prints the markdown table (also written to benchmarks/out/step_exactness.md).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from _common import header, markdown_table, publish, quick_argument

from orientflow.tensors import zeta

# The test's exact reference and its one-step call: one definition serves both.
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import test_semi_lagrangian_step as one_step  # noqa: E402

ISSUE_DEV_T = [0.71, 2.1, 7.1, 70.7]


def _deviatoric_norm(L: np.ndarray) -> float:
    D = 0.5 * (L + L.T)
    return float(np.linalg.norm(D - np.trace(D) / 3.0 * np.eye(3)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    quick_argument(parser)
    args = parser.parse_args()
    dev_t = np.unique(np.concatenate([one_step.DEV_T, ISSUE_DEV_T]))
    flows = dict(one_step.FLOWS)
    parameters = one_step.PARAMETERS
    if args.quick:  # one flow, one law, three step lengths
        dev_t, flows, parameters = dev_t[[0, 8, -1]], {"simple shear": flows["simple shear"]}, \
            parameters[:1]
    error = np.zeros(dev_t.size)
    relative, zeta_error = np.zeros(dev_t.size), np.zeros(dev_t.size)
    zeta_step, zeta_exact = np.full(dev_t.size, np.inf), np.full(dev_t.size, np.inf)
    for L in flows.values():
        t = dev_t / _deviatoric_norm(L)
        for lam, psi in parameters:
            starts = np.array(one_step.STARTS)
            exact_all = np.array([one_step._exact(starts, L, lam, psi, time) for time in t])
            for A0, exact in zip(one_step.STARTS, np.swapaxes(exact_all, 0, 1), strict=True):
                for planar in (True, False):
                    step = one_step._numpy_step(A0, L, lam, psi, t, planar)
                    gap = np.abs(step - exact).max(axis=(-1, -2))
                    error = np.maximum(error, gap)
                    relative = np.maximum(relative, gap / np.abs(exact).max(axis=(-1, -2)))
                    zeta_error = np.maximum(zeta_error, np.abs(zeta(step) - zeta(exact)))
                    zeta_step = np.minimum(zeta_step, zeta(step))
                    zeta_exact = np.minimum(zeta_exact, zeta(exact))
    rows = [[f"{d:.3g}", f"{e:.1e}", f"{r:.1e}", f"{z:.1e}", f"{s:.4f}", f"{x:.4f}"]
            for d, e, r, z, s, x in zip(dev_t, error, relative, zeta_error, zeta_step,
                                        zeta_exact, strict=True)]
    table = markdown_table(["|D'| t", "max error in A", "relative to max |A_exact|",
                            "max error in zeta", "min zeta (step)", "min zeta (exact)"], rows)
    # The issue's case: simple shear, Nadler's rice law, from isotropic.
    L = one_step.FLOWS["simple shear"]
    lam, psi = one_step.PARAMETERS[0]
    t = np.array([70.7]) / _deviatoric_norm(L)
    start = np.eye(3) / 3.0
    case = (f"Simple shear, Nadler's rice law, from isotropic, |D'| t = 70.7: zeta "
            f"{float(zeta(one_step._numpy_step(start, L, lam, psi, t, True))[0]):.4f} "
            f"(exact {float(zeta(one_step._exact(start[None], L, lam, psi, t[0]))[0]):.4f}).")
    text = "\n".join([*header(".venv/bin/python benchmarks/step_exactness.py"), table, "",
                      case]) + "\n"
    publish(text, None if args.quick else "step_exactness.md")


if __name__ == "__main__":
    main()
