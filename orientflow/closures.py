"""Closures of the orientation tensor's equation: ``A4 : D`` from the second moment A.

The second moment ``A = <p p>`` of an orientation distribution obeys eq. 2.12 only once the
fourth moment's contraction ``A4 : D = <p p (p.D p)>`` is written in terms of A. The thesis
uses the quadratic closure ``A4 : D = (A:D) A``, exact for perfectly aligned states. This
module holds that closure and the common alternatives, one function per closure with one
signature ``closure(A, D) -> A4:D``, vectorised over the leading axes of ``A`` and ``D``
(shapes ``(..., 3, 3)``, broadcasting; D symmetric, in 1/s; the result in 1/s):

- ``quadratic``: ``(A:D) A`` (exact for aligned states);
- ``linear``: exact for the isotropic state and for every distribution quadratic in p;
- ``hybrid``: ``(1 - f) linear + f quadratic`` with ``f = 1 - 27 det A``;
- ``ibof``: Chung and Kwon's invariant-based fitted closure (a fifth-order polynomial in
  the invariants II and III of A fitted to distributions of the Folgar-Tucker equation);
- ``orf``: Cintra and Tucker's orthotropic fitted closure (principal fourth moments as
  quadratics in the two largest eigenvalues of A).

:func:`fourth_moment` forms the full ``(..., 3, 3, 3, 3)`` tensor of any closure and
:func:`closure_rate` is eq. 2.12 with the quadratic closure replaced by another one.
``tests/test_closures.py`` checks each closure against fiberoripy's to round-off.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from orientflow.tensors import rate, sym

Closure = Callable[[np.ndarray, np.ndarray], np.ndarray]

_IDENTITY = np.eye(3)


def _double_dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("...ab,...ab->...", a, b)[..., None, None]


def _symmetrised_product_dot(a: np.ndarray, b: np.ndarray, D: np.ndarray) -> np.ndarray:
    """``sym4(a (x) b) : D`` for symmetric a, b, D, where sym4 symmetrises over all 24
    permutations of the four indices: ``[a (b:D) + b (a:D) + 2 a D b + 2 b D a] / 6``."""
    aDb = a @ D @ b
    return (a * _double_dot(b, D) + b * _double_dot(a, D)
            + 2.0 * (aDb + np.swapaxes(aDb, -1, -2))) / 6.0


def quadratic(A: np.ndarray, D: np.ndarray) -> np.ndarray:
    """The thesis's closure ``A4 : D = (A:D) A``; shape of the broadcast of A and D."""
    return _double_dot(A, D) * A


def linear(A: np.ndarray, D: np.ndarray) -> np.ndarray:
    """The linear closure (exact for distributions quadratic in p):
    ``A4 = [6 sym4(A (x) I)] / 7 - [3 sym4(I (x) I)] / 35``."""
    trace_D = np.trace(D, axis1=-2, axis2=-1)[..., None, None]
    isotropic_part = _IDENTITY * trace_D + 2.0 * D
    A_part = A * trace_D + _IDENTITY * _double_dot(A, D) + 2.0 * (A @ D + D @ A)
    return A_part / 7.0 - isotropic_part / 35.0


def hybrid(A: np.ndarray, D: np.ndarray) -> np.ndarray:
    """The hybrid closure ``(1 - f) linear + f quadratic``, ``f = 1 - 27 det A``."""
    f = (1.0 - 27.0 * np.linalg.det(A))[..., None, None]
    return (1.0 - f) * linear(A, D) + f * quadratic(A, D)


