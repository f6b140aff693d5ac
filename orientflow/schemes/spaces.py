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

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from orientflow.errors import ConfigError
from orientflow.kinematics import Kinematics, PlanarRates
from orientflow.laws.base import Law
from orientflow.laws.inputs import FlowRow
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


class RowData:
    """Base class of what a scheme prepares per row (:meth:`Scheme.prepare`).

    A subclass is a frozen dataclass whose array attributes share the leading axes of the
    rows they were prepared for: the driver prepares many rows in one call and hands each
    step the slices of its start and end rows.
    """


class SpaceRow(RowData):
    """What a state space prepares per row (:meth:`Space.prepare`): the coefficients its
    right-hand side and Jacobian reuse, ``|D'|`` (1/s, ``(...)``) among them."""

    dev_norm: np.ndarray


class PreparedRow(NamedTuple):
    """A row as a step receives it: its coefficients and what the scheme prepared for it."""

    coefficients: RowCoefficients
    data: RowData


class Space(ABC):
    """Abstract base class of a state space (see the module docstring).

    A space sets ``m`` (components carried per node) and ``isotropic`` (the packed ``I/3``)
    and implements :meth:`pack`, :meth:`unpack`, :meth:`prepare`, :meth:`stretch_and_rhs` and
    :meth:`jacobian`; the rest has defaults built on those.
    """

    m: int
    isotropic: np.ndarray

    @abstractmethod
    def pack(self, A: np.ndarray) -> np.ndarray:
        """Packed states ``(..., m)`` of tensors ``A`` ``(..., 3, 3)``."""

    @abstractmethod
    def unpack(self, s: np.ndarray) -> np.ndarray:
        """Tensors ``(..., 3, 3)`` of packed states ``s`` ``(..., m)``."""

    def eigenvalue_range(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Smallest and largest eigenvalue of the tensors of packed states ``s`` ``(n, m)``."""
        eigenvalues = np.linalg.eigvalsh(self.unpack(s))
        return eigenvalues[:, 0], eigenvalues[:, -1]

    def trace(self, s: np.ndarray) -> np.ndarray:
        """``tr A`` of packed states ``s`` ``(n, m)``, shape ``(n,)``."""
        return np.trace(self.unpack(s), axis1=-2, axis2=-1)

    def non_realisable(self, s: np.ndarray, tol: float) -> np.ndarray:
        """``(n,)`` True where a packed state is not realisable to ``tol``: not finite, or
        ``|tr A - 1| > tol``, or an eigenvalue outside ``[-tol, 1 + tol]`` (as
        :func:`orientflow.tensors.check_realisable`; symmetric by construction)."""
        finite = np.isfinite(s).all(axis=1)
        safe = s if finite.all() else np.where(finite[:, None], s, self.isotropic)
        smallest, largest = self.eigenvalue_range(safe)
        return ~(finite & (smallest >= -tol) & (largest <= 1.0 + tol)
                 & (np.abs(self.trace(safe) - 1.0) <= tol))

    @abstractmethod
    def prepare(self, row: RowCoefficients, lam: float | None = None,
                psi: float | None = None) -> SpaceRow:
        """Per-row quantities reused by every rhs/Jacobian evaluation of that row.

        Vectorised over any leading axes of the row's arrays (the driver prepares many rows
        in one call).  ``lam, psi``: the constant parameters of an A-independent law, if any,
        which a space may fold into its coefficients.
        """

    def rhs(self, s, prepared, lam, psi) -> np.ndarray:
        """The rate F packed, shape of ``s``."""
        return self.stretch_and_rhs(s, prepared, lam, psi)[1]

    def slope(self, s, prepared, row: RowCoefficients, lam, psi, ds_dx) -> np.ndarray:
        """``dA/dy = inv_v (F - u ds/dx)`` packed, given ``ds_dx`` of shape ``s``; 1/mm."""
        G = self.rhs(s, prepared, lam, psi)
        G -= row.u[:, None] * ds_dx
        G *= row.inv_v[:, None]
        return G

    def slope_jacobian(self, s, prepared, row: RowCoefficients, lam, psi) -> np.ndarray:
        """``inv_v dF/ds`` at fixed (lam, psi), ``(nx, m, m)``: the node-local part of
        ``dG/ds`` (the advection part is the banded coupling of the row solve)."""
        J = self.jacobian(s, prepared, lam, psi)
        J *= row.inv_v[:, None, None]
        return J

    @abstractmethod
    def stretch_and_rhs(self, s, prepared, lam, psi) -> tuple[np.ndarray, np.ndarray]:
        """``(stretch, F)``: the bracket ``D A + A D - 2 (A:D) A`` and the full rate, packed."""

    @abstractmethod
    def jacobian(self, s, prepared, lam, psi) -> np.ndarray:
        """``dF/ds`` at fixed (lam, psi), shape ``(nx, m, m)`` (output, input)."""


@dataclass(frozen=True)
class _PlanarRow(SpaceRow):
    """Per-node coefficients of the planar model, leading axes ``(...)`` = nodes (or rows).

    ``dvec`` gives ``A:D = dvec . s``.  ``spin`` and ``stretch_linear`` are the 4x4 matrices of
    ``W A - A W`` and of the linear part ``D A + A D`` of the stretch.  For the constant
    ``(lam, psi)`` of an A-independent law, ``K = spin + lam stretch_linear - psi |D'| I`` and
    ``k0 = psi |D'| iso`` hold the whole affine part instead (and the two matrices are None,
    rebuilt on demand).
    """

    d11: np.ndarray
    d12: np.ndarray
    d22: np.ndarray
    w: np.ndarray
    dev_norm: np.ndarray
    dvec: np.ndarray
    spin: np.ndarray | None = None
    stretch_linear: np.ndarray | None = None
    lam: float | None = None
    psi: float | None = None
    K: np.ndarray | None = None
    k0: np.ndarray | None = None
    # K, k0 and 2 lam divided by v, and u / v: the slope G without per-call scaling.
    K_v: np.ndarray | None = None
    k0_v: np.ndarray | None = None
    lam2_v: np.ndarray | None = None
    u_v: np.ndarray | None = None


def _scalar(value) -> bool:
    return np.ndim(value) == 0


def _planar_matrices(p: _PlanarRow) -> tuple[np.ndarray, np.ndarray]:
    """``(spin, stretch_linear)`` of :class:`_PlanarRow`, shape ``(..., 4, 4)`` each."""
    shape = p.d11.shape
    spin = np.zeros((*shape, 4, 4))
    w, d11, d12, d22 = p.w, p.d11, p.d12, p.d22
    spin[..., 0, 1], spin[..., 1, 0], spin[..., 1, 2], spin[..., 2, 1] = 2 * w, -w, w, -2 * w
    stretch = np.zeros((*shape, 4, 4))
    stretch[..., 0, 0], stretch[..., 0, 1] = 2 * d11, 2 * d12
    stretch[..., 1, 0], stretch[..., 1, 1], stretch[..., 1, 2] = d12, d11 + d22, d12
    stretch[..., 2, 1], stretch[..., 2, 2] = 2 * d12, 2 * d22
    stretch[..., 3, 3] = 2 * p.dvec[..., 3]  # 2 D33 A33 (the hoop rate of axisymmetric flow)
    return spin, stretch


class PlanarSpace(Space):
    """``s = (A11, A12, A22, A33)``; L has no out-of-plane shear (L13 = L23 = L31 = L32 = 0).

    L33 may be nonzero: the hoop strain rate ``u_r / r`` of axisymmetric flow, where the
    third direction is the azimuth and ``A33 = A_theta_theta``.

    In this space the model is ``F(s) = (spin + lam S - psi |D'| I) s + psi |D'| iso
    - 2 lam (dvec . s) s`` with per-node 4x4 matrices, so a right-hand side is two small
    batched products rather than dozens of component-wise operations.
    """

    m = 4
    isotropic = np.array([1 / 3, 0.0, 1 / 3, 1 / 3])

    def pack(self, A: np.ndarray) -> np.ndarray:
        return np.stack([A[..., 0, 0], A[..., 0, 1], A[..., 1, 1], A[..., 2, 2]], axis=-1)

    # Row-major entries of A as indices into (A11, A12, A22, A33, 0).
    _UNPACK = np.array([0, 1, 4, 1, 2, 4, 4, 4, 3])

    def unpack(self, s: np.ndarray) -> np.ndarray:
        padded = np.concatenate([s, np.zeros((*s.shape[:-1], 1))], axis=-1)
        return padded[..., self._UNPACK].reshape(*s.shape[:-1], 3, 3)

    def eigenvalue_range(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Closed form: the in-plane 2x2 block's eigenvalues and A33."""
        a, b, c, e = s.T
        mean = 0.5 * (a + c)
        radius = np.hypot(0.5 * (a - c), b)
        return np.minimum(mean - radius, e), np.maximum(mean + radius, e)

    def trace(self, s: np.ndarray) -> np.ndarray:
        return s[:, 0] + s[:, 2] + s[:, 3]

    def prepare(self, row: RowCoefficients, lam: float | None = None,
                psi: float | None = None) -> _PlanarRow:
        """Coefficients of ``row`` (any leading axes); with scalar ``lam, psi`` also ``K``."""
        rates = PlanarRates.of(row.L)
        d11, d12, d22, d33, w = rates.d11, rates.d12, rates.d22, rates.d33, rates.w
        dev_norm = rates.dev_norm
        dvec = np.stack([d11, 2 * d12, d22, d33], axis=-1)
        if lam is None or psi is None:
            spin, stretch = _planar_matrices(_PlanarRow(d11, d12, d22, w, dev_norm, dvec))
            return _PlanarRow(d11, d12, d22, w, dev_norm, dvec, spin, stretch)
        relax = psi * dev_norm
        K = np.zeros((*d11.shape, 4, 4))
        K[..., 0, 0] = 2 * lam * d11 - relax
        K[..., 0, 1] = 2 * lam * d12 + 2 * w
        K[..., 1, 0] = lam * d12 - w
        K[..., 1, 1] = lam * (d11 + d22) - relax
        K[..., 1, 2] = lam * d12 + w
        K[..., 2, 1] = 2 * lam * d12 - 2 * w
        K[..., 2, 2] = 2 * lam * d22 - relax
        K[..., 3, 3] = 2 * lam * d33 - relax
        k0 = relax[..., None] * self.isotropic
        inv_v = row.inv_v
        return _PlanarRow(d11, d12, d22, w, dev_norm, dvec, lam=lam, psi=psi, K=K, k0=k0,
                          K_v=K * inv_v[..., None, None], k0_v=k0 * inv_v[..., None],
                          lam2_v=2.0 * lam * inv_v, u_v=row.u * inv_v)

    def _matrices(self, p: _PlanarRow) -> tuple[np.ndarray, np.ndarray]:
        if p.spin is None or p.stretch_linear is None:
            return _planar_matrices(p)
        return p.spin, p.stretch_linear

    def _uses_K(self, p: _PlanarRow, lam, psi) -> bool:
        if p.K is None:
            return False
        # The solver passes the very objects it prepared with; others are compared by value.
        return (lam is p.lam and psi is p.psi) or (
            _scalar(lam) and _scalar(psi) and lam == p.lam and psi == p.psi)

    def rhs(self, s, p: _PlanarRow, lam, psi):
        """The rate F packed, shape of ``s``."""
        A_dot_D = np.einsum("...k,...k->...", p.dvec, s)
        if self._uses_K(p, lam, psi):
            assert p.K is not None and p.k0 is not None  # prepared with (lam, psi)
            F = np.einsum("...pq,...q->...p", p.K, s)
            F += p.k0
            F -= (2.0 * lam) * A_dot_D[..., None] * s
            return F
        return self.stretch_and_rhs(s, p, lam, psi)[1]

    def slope(self, s, p: _PlanarRow, row, lam, psi, ds_dx):
        if not self._uses_K(p, lam, psi):
            return super().slope(s, p, row, lam, psi, ds_dx)
        assert (p.K_v is not None and p.k0_v is not None and p.lam2_v is not None
                and p.u_v is not None)  # prepared with (lam, psi)
        A_dot_D = np.einsum("...k,...k->...", p.dvec, s)
        G = np.einsum("...pq,...q->...p", p.K_v, s)
        G += p.k0_v
        G -= (p.lam2_v * A_dot_D)[..., None] * s
        G -= p.u_v[..., None] * ds_dx
        return G

    def slope_jacobian(self, s, p: _PlanarRow, row, lam, psi):
        if not self._uses_K(p, lam, psi):
            return super().slope_jacobian(s, p, row, lam, psi)
        assert p.K_v is not None and p.lam2_v is not None  # prepared with (lam, psi)
        A_dot_D = np.einsum("...k,...k->...", p.dvec, s)
        J = p.K_v - p.lam2_v[..., None, None] * (s[..., :, None] * p.dvec[..., None, :])
        diagonal = np.arange(4)
        J[..., diagonal, diagonal] -= (p.lam2_v * A_dot_D)[..., None]
        return J

    def stretch_and_rhs(self, s, p: _PlanarRow, lam, psi):
        spin_matrix, stretch_matrix = self._matrices(p)
        A_dot_D = np.einsum("...k,...k->...", p.dvec, s)
        stretch = np.einsum("...pq,...q->...p", stretch_matrix, s)
        stretch -= 2.0 * A_dot_D[..., None] * s
        spin = np.einsum("...pq,...q->...p", spin_matrix, s)
        lam = lam if _scalar(lam) else np.asarray(lam)[..., None]
        psi = psi if _scalar(psi) else np.asarray(psi)[..., None]
        relax = (psi * p.dev_norm[..., None]) * (s - self.isotropic)
        return stretch, spin + lam * stretch - relax

    def jacobian(self, s, p: _PlanarRow, lam, psi):
        A_dot_D = np.einsum("...k,...k->...", p.dvec, s)
        diagonal = np.arange(4)
        if self._uses_K(p, lam, psi):
            assert p.K is not None  # prepared with (lam, psi)
            J = p.K - (2.0 * lam) * (s[..., :, None] * p.dvec[..., None, :])
            J[..., diagonal, diagonal] -= (2.0 * lam) * A_dot_D[..., None]
            return J
        spin_matrix, stretch_matrix = self._matrices(p)
        lam = lam if _scalar(lam) else np.asarray(lam)[..., None, None]
        stretch = stretch_matrix - 2.0 * (s[..., :, None] * p.dvec[..., None, :])
        stretch[..., diagonal, diagonal] -= 2.0 * A_dot_D[..., None]
        J = spin_matrix + lam * stretch
        J[..., diagonal, diagonal] -= (psi * p.dev_norm)[..., None]
        return J


# Symmetric basis of the general space: s = (A11, A22, A33, A12, A13, A23).
_GENERAL_INDEX = [(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)]
_GENERAL_BASIS = np.zeros((6, 3, 3))
for _k, (_i, _j) in enumerate(_GENERAL_INDEX):
    _GENERAL_BASIS[_k, _i, _j] = _GENERAL_BASIS[_k, _j, _i] = 1.0


@dataclass(frozen=True)
class _GeneralRow(SpaceRow):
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

    def prepare(self, row: RowCoefficients, lam: float | None = None,
                psi: float | None = None) -> _GeneralRow:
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

    The law's derivatives come from one-sided differences of the law alone (one batched
    evaluation of m shifted states), so a plugin law needs no derivative code.
    Shape ``(nx, m, m)``.
    """
    _, _, dlam, dpsi = law_parameters_and_gradient(space, law, r_g, s, step)
    return law_term_from_gradient(space, s, stretch, dev_norm, dlam, dpsi)


def law_parameters_and_gradient(space: Space, law: Law, r_g: float, s: np.ndarray,
                                step: float = 1e-7, flow: FlowRow | None = None
                                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(lam, psi, dlam/ds, dpsi/ds)`` at states ``s`` ``(nx, m)`` in one law evaluation.

    The law sees ``m + 1`` stacked copies of the row (unshifted, then each component shifted
    by ``step``), so its cost is one vectorised call.  lam, psi ``(nx,)``; gradients
    ``(nx, m)`` by one-sided differences.  ``flow``: the row's kinematic inputs (a
    :class:`orientflow.laws.inputs.FlowRow` of ``(nx,)`` arrays) for a law that reads them.
    """
    shifted = np.broadcast_to(s, (space.m + 1, *s.shape)).copy()
    components = np.arange(space.m)
    shifted[components + 1, ..., components] += step
    lam_all, psi_all = law(r_g, space.unpack(shifted), flow)
    lam_all = np.broadcast_to(lam_all, shifted.shape[:-1])
    psi_all = np.broadcast_to(psi_all, shifted.shape[:-1])
    lam, psi = lam_all[0], psi_all[0]
    dlam = np.moveaxis((lam_all[1:] - lam) / step, 0, -1)
    dpsi = np.moveaxis((psi_all[1:] - psi) / step, 0, -1)
    return lam, psi, dlam, dpsi


