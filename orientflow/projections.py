"""Between the model's 3D orientation tensor and the experiment's 2D measurement.

Conventions (docs/model.md section 4; thesis eqs. 3.16, 4.1-4.3):

* ``Q`` is the measured 2D traceless tensor, shape ``(..., 2, 2)``, ``Q11 = -Q22``.  Its
  norm ``|Q|_F`` is in [0, 1] and equals the eigenvalue gap of the trace-1 tensor
  ``T = Q / sqrt(2) + I/2`` (eq. 4.2, the "visual form").
* ``A`` is the model's 3D orientation tensor of grain symmetry axes, shape ``(..., 3, 3)``.
  Its 2D form is ``A[:2, :2] + (A33 / 2) I`` (eq. 4.1), trace 1.
* Angles are axial, in radians, in ``(-pi/2, pi/2]``, measured from the x axis (to the right)
  towards the y axis (downward, so a positive angle points down-right on an image with y down).

A measurement states which axis its Q describes (``MEASUREMENT_CONVENTIONS``):

* ``"symmetry_axis"``: the distribution of grain symmetry axes, like the model's A.
* ``"long_axis"``: the grains' long axes seen in the image.  For prolate grains (r_g > 0)
  this is the symmetry axis.  For oblate grains (r_g < 0, lentils) the symmetry axis is the
  short axis (the thickness), so the long-axis tensor is the symmetry-axis tensor turned by
  90 degrees in the plane: ``T_long = I - T_symmetry``, i.e. ``Q_long = -Q_symmetry``, with
  the same ordering.
* ``"spectral"``: the Fourier spectral tensor of the radiographs (PynamiX), whose principal
  axis is perpendicular to the grains' long axis: ``Q_long = -Q_spectral``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from orientflow.errors import ConfigError

MEASUREMENT_CONVENTIONS = ("symmetry_axis", "long_axis", "spectral")
SQRT2 = np.sqrt(2.0)
_I2 = np.eye(2)


def visual_form(Q: np.ndarray) -> np.ndarray:
    """The experiment's trace-1 2D tensor ``T = Q / sqrt(2) + I/2`` (eq. 4.2).

    Args:
        Q: traceless symmetric tensors, shape ``(..., 2, 2)``.

    Returns:
        ``T``, shape ``(..., 2, 2)``, trace 1; eigenvalues ``1/2 +- |Q|_F / 2``.
    """
    return np.asarray(Q, dtype=float) / SQRT2 + 0.5 * _I2


def traceless_form(T: np.ndarray) -> np.ndarray:
    """Inverse of :func:`visual_form`: ``Q = sqrt(2) (T - I/2)``, shape ``(..., 2, 2)``."""
    return SQRT2 * (np.asarray(T, dtype=float) - 0.5 * _I2)


def project_2d(A: np.ndarray) -> np.ndarray:
    """The model's 2D trace-1 tensor ``A[:2, :2] + (A33 / 2) I`` (eq. 4.1).

    The out-of-plane share is split evenly between the two in-plane directions, which keeps
    the trace at 1 and the in-plane principal axes unchanged.

    Args:
        A: orientation tensors, shape ``(..., 3, 3)``, trace 1.

    Returns:
        Shape ``(..., 2, 2)``.
    """
    A = np.asarray(A, dtype=float)
    return A[..., :2, :2] + 0.5 * A[..., 2, 2][..., None, None] * _I2


def principal_angle(T: np.ndarray) -> np.ndarray:
    """Axial angle of the larger-eigenvalue eigenvector of 2D tensors (eq. 4.3).

    Closed form ``theta = atan2(2 T12, T11 - T22) / 2``; isotropic tensors give 0.

    Args:
        T: symmetric tensors, shape ``(..., 2, 2)`` (trace-1 or traceless alike).

    Returns:
        Radians, shape ``(...)``, in ``(-pi/2, pi/2]``.
    """
    T = np.asarray(T, dtype=float)
    theta = 0.5 * np.arctan2(2.0 * T[..., 0, 1], T[..., 0, 0] - T[..., 1, 1])
    # atan2(-0.0, negative) is -pi: the vertical axis belongs at +pi/2, not -pi/2.
    return np.where(theta <= -0.5 * np.pi, theta + np.pi, theta)


def ordering_2d(T: np.ndarray) -> np.ndarray:
    """Eigenvalue gap ``a1 - a2`` of symmetric 2D tensors, shape ``(...)``.

    For a trace-1 tensor this is the 2D ordering, 0 isotropic and 1 perfectly aligned; for
    ``T = visual_form(Q)`` it equals ``|Q|_F``.
    """
    T = np.asarray(T, dtype=float)
    return np.hypot(T[..., 0, 0] - T[..., 1, 1], 2.0 * T[..., 0, 1])


def wrap_axial(angle: np.ndarray) -> np.ndarray:
    """Wrap axial angle differences into ``[-pi/2, pi/2)``, radians, same shape."""
    return np.mod(np.asarray(angle, dtype=float) + 0.5 * np.pi, np.pi) - 0.5 * np.pi


def to_symmetry_axis(Q: np.ndarray, r_g: float, convention: str) -> np.ndarray:
    """A measured Q in the symmetry-axis convention, comparable with the model's A.

    Args:
        Q: traceless tensors, shape ``(..., 2, 2)``, in ``convention``.
        r_g: the grain's shape ratio; its sign decides whether the long axis is the
            symmetry axis (prolate, r_g >= 0) or perpendicular to it (oblate, r_g < 0).
        convention: one of ``MEASUREMENT_CONVENTIONS`` (see the module docstring).

    Returns:
        ``Q`` or ``-Q`` (a 90-degree turn in the plane), shape ``(..., 2, 2)``.
    """
    if convention not in MEASUREMENT_CONVENTIONS:
        raise ConfigError(f"measurement convention must be one of {MEASUREMENT_CONVENTIONS}, "
                         f"got {convention!r}")
    Q = np.asarray(Q, dtype=float)
    flips = {"symmetry_axis": False, "long_axis": r_g < 0, "spectral": r_g >= 0}[convention]
    return -Q if flips else Q.copy()


def from_symmetry_axis(Q: np.ndarray, r_g: float, convention: str) -> np.ndarray:
    """Inverse of :func:`to_symmetry_axis` (the map is its own inverse)."""
    return to_symmetry_axis(Q, r_g, convention)


@dataclass(frozen=True)
class Lift:
    """3D tensors lifted from 2D measurements, and what the lift had to report.

    Attributes:
        A: shape ``(..., 3, 3)``, symmetric, trace 1, ``A13 = A23 = 0``.
        non_realisable: boolean ``(...)``, lifted nodes with an eigenvalue outside [0, 1].
        clipped: boolean ``(...)``, measured nodes that are not realisable themselves
            (``|Q|_F > 1``: a 2D eigenvalue below 0, possible with noise) and were scaled
            to ``|Q|_F = 1`` before lifting (always False for the thesis lift, which does
            not clip).  They are reported, never changed silently.
        method: ``"round_trip"``, ``"thesis"`` or ``"fixed_share"``.
        options: the method's options as used (e.g. ``{"fraction": 1/3}``).
    """

    A: np.ndarray
    non_realisable: np.ndarray
    clipped: np.ndarray
    method: str
    options: dict = field(default_factory=dict)

    @property
    def n_non_realisable(self) -> int:
        return int(self.non_realisable.sum())

    @property
    def n_clipped(self) -> int:
        return int(self.clipped.sum())

    def report(self) -> dict:
        """What a scene's provenance records about the lift (JSON-ready)."""
        return {"method": self.method, **{k: float(v) for k, v in self.options.items()},
                "n_nodes": int(self.clipped.size), "n_clipped": self.n_clipped,
                "n_non_realisable": self.n_non_realisable}


