"""Directions in parameter space named as combinations of a law's parameters (the flat and
determined directions of a local uncertainty)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

COMPONENT_TOL = 1e-3      # |coefficient| below this is left out of a direction's name


def rref_directions(basis: np.ndarray) -> tuple[np.ndarray, list[int]]:
    """Reduced row echelon form of the rows of ``basis`` ``(k, p)`` (partial pivoting over
    columns, preferring the first column of large coefficient) and the pivot columns."""
    R = np.array(basis, dtype=float)
    pivots: list[int] = []
    row = 0
    for col in range(R.shape[1]):
        if row >= R.shape[0]:
            break
        candidates = np.abs(R[row:, col])
        if candidates.max() < 0.1 * np.abs(R[row:]).max():
            continue
        best = row + int(np.argmax(candidates))
        R[[row, best]] = R[[best, row]]
        R[row] /= R[row, col]
        for other in range(R.shape[0]):
            if other != row:
                R[other] -= R[other, col] * R[row]
        pivots.append(col)
        row += 1
    return R[:len(pivots)], pivots


def name_direction(vector: np.ndarray, names: Sequence[str], digits: int = 3) -> str:
    """A direction in parameter space as a combination, e.g. ``"psi_a + psi_b - 0.634
    psi_c"`` for ``(0, 0, 1, 1, -0.634)`` (scaled so its first large coefficient is 1)."""
    v = np.asarray(vector, dtype=float)
    large = np.flatnonzero(np.abs(v) >= 0.1 * np.abs(v).max())
    v = v / v[large[0]]
    terms = []
    for coefficient, name in zip(v, names, strict=True):
        if abs(coefficient) < COMPONENT_TOL:
            continue
        sign = "-" if coefficient < 0 else "+"
        size = abs(coefficient)
        text = name if abs(size - 1.0) < 10 ** -digits else f"{size:.{digits}g} {name}"
        terms.append((sign, text))
    out = ("-" if terms[0][0] == "-" else "") + terms[0][1]
    return out + "".join(f" {sign} {text}" for sign, text in terms[1:])