# Chung and Kwon's (2002) IBOF coefficients of beta_3, beta_4 and beta_6, each a fifth-order
# polynomial in the invariants II and III in the order of _IBOF_MONOMIALS (as fiberoripy).
_IBOF_COEFFICIENTS = np.array([
    [0.24940908165786e2, -0.435101153160329e3, 0.372389335663877e4, 0.703443657916476e4,
     0.823995187366106e6, -0.133931929894245e6, 0.880683515327916e6, -0.991630690741981e7,
     -0.159392396237307e5, 0.800970026849796e7, -0.237010458689252e7, 0.379010599355267e8,
     -0.337010820273821e8, 0.322219416256417e5, -0.257258805870567e9, 0.214419090344474e7,
     -0.449275591851490e8, -0.213133920223355e8, 0.157076702372204e10, -0.232153488525298e5,
     -0.395769398304473e10],
    [-0.497217790110754e0, 0.234980797511405e2, -0.391044251397838e3, 0.153965820593506e3,
     0.152772950743819e6, -0.213755248785646e4, -0.400138947092812e4, -0.185949305922308e7,
     0.296004865275814e4, 0.247717810054366e7, 0.101013983339062e6, 0.732341494213578e7,
     -0.147919027644202e8, -0.104092072189767e5, -0.635149929624336e8, -0.247435106210237e6,
     -0.902980378929272e7, 0.724969796807399e7, 0.487093452892595e9, 0.138088690964946e5,
     -0.160162178614234e10],
    [0.234146291570999e2, -0.412048043372534e3, 0.319553200392089e4, 0.573259594331015e4,
     -0.485212803064813e5, -0.605006113515592e5, -0.477173740017567e5, 0.599066486689836e7,
     -0.110656935176569e5, -0.460543580680696e8, 0.203042960322874e7, -0.556606156734835e8,
     0.567424911007837e9, 0.128967058686204e5, -0.152752854956514e10, -0.499321746092534e7,
     0.132124828143333e9, -0.162359994620983e10, 0.792526849882218e10, 0.466767581292985e4,
     -0.128050778279459e11],
])
# Powers (of II, of III) of the 21 monomials.
_IBOF_MONOMIALS = ((0, 0), (1, 0), (2, 0), (0, 1), (0, 2), (1, 1), (2, 1), (1, 2), (3, 0),
                   (0, 3), (3, 1), (2, 2), (1, 3), (4, 0), (0, 4), (4, 1), (3, 2), (2, 3),
                   (1, 4), (5, 0), (0, 5))


def _ibof_betas(A: np.ndarray) -> tuple[np.ndarray, ...]:
    trace = np.trace(A, axis1=-2, axis2=-1)
    II = 0.5 * (trace**2 - np.einsum("...ab,...ba->...", A, A))
    III = np.linalg.det(A)
    monomials = np.stack([II**i * III**j for i, j in _IBOF_MONOMIALS], axis=-1)
    beta3, beta4, beta6 = np.moveaxis(monomials @ _IBOF_COEFFICIENTS.T, -1, 0)
    # beta_1, beta_2 and beta_5 follow from the symmetry and normalisation of A4.
    beta1 = 0.6 * (-1.0 / 7.0 + 0.2 * beta3 * (1.0 / 7.0 + 4.0 / 7.0 * II + 8.0 / 3.0 * III)
                   - beta4 * (0.2 - 8.0 / 15.0 * II - 14.0 / 15.0 * III)
                   - beta6 * (1.0 / 35.0 - 24.0 / 105.0 * III - 4.0 / 35.0 * II
                              + 16.0 / 15.0 * II * III + 8.0 / 35.0 * II**2))
    beta2 = 6.0 / 7.0 * (1.0 - 0.2 * beta3 * (1.0 + 4.0 * II) + 1.4 * beta4 * (1.0 / 6.0 - II)
                         - beta6 * (-0.2 + 2.0 / 3.0 * III + 0.8 * II - 1.6 * II**2))
    beta5 = -0.8 * beta3 - 1.4 * beta4 - 1.2 * beta6 * (1.0 - 4.0 / 3.0 * II)
    return beta1, beta2, beta3, beta4, beta5, beta6


def ibof(A: np.ndarray, D: np.ndarray) -> np.ndarray:
    """Chung and Kwon's IBOF closure: ``A4 = sym4(b1 I I + b2 I A + b3 A A + b4 I A^2
    + b5 A A^2 + b6 A^2 A^2)`` with the b's fitted polynomials of the invariants of A."""
    betas = [beta[..., None, None] for beta in _ibof_betas(A)]
    A, D = np.broadcast_arrays(A, D)
    A2 = A @ A
    identity = np.broadcast_to(_IDENTITY, A.shape)
    pairs = ((identity, identity), (identity, A), (A, A), (identity, A2), (A, A2), (A2, A2))
    terms = (beta * _symmetrised_product_dot(a, b, D)
             for beta, (a, b) in zip(betas, pairs, strict=True))
    return sum(terms, start=np.zeros(A.shape))


# Cintra and Tucker's (1995) ORF fit: A1111, A2222, A3333 in the principal frame of A as
# [1, a1, a1^2, a2, a2^2, a1 a2] @ row, a1 >= a2 >= a3 the eigenvalues.
_ORF_COEFFICIENTS = np.array([
    [0.060964, 0.371243, 0.555301, -0.369160, 0.318266, 0.371218],
    [0.124711, -0.389402, 0.258844, 0.086169, 0.796080, 0.544992],
    [1.228982, -2.054116, 0.821548, -2.260574, 1.053907, 1.819756],
])


