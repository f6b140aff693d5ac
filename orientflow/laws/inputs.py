"""What a parameter law may read: the documented inputs and the object that carries them.

A law declares the names it reads (``Law.inputs``) from :data:`INPUTS`; the solver builds one
:class:`LawInputs` per evaluation holding only those, each computed on first read.  Reading a
name the law did not declare raises :class:`UndeclaredInputError` naming it, so a law cannot
silently see a default (docs/model.md section 2; the quantities are those of section 1).

Shapes: the node axes ``(...)`` are those of ``A`` ``(..., 3, 3)`` (a row ``(nx,)``, a row
stacked with shifted copies ``(m + 1, nx)``, or a batch ``(G, nx)``); kinematic fields
broadcast against them.  Rates are in 1/s.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from orientflow.errors import ConfigError
from orientflow.tensors import ISOTROPIC, zeta

# name -> what it is (shown in error messages and in docs/laws.md).
INPUTS: dict[str, str] = {
    "r_g": "the grain's shape ratio (scalar, or a (G, 1) column in a batch)",
    "A": "the orientation tensor, shape (..., 3, 3)",
    "zeta": "the ordering sqrt(3/2) |A - I/3|_F of A, 0 isotropic .. 1 aligned, shape (...)",
    "ordering_2d": "the in-plane ordering of A's 2x2 block, (a1 - a2)/(a1 + a2) of its "
                   "eigenvalues, 0 .. 1, shape (...)",
    "eigenvalues": "A's eigenvalues in ascending order, shape (..., 3)",
    "strain_rate": "|D'|, the Frobenius norm of the deviatoric rate of deformation, 1/s",
    "vorticity": "|W|, the Frobenius norm of the vorticity tensor skew(L), 1/s",
    "flow_type": "(|D'| - |W|) / (|D'| + |W|): -1 rigid rotation, 0 simple shear, "
                 "1 pure extension (0 where the flow is at rest)",
}
# Inputs that depend on the orientation (the law is evaluated per node, step and row).
ORIENTATION_INPUTS = frozenset({"A", "zeta", "ordering_2d", "eigenvalues"})
# Inputs that depend on the local kinematics (the solver supplies them per row).
FLOW_INPUTS = frozenset({"strain_rate", "vorticity", "flow_type"})


class UndeclaredInputError(ConfigError):
    """A law read an input it did not declare (or an unknown one); the message names it."""


def check_declared(law_name: str, names: Iterable[str]) -> frozenset[str]:
    """The declared names as a set; an unknown name is a :class:`ConfigError`."""
    names = frozenset(names)
    unknown = sorted(names - set(INPUTS))
    if unknown:
        raise ConfigError(f"law {law_name} declares unknown input(s) {unknown}; the inputs "
                          f"are {list(INPUTS)}")
    return names


@dataclass(frozen=True)
class FlowRow:
    """The kinematic inputs at the nodes of one (possibly interpolated) row, each ``(nx,)``
    (or ``(G, nx)`` for a batch of problems), 1/s except the flow type (dimensionless)."""

    strain_rate: np.ndarray
    vorticity: np.ndarray
    flow_type: np.ndarray

    @classmethod
    def from_gradient(cls, L: np.ndarray) -> FlowRow:
        """From velocity gradients ``L`` ``(..., 3, 3)`` in 1/s (docs/model.md section 1):
        ``|D'|``, ``|W|`` (Frobenius norms) and the flow type ``(|D'| - |W|) / (|D'| + |W|)``.

        Summed over the components (each pair of off-diagonal entries once) rather than
        through ``sym``/``skew`` arrays: the same quantities to round-off, without six
        ``(..., 3, 3)`` temporaries (a thesis-size field: about 0.3 against 2 ms of a
        compiled solve's 7-10 ms).
        """
        L = np.asarray(L, dtype=float)
        diagonal = [L[..., a, a] for a in range(3)]
        trace = diagonal[0] + diagonal[1] + diagonal[2]
        squares = diagonal[0] ** 2 + diagonal[1] ** 2 + diagonal[2] ** 2 - trace**2 / 3.0
        rotation = np.zeros_like(trace)
        for a, b in ((0, 1), (0, 2), (1, 2)):
            upper, lower = L[..., a, b], L[..., b, a]
            squares = squares + 0.5 * (upper + lower) ** 2  # 2 D_ab^2
            rotation = rotation + 0.5 * (upper - lower) ** 2  # 2 W_ab^2
        strain = np.sqrt(np.maximum(squares, 0.0))
        spin = np.sqrt(rotation)
        total = strain + spin
        flow_type = np.where(total > 0.0, (strain - spin) / np.where(total > 0.0, total, 1.0),
                             0.0)
        return cls(strain, spin, flow_type)

    def interpolate(self, other: FlowRow, fraction: float) -> FlowRow:
        """Linear in y between this row (0) and ``other`` (1), as the march's coefficients."""
        if fraction == 0.0:
            return self
        if fraction == 1.0:
            return other
        return FlowRow(*((1.0 - fraction) * a + fraction * b for a, b in (
            (self.strain_rate, other.strain_rate), (self.vorticity, other.vorticity),
            (self.flow_type, other.flow_type))))


class LawInputs:
    """The inputs one law evaluation may read, computed lazily, only the declared ones.

    Args:
        law_name: for messages.
        declared: the names the law declared (a subset of :data:`INPUTS`).
        r_g: shape ratio.
        A: orientation tensors ``(..., 3, 3)``, or None when the caller has none (a law
            that declares no orientation input is evaluated once per scene).
        flow: the row's kinematic inputs, or None when the caller has none.
    """

    __slots__ = ("_law", "_declared", "_r_g", "_A", "_flow", "_cache")

    def __init__(self, law_name: str, declared: frozenset[str], r_g, A: np.ndarray | None,
                 flow: FlowRow | None = None) -> None:
        self._law, self._declared = law_name, declared
        self._r_g, self._A, self._flow = r_g, A, flow
        self._cache: dict[str, object] = {}

    def _read(self, name: str):
        if name not in self._declared:
            raise UndeclaredInputError(
                f"law {self._law} read the input {name!r} without declaring it; add it to "
                f"the law's inputs (inputs = {tuple(sorted(self._declared | {name}))})")
        return name

    def __getattr__(self, name: str):
        if name.startswith("_"):
            raise AttributeError(name)
        if name not in INPUTS:
            raise UndeclaredInputError(
                f"law {self._law} read {name!r}, which is not a law input; the inputs are "
                f"{list(INPUTS)}")
        self._read(name)
        cache = self._cache
        if name not in cache:
            cache[name] = self._compute(name)
        return cache[name]

    def _compute(self, name: str):
        if name == "r_g":
            return self._r_g
        if name in FLOW_INPUTS:
            if self._flow is None:
                raise UndeclaredInputError(
                    f"law {self._law} reads {name!r} but this evaluation has no kinematics "
                    "(evaluate it through orientflow.solve, or pass flow=FlowRow(...))")
            return getattr(self._flow, name)
        A = self._A if self._A is not None else ISOTROPIC
        if name == "A":
            return A
        if name == "zeta":
            return zeta(A)
        if name == "eigenvalues":
            return np.linalg.eigvalsh(A)
        # ordering_2d: the 2x2 in-plane block's (a1 - a2) / (a1 + a2), closed form.
        a11, a22, a12 = A[..., 0, 0], A[..., 1, 1], A[..., 0, 1]
        trace = a11 + a22
        spread = np.sqrt((a11 - a22) ** 2 + 4.0 * a12**2)
        return np.where(trace > 0.0, spread / np.where(trace > 0.0, trace, 1.0), 0.0)
