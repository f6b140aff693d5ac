"""State spaces whose model closes ``A4 : D`` with another closure than the quadratic one.

Eq. 2.12 with a closure C (:mod:`orientflow.closures`) is the quadratic model plus
``lam c(A, D)``, ``c = 2 [(A:D) A - C(A, D)]`` (:func:`orientflow.closures.closure_correction`),
so a closed space is the planar or general space with that term added to the bracket (and
so to the rate, and to the law's Jacobian term through the bracket) and its derivative
added to the Jacobian.  :func:`with_closure` gives the space of a solve: the space itself
for the quadratic closure (not a copy: that march is the thesis's, bit for bit), else its
closed twin, still an instance of the space it extends, so a scheme tells planar from
general as before.

The schemes that step the rate (explicit, Heun, implicit, Crank-Nicolson, fsolve) use the
closed rate as it is.  The schemes whose step is exact in the unnormalised ``B`` only for
the quadratic closure (semi-Lagrangian, the linearised theta methods) call
:func:`frozen_operator`: the term frozen at a state ``A*`` is linear in B,
``dB/dt = K B + lam c(A*) tr(B)``, so it joins their operator; docs/model.md section 11
says what each scheme then guarantees.
"""

from __future__ import annotations

import numpy as np

from orientflow.closures import Closure, closure_correction, closure_named
from orientflow.schemes.spaces import GeneralSpace, PlanarSpace, RowCoefficients, Space

# Step of the one-sided differences of the closure term's Jacobian: the term is smooth in A
# (polynomial, or a fitted polynomial of A's eigenvalues), and a Newton step needs its
# Jacobian only to converge, not to set the solution.
_JACOBIAN_STEP = 1e-7


class _ClosureTerms(Space):
    """The closure's term added to a space's model; mixed in before the space's class."""

    closure_name: str
    closure: Closure

    def __init__(self, closure_name: str) -> None:
        self.closure_name = closure_name
        self.closure = closure_named(closure_name)

    def strain(self, prepared) -> np.ndarray:
        """D ``(..., 3, 3)`` (1/s) of a row the space prepared."""
        raise NotImplementedError

    def closure_term(self, s: np.ndarray, D: np.ndarray) -> np.ndarray:
        """``c(A, D)`` packed, shape of ``s`` ``(..., m)``, at packed states ``s`` and
        strain rates ``D`` ``(..., 3, 3)``; in the units of D (c is linear in D)."""
        # A Newton iterate can stray far outside the realisable set, where IBOF's fitted
        # polynomials overflow: the non-finite result is the divergence the policy reports.
        with np.errstate(over="ignore", invalid="ignore"):
            return self.pack(closure_correction(self.unpack(s), D, self.closure))

    def closure_jacobian(self, s: np.ndarray, D: np.ndarray) -> np.ndarray:
        """``dc/ds`` ``(nx, m, m)`` (output, input) by one-sided differences, one batched
        evaluation of the ``m`` shifted rows."""
        m = s.shape[-1]
        shifted = np.broadcast_to(s, (m + 1, *s.shape)).copy()
        components = np.arange(m)
        shifted[components + 1, ..., components] += _JACOBIAN_STEP
        terms = self.closure_term(shifted, D)
        return np.moveaxis((terms[1:] - terms[0]) / _JACOBIAN_STEP, 0, -1)

    # The quadratic spaces' shortcuts (K folded with a constant lam, psi) leave the term
    # out, so the closed space takes the generic paths, built on stretch_and_rhs.
    def rhs(self, s, prepared, lam, psi) -> np.ndarray:
        return self.stretch_and_rhs(s, prepared, lam, psi)[1]

    def slope(self, s, prepared, row: RowCoefficients, lam, psi, ds_dx) -> np.ndarray:
        return Space.slope(self, s, prepared, row, lam, psi, ds_dx)

    def slope_jacobian(self, s, prepared, row: RowCoefficients, lam, psi) -> np.ndarray:
        return Space.slope_jacobian(self, s, prepared, row, lam, psi)

    def stretch_and_rhs(self, s, prepared, lam, psi) -> tuple[np.ndarray, np.ndarray]:
        stretch, F = super().stretch_and_rhs(s, prepared, lam, psi)  # type: ignore[safe-super]
        term = self.closure_term(s, self.strain(prepared))
        lam_nodes = lam if np.ndim(lam) == 0 else np.asarray(lam)[..., None]
        return stretch + term, F + lam_nodes * term

    def jacobian(self, s, prepared, lam, psi) -> np.ndarray:
        J = super().jacobian(s, prepared, lam, psi)  # type: ignore[safe-super]
        lam_nodes = lam if np.ndim(lam) == 0 else np.asarray(lam)[..., None, None]
        return J + lam_nodes * self.closure_jacobian(s, self.strain(prepared))


class ClosedPlanarSpace(_ClosureTerms, PlanarSpace):
    """:class:`~orientflow.schemes.spaces.PlanarSpace` with another closure."""

    def strain(self, prepared) -> np.ndarray:
        return planar_strain(prepared.d11, prepared.d12, prepared.d22, prepared.dvec[..., 3])


class ClosedGeneralSpace(_ClosureTerms, GeneralSpace):
    """:class:`~orientflow.schemes.spaces.GeneralSpace` with another closure."""

    def strain(self, prepared) -> np.ndarray:
        return prepared.D


def planar_strain(d11, d12, d22, d33) -> np.ndarray:
    """D ``(..., 3, 3)`` of planar (or axisymmetric) flow from its components ``(...)``."""
    d11 = np.asarray(d11, dtype=float)
    D = np.zeros((*d11.shape, 3, 3))
    D[..., 0, 0], D[..., 1, 1], D[..., 2, 2] = d11, d22, d33
    D[..., 0, 1] = D[..., 1, 0] = d12
    return D


def with_closure(space: Space, closure_name: str) -> Space:
    """The space of a solve with ``closure_name``: ``space`` itself for ``"quadratic"``,
    else its closed twin (:class:`ClosedPlanarSpace`, :class:`ClosedGeneralSpace`)."""
    if closure_name == "quadratic":
        return space
    if isinstance(space, PlanarSpace):
        return ClosedPlanarSpace(closure_name)
    if isinstance(space, GeneralSpace):
        return ClosedGeneralSpace(closure_name)
    raise TypeError(f"no closed twin of the space {type(space).__name__}")


def closed(space: Space) -> _ClosureTerms | None:
    """The space as a closed space, or None if it uses the quadratic closure."""
    return space if isinstance(space, _ClosureTerms) else None


def frozen_operator(space: _ClosureTerms, s: np.ndarray, D: np.ndarray, lam) -> np.ndarray:
    """The closure's term frozen at packed states ``s`` ``(nx, m)`` as an operator on B:
    ``(lam c(s, D)) (x) w`` ``(nx, m, m)`` with ``w`` the trace weights (``w . B = tr B``),
    in the units of D times those of lam.  Added to the B-form operator K it makes
    ``dB/dt = K B + lam c tr(B)``, whose normalised flow ``A = B / tr B`` is the closed
    model wherever ``A = A*`` (tr c = 0)."""
    weights = space.trace(np.eye(space.m))
    lam_nodes = lam if np.ndim(lam) == 0 else np.asarray(lam)[..., None]
    return (lam_nodes * space.closure_term(s, D))[..., :, None] * weights


__all__ = ["ClosedGeneralSpace", "ClosedPlanarSpace", "closed", "frozen_operator",
           "planar_strain", "with_closure"]
