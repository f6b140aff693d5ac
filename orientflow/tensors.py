"""The orientation model's tensor kernel (thesis eq. 2.12) and invariants of A.

Everything here is vectorised over leading axes: a tensor argument has shape ``(..., 3, 3)``
and scalars (``lam``, ``psi``) broadcast against those leading axes.  ``L[..., a, b]`` is
``d v_a / d x_b`` in 1/s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

IDENTITY = np.eye(3)
ISOTROPIC = IDENTITY / 3.0


def sym(L: np.ndarray) -> np.ndarray:
    """Symmetric part ``D = (L + L^T)/2`` of ``(..., 3, 3)`` tensors."""
    return 0.5 * (L + np.swapaxes(L, -1, -2))


def skew(L: np.ndarray) -> np.ndarray:
    """Antisymmetric part ``W = (L - L^T)/2`` of ``(..., 3, 3)`` tensors."""
    return 0.5 * (L - np.swapaxes(L, -1, -2))


def deviatoric_norm(D: np.ndarray) -> np.ndarray:
    """``|D'|``, the Frobenius norm of ``D - tr(D) I/3``; shape ``(...)``, in 1/s."""
    trace = np.trace(D, axis1=-2, axis2=-1)
    squared = np.einsum("...ab,...ab->...", D, D) - trace**2 / 3.0
    return np.sqrt(np.maximum(squared, 0.0))


def rate(
    A: np.ndarray, L: np.ndarray, lam: np.ndarray | float, psi: np.ndarray | float
) -> np.ndarray:
    """Material rate of the orientation tensor, thesis eq. 2.12.

    ``dA/dt = W A - A W + lam [D A + A D - 2 (A:D) A] - psi |D'| (A - I/3)``

    Args:
        A: orientation tensors, shape ``(..., 3, 3)``, symmetric with trace 1.
        L: velocity gradients ``L[..., a, b] = d v_a / d x_b`` in 1/s, broadcasting with A.
        lam: tumbling parameter lambda, scalar or array broadcasting over the leading axes.
        psi: relaxation parameter psi, scalar or array broadcasting over the leading axes.

    Returns:
        ``dA/dt`` in 1/s, shape of the broadcast of A and L.  Symmetric and trace-free
        whenever A is symmetric with trace 1.
    """
    D = sym(L)
    W = skew(L)
    lam = np.asarray(lam, dtype=float)[..., None, None]
    psi = np.asarray(psi, dtype=float)[..., None, None]
    A_dot_D = np.einsum("...ab,...ab->...", A, D)[..., None, None]
    spin = W @ A - A @ W
    stretch = D @ A + A @ D - 2.0 * A_dot_D * A
    relax = deviatoric_norm(D)[..., None, None] * (A - ISOTROPIC)
    return spin + lam * stretch - psi * relax


def zeta(A: np.ndarray) -> np.ndarray:
    """Ordering of A (thesis eq. 3.18): ``sqrt(3/2) |A - I/3|_F``, shape ``(...)``.

    0 is isotropic, 1 perfectly aligned.  Needs no eigen-decomposition.
    """
    deviator = A - ISOTROPIC
    return np.sqrt(1.5 * np.einsum("...ab,...ab->...", deviator, deviator))


@dataclass(frozen=True)
class Realisability:
    """How far a field of orientation tensors is from being realisable.

    Attributes:
        n_nodes: number of tensors checked.
        n_failing: tensors failing any of the three checks below.
        max_asymmetry: largest ``|A - A^T|`` entry.
        max_trace_error: largest ``|tr A - 1|``.
        min_eigenvalue: smallest eigenvalue (realisable: >= 0).
        max_eigenvalue: largest eigenvalue (realisable: <= 1).
        failing: boolean mask of shape ``(...)`` marking the failing tensors.
    """

    n_nodes: int
    n_failing: int
    max_asymmetry: float
    max_trace_error: float
    min_eigenvalue: float
    max_eigenvalue: float
    failing: np.ndarray

    @property
    def ok(self) -> bool:
        return self.n_failing == 0

    def __str__(self) -> str:
        return (
            f"{self.n_failing} of {self.n_nodes} tensors not realisable "
            f"(max asymmetry {self.max_asymmetry:.2e}, max |tr A - 1| {self.max_trace_error:.2e}, "
            f"eigenvalues in [{self.min_eigenvalue:.4g}, {self.max_eigenvalue:.4g}])"
        )


def _planar(A: np.ndarray) -> bool:
    """True when no tensor of ``A`` ``(..., 3, 3)`` has out-of-plane shear (A13, A23)."""
    return bool(A.size) and not (A[..., 0, 2].any() or A[..., 1, 2].any()
                                 or A[..., 2, 0].any() or A[..., 2, 1].any())


def extreme_eigenvalues(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Smallest and largest eigenvalues, each ``(...)``, of the symmetric part of
    ``(..., 3, 3)`` tensors.

    Planar fields (no out-of-plane shear anywhere) get the closed form of the in-plane 2x2
    block and A33, several times cheaper than LAPACK's batched eigvalsh; others use eigvalsh.
    """
    if _planar(A):
        mean = 0.5 * (A[..., 0, 0] + A[..., 1, 1])
        radius = np.hypot(0.5 * (A[..., 0, 0] - A[..., 1, 1]),
                          0.5 * (A[..., 0, 1] + A[..., 1, 0]))
        return (np.minimum(mean - radius, A[..., 2, 2]),
                np.maximum(mean + radius, A[..., 2, 2]))
    eigenvalues = np.linalg.eigvalsh(sym(A))
    return eigenvalues[..., 0], eigenvalues[..., -1]


# Absolute tolerance of every realisability test of a march (symmetry, trace 1, eigenvalues
# in [0, 1]); a scene's inlet, accepted at its own storage precision, is repaired to within
# it when loaded (orientflow.scenes.scene), so the march never refuses what the loader took.
REALISABILITY_TOLERANCE = 1e-8


def check_realisable(A: np.ndarray, tol: float = REALISABILITY_TOLERANCE) -> Realisability:
    """Check symmetry, unit trace and eigenvalues in [0, 1] of ``(..., 3, 3)`` tensors.

    Non-finite tensors count as failing.  ``tol`` is the absolute tolerance of every check.
    """
    A = np.asarray(A, dtype=float)
    finite = np.isfinite(A).all(axis=(-1, -2))
    safe = A if finite.all() else np.where(finite[..., None, None], A, ISOTROPIC)
    if _planar(safe):
        asymmetry = np.abs(safe[..., 0, 1] - safe[..., 1, 0])
    else:
        asymmetry = np.abs(safe - np.swapaxes(safe, -1, -2)).max(axis=(-1, -2))
    trace_error = np.abs(np.trace(safe, axis1=-2, axis2=-1) - 1.0)
    smallest, largest = extreme_eigenvalues(safe)
    failing = (
        ~finite
        | (asymmetry > tol)
        | (trace_error > tol)
        | (smallest < -tol)
        | (largest > 1.0 + tol)
    )
    return Realisability(
        n_nodes=int(failing.size),
        n_failing=int(failing.sum()),
        max_asymmetry=float(asymmetry.max(initial=0.0)),
        max_trace_error=float(trace_error.max(initial=0.0)),
        min_eigenvalue=float(smallest.min(initial=np.inf)),
        max_eigenvalue=float(largest.max(initial=-np.inf)),
        failing=failing,
    )
