"""The compiled kernels of :mod:`orientflow.imaging.synthetic`: moving and turning grains,
and splatting their shadows into an image.

:func:`advance_grains` moves every grain one substep through a velocity field on a grid
(midpoint rule, bilinear interpolation) and turns its axis by Jeffery's equation with
optional rotary diffusion (:func:`turn_axis`, the one implementation; the public
:func:`orientflow.imaging.synthetic.jeffery_step` calls it through :func:`turn_axes`).
:func:`splat_shadows` adds each grain's attenuation ``mu * t(d)`` to the pixels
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


@jit
def _sample(values: np.ndarray, x0: float, y0: float, dx: float, dy: float, x: float,
            y: float, out: np.ndarray) -> None:
    """Bilinear interpolation of the channels ``values[j, i, :]`` at ``(x, y)`` (clamped to
    the grid) into ``out``."""
    ny, nx, channels = values.shape
    fx = min(max((x - x0) / dx, 0.0), nx - 1.0)
    fy = min(max((y - y0) / dy, 0.0), ny - 1.0)
    i = min(int(fx), nx - 2)
    j = min(int(fy), ny - 2)
    wx, wy = fx - i, fy - j
    for c in range(channels):
        out[c] = ((1.0 - wy) * ((1.0 - wx) * values[j, i, c] + wx * values[j, i + 1, c])
                  + wy * ((1.0 - wx) * values[j + 1, i, c] + wx * values[j + 1, i + 1, c]))


@jit
def turn_axis(axes: np.ndarray, g: int, L11: float, L12: float, L21: float, L22: float,
              lam: float, dt: float, psi: float, kicks: np.ndarray) -> None:
    """Turn unit axis ``axes[g]`` over ``dt`` by Jeffery's equation with the in-plane gradient
    ``L`` (1/s) frozen, then (``psi > 0``) by a rotary-diffusion kick ``sqrt(2 D_r dt)
    (I - p p^T) kicks[g]``, ``D_r = psi |D'| / 6``, and renormalise.

    ``dp/dt = M p - (p.M p) p`` with ``M = W + lam D`` is solved by ``exp(M t) p / |...|``;
    M acts on (x, y) only and ``N = M - tr(M)/2 I`` has ``N^2 = -det(N) I``, so
    ``exp(M dt) = exp(tr(M) dt / 2) (even I + odd N dt)`` with ``even, odd = cosh(r),
    sinh(r)/r`` (or ``cos, sin`` when ``det N > 0``), ``r = sqrt(|det N|) dt``.
    """
    shear = 0.5 * (L12 + L21)
    spin = 0.5 * (L12 - L21)
    m11, m22 = lam * L11 * dt, lam * L22 * dt
    m12, m21 = (spin + lam * shear) * dt, (-spin + lam * shear) * dt
    half_trace = 0.5 * (m11 + m22)
    n11, n22 = m11 - half_trace, m22 - half_trace
    q = -(n11 * n22 - m12 * m21)
    root = math.sqrt(abs(q))
    if root < 1e-4:  # series of cosh/cos and sinh/sin: the next terms are below 1e-17
        even, odd = 1.0 + 0.5 * q, 1.0 + q / 6.0
    elif q > 0.0:
        even, odd = math.cosh(root), math.sinh(root) / root
    else:
        even, odd = math.cos(root), math.sin(root) / root
    growth = math.exp(half_trace)
    px, py, pz = axes[g, 0], axes[g, 1], axes[g, 2]
    tx = growth * (even * px + odd * (n11 * px + m12 * py))
    ty = growth * (even * py + odd * (m21 * px + n22 * py))
    norm = math.sqrt(tx * tx + ty * ty + pz * pz)
    px, py, pz = tx / norm, ty / norm, pz / norm
    if psi > 0.0:
        third = (L11 + L22) / 3.0
        deviator = math.sqrt((L11 - third) ** 2 + (L22 - third) ** 2 + third * third
                             + 2.0 * shear * shear)
        scale = math.sqrt(2.0 * psi * deviator / 6.0 * dt)
        kx, ky, kz = scale * kicks[g, 0], scale * kicks[g, 1], scale * kicks[g, 2]
        along = kx * px + ky * py + kz * pz
        px, py, pz = px + kx - along * px, py + ky - along * py, pz + kz - along * pz
        norm = math.sqrt(px * px + py * py + pz * pz)
        px, py, pz = px / norm, py / norm, pz / norm
    axes[g, 0], axes[g, 1], axes[g, 2] = px, py, pz


@jit
def turn_axes(axes: np.ndarray, gradient: np.ndarray, lam: float, dt: float, psi: float,
              kicks: np.ndarray) -> None:
    """:func:`turn_axis` for every grain, in place; ``gradient`` is ``(n, 4)``
    ``(L11, L12, L21, L22)``."""
    for g in range(axes.shape[0]):
        turn_axis(axes, g, gradient[g, 0], gradient[g, 1], gradient[g, 2], gradient[g, 3],
                  lam, dt, psi, kicks)


@jit
def advance_grains(x: np.ndarray, y: np.ndarray, axes: np.ndarray, values: np.ndarray,
                   grid: np.ndarray, bounds: np.ndarray, dt: float, turn: bool, lam: float,
                   psi: float, kicks: np.ndarray, exited: np.ndarray) -> int:
    """Move every grain one substep ``dt`` (s) in place; return how many left the bottom.

    Args:
        x, y: ``(n,)`` positions, mm (field coordinates).
        axes: ``(n, 3)`` unit axes, turned when ``turn`` (:func:`turn_axis`, gradient at the
            midpoint).
        values: ``(ny, nx, 6)`` ``u, v, L11, L12, L21, L22`` on the grid.
        grid: ``(x0, y0, dx, dy)`` of the grid, mm.
        bounds: ``(x_min, x_max, y_enter, y_exit)``, mm: x is clamped to the walls, y held
            at the entry row; a grain below ``y_exit`` is marked in ``exited``.
        kicks: ``(n, 3)`` standard normals for the rotary diffusion (read when psi > 0).
        exited: ``(n,)`` bool, set here.
    """
    x0, y0, dx, dy = grid[0], grid[1], grid[2], grid[3]
    sample = np.empty(values.shape[2])
    count = 0
    for g in range(x.size):
        _sample(values, x0, y0, dx, dy, x[g], y[g], sample)
        xm = x[g] + 0.5 * dt * sample[0]
        ym = y[g] + 0.5 * dt * sample[1]
        _sample(values, x0, y0, dx, dy, xm, ym, sample)
        x[g] = min(max(x[g] + dt * sample[0], bounds[0]), bounds[1])
        y[g] = max(y[g] + dt * sample[1], bounds[2])
        if turn:
            turn_axis(axes, g, sample[2], sample[3], sample[4], sample[5], lam, dt, psi, kicks)
        exited[g] = y[g] > bounds[3]
        if exited[g]:
            count += 1
    return count