def _embed(in_plane: np.ndarray, A33: np.ndarray) -> np.ndarray:
    A = np.zeros((*in_plane.shape[:-2], 3, 3))
    A[..., :2, :2] = in_plane
    A[..., 2, 2] = A33
    return A


def _non_realisable(A: np.ndarray, tol: float = 1e-12) -> np.ndarray:
    eigenvalues = np.linalg.eigvalsh(A)
    return (eigenvalues[..., 0] < -tol) | (eigenvalues[..., -1] > 1.0 + tol)


def _clip_to_realisable(Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``Q`` with every ``|Q|_F > 1`` scaled to 1 (a 2D eigenvalue of 0), and the mask of the
    nodes that were beyond round-off of 1 (a perfectly aligned measurement, ``|Q|_F = 1`` up
    to the last bit, is scaled but not reported as clipped)."""
    norm = np.sqrt(np.einsum("...ab,...ab->...", Q, Q))
    beyond = norm > 1.0
    clipped = norm > 1.0 + 1e-12
    return Q / np.where(beyond, norm, 1.0)[..., None, None], clipped


# The round-trip lift's default out-of-plane fraction f, a = f * 2 lambda_min(T): f = 1/3
# makes the lifted A uniaxial about the measured in-plane axis (its two minor eigenvalues
# equal, ``lambda_min - a/2 = a``), the assumption that needs no knowledge of the flow.
# Twin experiments (docs/lifts.md) put the best f per scene between about 0.2 and 0.6.
UNIAXIAL_FRACTION = 1.0 / 3.0


def lift_round_trip(Q: np.ndarray, fraction: float = UNIAXIAL_FRACTION) -> Lift:
    """The lift that inverts the projection (eq. 4.1) exactly: the default.

    With ``T = visual_form(Q)`` and ``lambda_min`` its smaller eigenvalue, the out-of-plane
    share is ``A33 = a = fraction * 2 lambda_min`` and the in-plane part ``T - (a/2) I``, so
    ``project_2d(lift(T)) == T`` (to round-off) for every realisable measured T, and the
    lifted eigenvalues ``lambda_max - a/2``, ``lambda_min - a/2 = (1 - fraction) lambda_min``
    and ``a`` are all in [0, 1].  ``fraction`` in [0, 1] spans every realisable A that
    projects to T with no out-of-plane tilt; it is not measured (a per-scene nuisance:
    choose it by a rule or fit it, :mod:`orientflow.fitting.inlet`).  ``fraction = 1/3`` (default)
    gives the uniaxial tensor about the measured in-plane axis.

    Measured nodes that are not realisable (``|Q|_F > 1``, a negative 2D eigenvalue, which
    noise can produce) cannot round-trip into a realisable A: they are scaled to
    ``|Q|_F = 1`` first and flagged in ``clipped``.

    Args:
        Q: traceless tensors, shape ``(..., 2, 2)``, symmetry-axis convention.
        fraction: ``f`` in [0, 1].
    """
    if not 0.0 <= fraction <= 1.0:
        raise ConfigError(f"the round-trip lift's fraction must be in [0, 1], got "
                          f"{fraction!r}")
    Q, clipped = _clip_to_realisable(np.asarray(Q, dtype=float))
    T = visual_form(Q)
    # Eigenvalues of T are (1 +- |Q|_F) / 2.
    lambda_min = 0.5 * (1.0 - np.sqrt(np.einsum("...ab,...ab->...", Q, Q)))
    a = 2.0 * fraction * np.maximum(lambda_min, 0.0)
    A = _embed(T - 0.5 * a[..., None, None] * _I2, a)
    return Lift(A=A, non_realisable=_non_realisable(A), clipped=clipped, method="round_trip",
                options={"fraction": float(fraction)})


def lift_thesis(Q: np.ndarray) -> Lift:
    """The thesis's 2D-to-3D lift (eq. 3.16), kept for faithfulness; flags what it breaks.

    ``A33 = Q11 - Q22``, ``A'11 = Q11 + 1/2 - A33/2``, ``A'22 = Q22 + 1/2 - A33/2``,
    ``A'12 = Q12``.  Trace is 1, but ``A33 < 0`` (not positive semi-definite) wherever
    ``Q11 < 0``; those nodes are reported in ``non_realisable``.  Defects: besides that, it
    does not round-trip (its projection is ``[[1/2, Q12], [Q12, 1/2 - Q11]] + ...`` rather
    than T) and ties the out-of-plane share to the in-plane angle.

    Args:
        Q: traceless tensors, shape ``(..., 2, 2)``.
    """
    Q = np.asarray(Q, dtype=float)
    A33 = Q[..., 0, 0] - Q[..., 1, 1]
    in_plane = Q + (0.5 - 0.5 * A33)[..., None, None] * _I2
    A = _embed(in_plane, A33)
    return Lift(A=A, non_realisable=_non_realisable(A),
                clipped=np.zeros(A33.shape, dtype=bool), method="thesis")


def lift_fixed_share(Q: np.ndarray, out_of_plane: float = 1.0 / 3.0) -> Lift:
    """An always-realisable lift with a fixed out-of-plane share ``A33 = out_of_plane``.

    The in-plane part is ``(1 - A33) T`` with ``T = visual_form(Q)``, so the in-plane principal
    axes and the 2D ordering are those of the measurement and the eigenvalues are
    ``(1 - A33)(1 +- |Q|_F)/2`` and ``A33``, all in [0, 1].  Nodes with ``|Q|_F > 1``
    (possible with noise) are first scaled to ``|Q|_F = 1`` and flagged in ``clipped``.
    Defect: it does not round-trip.  Projecting the result with :func:`project_2d` gives
    ``T`` with its eigenvalue gap scaled by ``1 - A33`` (2/3 at the default), so the march
    starts from a less ordered state than measured, and a fit absorbs that bias into the
    law's parameters.  Exact only for ``out_of_plane = 0``.

    Args:
        Q: traceless tensors, shape ``(..., 2, 2)``.
        out_of_plane: ``A33`` in [0, 1]; the default 1/3 is the isotropic share.
    """
    if not 0.0 <= out_of_plane <= 1.0:
        raise ConfigError(f"out_of_plane must be in [0, 1], got {out_of_plane!r}")
    Q, clipped = _clip_to_realisable(np.asarray(Q, dtype=float))
    A = _embed((1.0 - out_of_plane) * visual_form(Q),
               np.full(clipped.shape, float(out_of_plane)))
    return Lift(A=A, non_realisable=_non_realisable(A), clipped=clipped, method="fixed_share",
                options={"out_of_plane": float(out_of_plane)})


LIFTS = {"round_trip": lift_round_trip, "thesis": lift_thesis, "fixed_share": lift_fixed_share}
DEFAULT_LIFT = "round_trip"


def lift(Q: np.ndarray, method: str = DEFAULT_LIFT, **options: float) -> Lift:
    """Lift 2D measurements ``(..., 2, 2)`` to 3D by ``method`` (a key of ``LIFTS``).

    ``"round_trip"`` (default; option ``fraction``), ``"thesis"`` (eq. 3.16, no options) and
    ``"fixed_share"`` (option ``out_of_plane``); see the lift functions for their defects.
    """
    if method not in LIFTS:
        raise ConfigError(f"lift method must be one of {sorted(LIFTS)}, got {method!r}")
    return LIFTS[method](Q, **options)