def law_term_from_gradient(space: Space, s: np.ndarray, stretch: np.ndarray,
                           dev_norm: np.ndarray, dlam: np.ndarray, dpsi: np.ndarray
                           ) -> np.ndarray:
    """``stretch (x) dlam/ds - |D'| (s - iso) (x) dpsi/ds``, shape ``(nx, m, m)``."""
    relax = dev_norm[..., None] * (s - space.isotropic)
    return stretch[..., :, None] * dlam[..., None, :] - relax[..., :, None] * dpsi[..., None, :]


def choose_space(kinematics: Kinematics, A_inlet: np.ndarray, space: str = "auto") -> Space:
    """The planar space when the flow is planar and the inlet has no out-of-plane shear."""
    if space == "planar":
        return PlanarSpace()
    if space == "general":
        return GeneralSpace()
    if space != "auto":
        raise ConfigError(f"space must be 'auto', 'planar' or 'general', got {space!r}")
    inlet_planar = not (A_inlet[..., 0, 2].any() or A_inlet[..., 1, 2].any())
    return PlanarSpace() if kinematics.planar and inlet_planar else GeneralSpace()


__all__ = ["GeneralSpace", "ISOTROPIC", "PlanarSpace", "PreparedRow", "RowCoefficients",
           "RowData", "Space", "SpaceRow",
           "choose_space", "law_jacobian_term", "law_parameters_and_gradient"]
