"""The compiled splat of :mod:`orientflow.imaging.synthetic`: ellipsoid shadows into an image.

One kernel, :func:`splat_shadows`, adds each grain's attenuation ``mu * t(d)`` to the pixels
its shadow covers, ``t(d) = t_max sqrt(1 - d^T S^-1 d)`` (the closed-form thickness of an
ellipsoid along the beam, derived in :func:`orientflow.imaging.synthetic.shadow_ellipses`).
Per grain it walks only the image rows inside the shadow and, per row, only the columns
between the two roots of ``d^T S^-1 d = 1``, so the work is the shadow's area, not its
bounding box.  Compiled with numba on first use (cached on disk) through
:func:`orientflow.schemes.kernels.jit`; without numba it runs as plain Python, correct but
orders of magnitude slower.
"""

from __future__ import annotations

import math

import numpy as np

from orientflow.schemes.kernels import jit


@jit
def splat_shadows(image: np.ndarray, centre_col: np.ndarray, centre_row: np.ndarray,
                  inverse_11: np.ndarray, inverse_12: np.ndarray, inverse_22: np.ndarray,
                  half_rows: np.ndarray, peak: np.ndarray) -> None:
    """Add every grain's attenuation to ``image`` in place.

    Args:
        image: ``(rows, cols)`` float64 accumulator of ``sum mu t`` (dimensionless), pixel
            ``(r, c)`` centred at column ``c``, row ``r``.
        centre_col, centre_row: ``(n,)`` shadow centres in pixel units (same frame as image).
        inverse_11, inverse_12, inverse_22: ``(n,)`` entries of ``S^-1`` (1/pixel^2), S the
            shadow ellipse's 2x2 matrix (``d^T S^-1 d <= 1`` inside).
        half_rows: ``(n,)`` the shadow's half-extent along rows, ``sqrt(S_22)``, pixels.
        peak: ``(n,)`` ``mu * t_max``, the attenuation at the shadow's centre.
    """
    rows, cols = image.shape
    for g in range(centre_col.size):
        cx, cy = centre_col[g], centre_row[g]
        i11, i12, i22 = inverse_11[g], inverse_12[g], inverse_22[g]
        first = max(0, int(math.ceil(cy - half_rows[g])))
        last = min(rows - 1, int(math.floor(cy + half_rows[g])))
        for r in range(first, last + 1):
            dy = r - cy
            # Columns where i11 dx^2 + 2 i12 dy dx + i22 dy^2 < 1.
            disc = (i12 * dy) ** 2 - i11 * (i22 * dy * dy - 1.0)
            if disc <= 0.0:
                continue
            root = math.sqrt(disc)
            left = max(0, int(math.ceil(cx + (-i12 * dy - root) / i11)))
            right = min(cols - 1, int(math.floor(cx + (-i12 * dy + root) / i11)))
            row_term = i22 * dy * dy
            for c in range(left, right + 1):
                dx = c - cx
                q = i11 * dx * dx + 2.0 * i12 * dx * dy + row_term
                if q < 1.0:
                    image[r, c] += peak[g] * math.sqrt(1.0 - q)


@jit
def transmit(attenuation: np.ndarray, factor: int, out: np.ndarray) -> None:
    """``out[r, c] = mean of exp(-attenuation)`` over the ``factor x factor`` block of fine
    pixels of detector pixel ``(r, c)``: a detector pixel integrates intensity, so the
    exponential comes before the average (``out`` is ``(rows, cols)``)."""
    rows, cols = out.shape
    scale = 1.0 / (factor * factor)
    for r in range(rows):
        for c in range(cols):
            total = 0.0
            for i in range(factor):
                for j in range(factor):
                    total += math.exp(-attenuation[r * factor + i, c * factor + j])
            out[r, c] = total * scale
