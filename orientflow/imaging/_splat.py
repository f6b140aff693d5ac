"""The compiled kernels of :mod:`orientflow.imaging.synthetic`: moving and turning grains,
and splatting their shadows into an image.

:func:`advance_grains` moves every grain one substep through a velocity field on a grid
(midpoint rule, bilinear interpolation; :func:`advance_grains_axisymmetric` in a cylinder)
and turns its axis by Jeffery's equation with optional rotary diffusion (:func:`turn_axis`,
the one implementation; the public :func:`orientflow.imaging.synthetic.jeffery_step` calls
it through :func:`turn_axes`).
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
def turn_axis(axes: np.ndarray, g: int, L: np.ndarray, lam: float, dt: float, psi: float,
              xi_x: float, xi_y: float, xi_z: float) -> None:
    """Turn unit axis ``axes[g]`` over ``dt`` by Jeffery's equation with the gradient ``L``
    (3x3, 1/s, ``L[a, b] = d v_a / d x_b``) frozen, then (``psi > 0``) by a rotary-diffusion
    kick ``sqrt(2 D_r dt) (I - p p^T) xi``, ``D_r = psi |D'| / 6``, ``xi`` standard normal,
    and renormalise.

    ``dp/dt = M p - (p.M p) p`` with ``M = W + lam D`` is solved by ``exp(M t) p / |...|``:
    the action of the exponential is its Taylor series, applied in pieces of
    ``|M dt|_F <= 1/2`` and summed until a term is below 1e-17 of the axis.
    """
    grow, shrink = 0.5 * (1.0 + lam) * dt, 0.5 * (1.0 - lam) * dt
    m00, m11, m22 = lam * L[0, 0] * dt, lam * L[1, 1] * dt, lam * L[2, 2] * dt
    m01, m10 = grow * L[0, 1] - shrink * L[1, 0], grow * L[1, 0] - shrink * L[0, 1]
    m02, m20 = grow * L[0, 2] - shrink * L[2, 0], grow * L[2, 0] - shrink * L[0, 2]
    m12, m21 = grow * L[1, 2] - shrink * L[2, 1], grow * L[2, 1] - shrink * L[1, 2]
    size = math.sqrt(m00 * m00 + m11 * m11 + m22 * m22 + m01 * m01 + m10 * m10 + m02 * m02
                     + m20 * m20 + m12 * m12 + m21 * m21)
    pieces = max(1, int(math.ceil(2.0 * size)))
    scale = 1.0 / pieces
    px, py, pz = axes[g, 0], axes[g, 1], axes[g, 2]
    for _ in range(pieces):
        tx, ty, tz = px, py, pz
        for k in range(1, 40):
            factor = scale / k
            tx, ty, tz = (factor * (m00 * tx + m01 * ty + m02 * tz),
                          factor * (m10 * tx + m11 * ty + m12 * tz),
                          factor * (m20 * tx + m21 * ty + m22 * tz))
            px, py, pz = px + tx, py + ty, pz + tz
            if abs(tx) + abs(ty) + abs(tz) < 1e-17:
                break
        norm = math.sqrt(px * px + py * py + pz * pz)
        px, py, pz = px / norm, py / norm, pz / norm
    if psi > 0.0:
        third = (L[0, 0] + L[1, 1] + L[2, 2]) / 3.0
        deviator = math.sqrt(
            (L[0, 0] - third) ** 2 + (L[1, 1] - third) ** 2 + (L[2, 2] - third) ** 2
            + 0.5 * ((L[0, 1] + L[1, 0]) ** 2 + (L[0, 2] + L[2, 0]) ** 2
                     + (L[1, 2] + L[2, 1]) ** 2))
        kick = math.sqrt(2.0 * psi * deviator / 6.0 * dt)
        kx, ky, kz = kick * xi_x, kick * xi_y, kick * xi_z
        along = kx * px + ky * py + kz * pz
        px, py, pz = px + kx - along * px, py + ky - along * py, pz + kz - along * pz
        norm = math.sqrt(px * px + py * py + pz * pz)
        px, py, pz = px / norm, py / norm, pz / norm
    axes[g, 0], axes[g, 1], axes[g, 2] = px, py, pz


@jit
def turn_axes(axes: np.ndarray, gradient: np.ndarray, lam: float, dt: float, psi: float,
              kicks: np.ndarray) -> None:
    """:func:`turn_axis` for every grain, in place; ``gradient`` is ``(n, 3, 3)``, ``kicks``
    ``(n, 3)`` standard normals (read when psi > 0)."""
    for g in range(axes.shape[0]):
        if psi > 0.0:
            turn_axis(axes, g, gradient[g], lam, dt, psi, kicks[g, 0], kicks[g, 1], kicks[g, 2])
        else:
            turn_axis(axes, g, gradient[g], lam, dt, 0.0, 0.0, 0.0, 0.0)


@jit
def _flow_at(values: np.ndarray, grid: np.ndarray, axisymmetric: bool, x: float, y: float,
             z: float, sample: np.ndarray, L: np.ndarray) -> tuple[float, float, float]:
    """Velocity ``(u_x, v, u_z)`` (mm/s) at ``(x, y, z)`` and its gradient into ``L`` (3x3).

    Planar: ``values`` holds ``u, v, L11, L12, L21, L22`` and z plays no part.
    Axisymmetric (swirl-free, the axis at x = z = 0): ``values`` holds ``u_r, v, du_r/dr,
    du_r/dy, dv/dr, dv/dy, u_r/r`` on the meridional grid; with ``c, s = x/r, z/r`` the
    Cartesian gradient is ``Q L_cyl Q^T``, ``Q = [e_r, e_y, e_theta]``.
    """
    if not axisymmetric:
        _sample(values, grid[0], grid[1], grid[2], grid[3], x, y, sample)
        L[0, 0], L[0, 1], L[1, 0], L[1, 1] = sample[2], sample[3], sample[4], sample[5]
        return sample[0], sample[1], 0.0
    r = math.sqrt(x * x + z * z)
    c, s = (x / r, z / r) if r > 0.0 else (1.0, 0.0)
    _sample(values, grid[0], grid[1], grid[2], grid[3], r, y, sample)
    a11, a12, a21, a22, a33 = sample[2], sample[3], sample[4], sample[5], sample[6]
    L[0, 0], L[0, 1], L[0, 2] = c * c * a11 + s * s * a33, c * a12, c * s * (a11 - a33)
    L[1, 0], L[1, 1], L[1, 2] = c * a21, a22, s * a21
    L[2, 0], L[2, 1], L[2, 2] = c * s * (a11 - a33), s * a12, s * s * a11 + c * c * a33
    return sample[0] * c, sample[1], sample[0] * s


@jit
def _seed(seed: int) -> None:
    # Inside a compiled kernel np.random is numba's own generator (no Generator objects
    # there); the caller seeds it from its seeded numpy Generator, so runs repeat.
    np.random.seed(seed)  # noqa: NPY002


@jit
def advance_grains(x: np.ndarray, y: np.ndarray, z: np.ndarray, axes: np.ndarray,
                   values: np.ndarray, grid: np.ndarray, bounds: np.ndarray,
                   axisymmetric: bool, durations: np.ndarray, max_strain: float,
                   max_move: float, turn: bool,
                   lam: float, psi: float, seed: int, exited: np.ndarray,
                   tally: np.ndarray) -> int:
    """Move every grain for ``durations[g]`` seconds in place; return how many left the bottom.

    Each grain takes its own steps, short enough that ``|L|_F dt <= max_strain`` and
    ``|u| dt <= max_move`` (mm) at the step's start (the velocity changes by about that
    fraction over a step, and no step jumps over a grid cell unseen): the midpoint
    rule for the position, :func:`turn_axis` with the midpoint's gradient for the axis.  A
    grain that passes ``y_exit`` stops there: ``exited[g]`` is set and ``durations[g]`` keeps
    the time it has left (the caller puts it back at the entry row and moves it on); every
    other grain ends with ``durations[g] = 0``.

    Args:
        x, y, z: ``(n,)`` positions, mm (the beam along z; planar flow ignores z).
        axes: ``(n, 3)`` unit axes, turned when ``turn``.
        values: the grid's channels (:func:`_flow_at`); grid: ``(x0, y0, dx, dy)``, mm.
        bounds: ``(x_min, x_max, y_enter, y_exit)``, mm: x is clamped to the walls (in a
            cylinder ``sqrt(x^2 + z^2) <= x_max``), y held at the entry row.
        seed: seeds the standard normals of the rotary diffusion (read when psi > 0).
        exited: ``(n,)`` bool, set here.
        tally: ``(1,)`` int64, the steps taken are added to it.
    """
    if psi > 0.0:
        _seed(seed)
    sample = np.empty(values.shape[2])
    L = np.zeros((3, 3))
    count = 0
    for g in range(x.size):
        left = durations[g]
        exited[g] = False
        while left > 0.0:
            ux, vy, uz = _flow_at(values, grid, axisymmetric, x[g], y[g], z[g], sample, L)
            strain = math.sqrt(np.sum(L * L))
            speed = math.sqrt(ux * ux + vy * vy + uz * uz)
            dt = left
            if strain * dt > max_strain:
                dt = max_strain / strain
            if speed * dt > max_move:
                dt = max_move / speed
            ux, vy, uz = _flow_at(values, grid, axisymmetric, x[g] + 0.5 * dt * ux,
                                  y[g] + 0.5 * dt * vy, z[g] + 0.5 * dt * uz, sample, L)
            x[g] += dt * ux
            y[g] = max(y[g] + dt * vy, bounds[2])
            if axisymmetric:
                z[g] += dt * uz
                r = math.sqrt(x[g] * x[g] + z[g] * z[g])
                if r > bounds[1]:
                    x[g] *= bounds[1] / r
                    z[g] *= bounds[1] / r
            else:
                x[g] = min(max(x[g], bounds[0]), bounds[1])
            if turn:
                if psi > 0.0:
                    xi = np.random.standard_normal(3)  # noqa: NPY002 (see _seed)
                    turn_axis(axes, g, L, lam, dt, psi, xi[0], xi[1], xi[2])
                else:
                    turn_axis(axes, g, L, lam, dt, 0.0, 0.0, 0.0, 0.0)
            left -= dt
            tally[0] += 1
            if y[g] > bounds[3]:
                exited[g] = True
                count += 1
                break
        durations[g] = max(left, 0.0)
    return count