def orf(A: np.ndarray, D: np.ndarray) -> np.ndarray:
    """Cintra and Tucker's orthotropic fitted closure (ORF), contracted in A's principal
    frame: ``(A4:D)_ii = sum_k A_iikk D_kk``, ``(A4:D)_ij = 2 A_iijj D_ij`` (i != j)."""
    A, D = np.broadcast_arrays(A, D)
    eigenvalues, R = np.linalg.eigh(A)
    eigenvalues, R = eigenvalues[..., ::-1], R[..., ::-1]  # a1 >= a2 >= a3
    a1, a2 = eigenvalues[..., 0], eigenvalues[..., 1]
    features = np.stack([np.ones_like(a1), a1, a1**2, a2, a2**2, a1 * a2], axis=-1)
    diagonal = features @ _ORF_COEFFICIENTS.T  # A1111, A2222, A3333
    # A_iijj (i != j) from sum_k A_iikk = a_i; off[..., i, j] = A_iijj.
    total = eigenvalues - diagonal
    off = np.zeros(A.shape)
    pair = {(0, 1): 2, (0, 2): 1, (1, 2): 0}  # the index k not in (i, j)
    for (i, j), k in pair.items():
        off[..., i, j] = off[..., j, i] = 0.5 * (total[..., i] + total[..., j] - total[..., k])
    D_principal = np.swapaxes(R, -1, -2) @ D @ R
    diagonal_D = np.diagonal(D_principal, axis1=-2, axis2=-1)
    contracted = 2.0 * off * D_principal
    diagonal_part = diagonal * diagonal_D + np.einsum("...ik,...k->...i", off, diagonal_D)
    index = np.arange(3)
    contracted[..., index, index] = diagonal_part
    return R @ contracted @ np.swapaxes(R, -1, -2)


CLOSURES: dict[str, Closure] = {
    "quadratic": quadratic, "linear": linear, "hybrid": hybrid, "ibof": ibof, "orf": orf,
}
# The closures a solve may use (``SolveOptions.closure``, the ``closure`` config group).  The
# linear closure is left out: it leaves the realisable set in strong extension (its A is off
# the exact ensemble's by up to 3.05 from isotropy, docs/model.md section 11).
MARCH_CLOSURES = ("quadratic", "hybrid", "ibof", "orf")


def closure_named(name: str) -> Closure:
    """The closure called ``name`` (a key of :data:`CLOSURES`)."""
    try:
        return CLOSURES[name]
    except KeyError:
        raise ValueError(f"unknown closure {name!r}; choose one of {sorted(CLOSURES)}") from None


def fourth_moment(closure: Closure, A: np.ndarray) -> np.ndarray:
    """The closure's fourth moment ``A4[..., i, j, k, l]``, shape ``(..., 3, 3, 3, 3)``.

    Every closure here gives an A4 symmetric in (k, l), so ``A4[..., :, :, k, l]`` is the
    contraction with the symmetric unit tensor ``sym(e_k e_l)``.
    """
    A = np.asarray(A, dtype=float)
    units = sym(np.eye(9).reshape(3, 3, 3, 3))  # units[k, l] = e_k e_l
    columns = closure(A[..., None, None, :, :], units)  # (..., k, l, i, j)
    return np.moveaxis(columns, (-4, -3), (-2, -1))


def closure_rate(A: np.ndarray, L: np.ndarray, lam: np.ndarray | float,
                 psi: np.ndarray | float, closure: Closure = quadratic) -> np.ndarray:
    """Eq. 2.12 with ``A4 : D`` from ``closure``; shapes and units as
    :func:`orientflow.tensors.rate`, which is the quadratic case."""
    base = rate(A, L, lam, psi)
    if closure is quadratic:
        return base
    D = sym(np.asarray(L, dtype=float))
    lam = np.asarray(lam, dtype=float)[..., None, None]
    return base + lam * closure_correction(A, D, closure)


def closure_correction(A: np.ndarray, D: np.ndarray, closure: Closure) -> np.ndarray:
    """``2 [(A:D) A - closure(A, D)]``: what eq. 2.12's bracket ``D A + A D - 2 A4:D``
    gains when ``closure`` replaces the quadratic closure (the rate gains lam times it).

    Shapes ``(..., 3, 3)`` (broadcasting), D in 1/s, the result in 1/s; linear in D.  Its
    trace is 0 for a closure that keeps ``A4_iikl = A_kl`` (all of :data:`CLOSURES`), so
    the trace of A stays 1.
    """
    return 2.0 * (quadratic(A, D) - closure(A, D))


__all__ = ["CLOSURES", "MARCH_CLOSURES", "Closure", "closure_correction", "closure_named",
           "closure_rate", "fourth_moment", "hybrid",
           "ibof", "linear", "orf", "quadratic"]
