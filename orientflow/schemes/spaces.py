"""State spaces of the march: which components of A are carried, and the model in them.

A state is an array ``s`` of shape ``(nx, m)``: the m independent components of A at every
node of a row.  :class:`PlanarSpace` carries ``(A11, A12, A22, A33)`` for planar flow whose
inlet has ``A13 = A23 = 0`` (they stay 0); :class:`GeneralSpace` carries the six components
of a symmetric A.  Each space gives the model's right-hand side F and its exact Jacobian with
respect to s, for fixed (lam, psi); the part of the Jacobian that comes from a law's
dependence on A is added by :func:`law_jacobian_term` for any law, by finite differences of
the law alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from orientflow.kinematics import Kinematics
from orientflow.laws import Law
from orientflow.tensors import ISOTROPIC, deviatoric_norm, rate, skew, sym


@dataclass(frozen=True)
class RowCoefficients:
    """What the model needs of one (possibly interpolated) row, each array shape ``(nx,)``.

    Attributes:
        L: velocity gradients ``(nx, 3, 3)``, 1/s.
        u: x velocity, mm/s.
        inv_v: ``1/v`` at flowing nodes and 0 at stagnant ones (so their state is held).
        flowing: nodes with ``v > v_min``.
    """

    L: np.ndarray
    u: np.ndarray
    inv_v: np.ndarray
    flowing: np.ndarray


class Space:
    """Interface of a state space (see module docstring)."""

    m: int
    isotropic: np.ndarray

    def pack(self, A: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def unpack(self, s: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def prepare(self, row: RowCoefficients) -> object:
        """Per-row quantities reused by every rhs/Jacobian evaluation of that row."""
        raise NotImplementedError

    def stretch_and_rhs(self, s, prepared, lam, psi) -> tuple[np.ndarray, np.ndarray]:
        """``(stretch, F)``: the bracket ``D A + A D - 2 (A:D) A`` and the full rate, packed."""
        raise NotImplementedError

    def jacobian(self, s, prepared, lam, psi) -> np.ndarray:
        """``dF/ds`` at fixed (lam, psi), shape ``(nx, m, m)`` (output, input)."""
        raise NotImplementedError


@dataclass(frozen=True)
class _PlanarRow:
    d11: np.ndarray
    d12: np.ndarray
    d22: np.ndarray
    w: np.ndarray
    dev_norm: np.ndarray


class PlanarSpace(Space):
    """``s = (A11, A12, A22, A33)``; L has in-plane components only."""

    m = 4
    isotropic = np.array([1 / 3, 0.0, 1 / 3, 1 / 3])

    def pack(self, A: np.ndarray) -> np.ndarray:
        return np.stack([A[..., 0, 0], A[..., 0, 1], A[..., 1, 1], A[..., 2, 2]], axis=-1)

    def unpack(self, s: np.ndarray) -> np.ndarray:
        A = np.zeros((*s.shape[:-1], 3, 3))
        A[..., 0, 0], A[..., 1, 1], A[..., 2, 2] = s[..., 0], s[..., 2], s[..., 3]
        A[..., 0, 1] = A[..., 1, 0] = s[..., 1]
        return A

    def prepare(self, row: RowCoefficients) -> _PlanarRow:
        L = row.L
        d12 = 0.5 * (L[..., 0, 1] + L[..., 1, 0])
        return _PlanarRow(L[..., 0, 0], d12, L[..., 1, 1], 0.5 * (L[..., 0, 1] - L[..., 1, 0]),
                          deviatoric_norm(sym(L)))

    def stretch_and_rhs(self, s, p: _PlanarRow, lam, psi):
        a, b, c, e = s[..., 0], s[..., 1], s[..., 2], s[..., 3]
        A_dot_D = a * p.d11 + 2.0 * b * p.d12 + c * p.d22
        stretch = np.stack([
            2.0 * (p.d11 * a + p.d12 * b - A_dot_D * a),
            (p.d11 + p.d22 - 2.0 * A_dot_D) * b + p.d12 * (a + c),
            2.0 * (p.d12 * b + p.d22 * c - A_dot_D * c),
            -2.0 * A_dot_D * e,
        ], axis=-1)
        spin = np.stack([2.0 * p.w * b, p.w * (c - a), -2.0 * p.w * b, np.zeros_like(b)], axis=-1)
        relax = p.dev_norm[..., None] * (s - self.isotropic)
        lam = np.asarray(lam)[..., None] if np.ndim(lam) else lam
        psi = np.asarray(psi)[..., None] if np.ndim(psi) else psi
        return stretch, spin + lam * stretch - psi * relax

    def jacobian(self, s, p: _PlanarRow, lam, psi):
        a, b, c, e = s[..., 0], s[..., 1], s[..., 2], s[..., 3]
        d11, d12, d22, w = p.d11, p.d12, p.d22, p.w
        A_dot_D = a * d11 + 2.0 * b * d12 + c * d22
        zero = np.zeros_like(a)
        stretch = np.stack([
            np.stack([2 * d11 - 2 * A_dot_D - 2 * a * d11, 2 * d12 - 4 * a * d12,
                      -2 * a * d22, zero], axis=-1),
            np.stack([d12 - 2 * b * d11, d11 + d22 - 2 * A_dot_D - 4 * b * d12,
                      d12 - 2 * b * d22, zero], axis=-1),
            np.stack([-2 * c * d11, 2 * d12 - 4 * c * d12,
                      2 * d22 - 2 * A_dot_D - 2 * c * d22, zero], axis=-1),
            np.stack([-2 * e * d11, -4 * e * d12, -2 * e * d22, -2 * A_dot_D], axis=-1),
        ], axis=-2)
        spin = np.stack([
            np.stack([zero, 2 * w, zero, zero], axis=-1),
            np.stack([-w, zero, w, zero], axis=-1),
            np.stack([zero, -2 * w, zero, zero], axis=-1),
            np.stack([zero, zero, zero, zero], axis=-1),
        ], axis=-2)
        lam = np.asarray(lam)[..., None, None] if np.ndim(lam) else lam
        psi = np.asarray(psi)[..., None, None] if np.ndim(psi) else psi
        relax = (psi * p.dev_norm[..., None, None]) * np.eye(4)
        return spin + lam * stretch - relax


# Symmetric basis of the general space: s = (A11, A22, A33, A12, A13, A23).
_GENERAL_INDEX = [(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)]
_GENERAL_BASIS = np.zeros((6, 3, 3))
for _k, (_i, _j) in enumerate(_GENERAL_INDEX):
    _GENERAL_BASIS[_k, _i, _j] = _GENERAL_BASIS[_k, _j, _i] = 1.0


@dataclass(frozen=True)
class _GeneralRow:
    L: np.ndarray
    D: np.ndarray
    W: np.ndarray
    dev_norm: np.ndarray


class GeneralSpace(Space):
    """``s = (A11, A22, A33, A12, A13, A23)``; any velocity gradient."""

    m = 6
    isotropic = np.array([1 / 3, 1 / 3, 1 / 3, 0.0, 0.0, 0.0])

    def pack(self, A: np.ndarray) -> np.ndarray:
        return np.stack([A[..., i, j] for i, j in _GENERAL_INDEX], axis=-1)

    def unpack(self, s: np.ndarray) -> np.ndarray:
        return np.einsum("...k,kab->...ab", s, _GENERAL_BASIS)

    def prepare(self, row: RowCoefficients) -> _GeneralRow:
        D = sym(row.L)
        return _GeneralRow(row.L, D, skew(row.L), deviatoric_norm(D))

    def stretch_and_rhs(self, s, p: _GeneralRow, lam, psi):
        A = self.unpack(s)
        A_dot_D = np.einsum("...ab,...ab->...", A, p.D)[..., None, None]
        stretch = p.D @ A + A @ p.D - 2.0 * A_dot_D * A
        return self.pack(stretch), self.pack(rate(A, p.L, lam, psi))

    def jacobian(self, s, p: _GeneralRow, lam, psi):
        # F is quadratic in A, so dF[E] is exact for each basis tensor E.
        A = self.unpack(s)[..., None, :, :]
        E = _GENERAL_BASIS
        D, W = p.D[..., None, :, :], p.W[..., None, :, :]
        A_dot_D = np.einsum("...ab,...ab->...", A, D)[..., None, None]
        E_dot_D = np.einsum("kab,...kab->...k", E, D)[..., None, None]
        lam = np.asarray(lam)[..., None, None, None] if np.ndim(lam) else lam
        psi = np.asarray(psi)[..., None, None, None] if np.ndim(psi) else psi
        dF = (W @ E - E @ W
              + lam * (D @ E + E @ D - 2.0 * E_dot_D * A - 2.0 * A_dot_D * E)
              - psi * p.dev_norm[..., None, None, None] * E)
        return np.swapaxes(self.pack(dF), -1, -2)


def law_jacobian_term(space: Space, law: Law, r_g: float, s: np.ndarray, stretch: np.ndarray,
                      dev_norm: np.ndarray, lam: np.ndarray, psi: np.ndarray,
                      step: float = 1e-7) -> np.ndarray:
    """Jacobian part from the law's dependence on A.

    ``stretch (x) dlam/ds - |D'| (s - iso) (x) dpsi/ds``, with ``(x)`` the outer product.

    The law's derivatives come from one-sided differences of the law alone (m evaluations),
    so a plugin law needs no derivative code.  Shape ``(nx, m, m)``.
    """
    dlam = np.empty(s.shape)
    dpsi = np.empty(s.shape)
    for k in range(space.m):
        shifted = s.copy()
        shifted[..., k] += step
        lam_k, psi_k = law(r_g, space.unpack(shifted))
        dlam[..., k] = (lam_k - lam) / step
        dpsi[..., k] = (psi_k - psi) / step
    relax = dev_norm[..., None] * (s - space.isotropic)
    return stretch[..., :, None] * dlam[..., None, :] - relax[..., :, None] * dpsi[..., None, :]


def choose_space(kinematics: Kinematics, A_inlet: np.ndarray, space: str = "auto") -> Space:
    """The planar space when the flow is planar and the inlet has no out-of-plane shear."""
    if space == "planar":
        return PlanarSpace()
    if space == "general":
        return GeneralSpace()
    if space != "auto":
        raise ValueError(f"space must be 'auto', 'planar' or 'general', got {space!r}")
    inlet_planar = not (A_inlet[..., 0, 2].any() or A_inlet[..., 1, 2].any())
    return PlanarSpace() if kinematics.planar and inlet_planar else GeneralSpace()


__all__ = ["GeneralSpace", "ISOTROPIC", "PlanarSpace", "RowCoefficients", "Space",
           "choose_space", "law_jacobian_term"]
