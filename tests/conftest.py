"""Shared fixtures of the test suite.  Add fixtures; do not rewrite others'."""

from __future__ import annotations

import numpy as np
import pytest

from orientflow.laws import Law, Parameter


class FixedLaw(Law):
    """Constant ``(lam, psi)``: the law of the exact results (Jeffery orbits, linearisation)."""

    parameters = {"lam": Parameter(0.5, -1.0, 1.0), "psi": Parameter(0.0, 0.0, 10.0)}
    depends_on_A = False

    def evaluate(self, r_g, A):
        return np.asarray(self.values["lam"]), np.asarray(self.values["psi"])


@pytest.fixture
def fixed_law():
    """The class :class:`FixedLaw`: ``fixed_law(lam=..., psi=...)``."""
    return FixedLaw


def random_orientation(rng: np.random.Generator, size: tuple[int, ...] = ()) -> np.ndarray:
    """Random realisable orientation tensors ``(*size, 3, 3)``: symmetric, PSD, trace 1."""
    X = rng.normal(size=(*size, 3, 3))
    A = X @ np.swapaxes(X, -1, -2)
    return A / np.trace(A, axis1=-2, axis2=-1)[..., None, None]


@pytest.fixture
def random_A():
    """The function :func:`random_orientation`."""
    return random_orientation
