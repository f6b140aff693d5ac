"""Synthetic radiographs (orientflow.imaging.synthetic): the projection, the counts, the axes'
statistics, Jeffery's equation, the flow of grains, and reproducibility."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import orientflow as of
from orientflow.errors import ConfigError
from orientflow.imaging import synthetic
from orientflow.projections import principal_angle

RICE = synthetic.grain_semi_axes("rice")


def _rotated(eigenvalues, seed):
    R = np.linalg.qr(np.random.default_rng(seed).standard_normal((3, 3)))[0]
    return R @ np.diag(eigenvalues) @ R.T


def _tilted_axis(in_plane_angle, out_of_plane_angle):
    c = np.cos(out_of_plane_angle)
    return np.array([c * np.cos(in_plane_angle), c * np.sin(in_plane_angle),
                     np.sin(out_of_plane_angle)])


@pytest.mark.parametrize("grain", ["rice", "lentil"])
def test_projected_thickness_matches_a_ray_march(grain):
    a, b = synthetic.grain_semi_axes(grain)
    axis = _tilted_axis(0.7, 0.5)
    rng = np.random.default_rng(3)
    S, _ = synthetic.shadow_ellipses(axis[None], a, b)
    offsets = rng.uniform(-1.1, 1.1, (300, 2)) * np.sqrt(np.diag(S[0]))
    # March each ray along z in steps dz and count the samples inside r^T Sigma^-1 r <= 1:
    # the chord is then known to within one step at each end, so 2 dz bounds the error.
    dz = 2e-3
    z = np.arange(-max(a, b) - dz, max(a, b) + dz, dz)
    sigma_inverse = np.linalg.inv(b * b * np.eye(3) + (a * a - b * b) * np.outer(axis, axis))
    points = np.concatenate([np.broadcast_to(offsets[:, None, :], (300, z.size, 2)),
                             np.broadcast_to(z[None, :, None], (300, z.size, 1))], axis=-1)
    inside = np.einsum("...i,ij,...j->...", points, sigma_inverse, points) <= 1.0
    marched = inside.sum(axis=1) * dz
    closed = synthetic.projected_thickness(axis, a, b, offsets)
    assert np.count_nonzero(marched) > 50 and np.count_nonzero(marched == 0) > 20
    np.testing.assert_allclose(closed, marched, atol=2 * dz)
    # Through the centre of an axis along the beam, the chord is the full length 2a.
    assert synthetic.projected_thickness(np.array([0, 0, 1.0]), a, b, np.zeros(2)) == (
        pytest.approx(2 * a, rel=1e-12))


def test_the_splat_draws_the_closed_form_thickness_at_pixel_centres():
    a, b = RICE
    axis = _tilted_axis(-0.4, 0.3)
    pixel, mu, counts = 0.1, 0.2, 1000.0
    _, expected = synthetic.render_frames(
        [40.3], [35.7], axis[None], grain="rice", shape=(80, 90), pixel_size_mm=pixel, seed=0,
        incident_counts=counts, attenuation_per_mm=mu, supersample=1)
    rows, cols = np.mgrid[0:80, 0:90]
    offsets = np.stack([(cols - 40.3) * pixel, (rows - 35.7) * pixel], axis=-1)
    thickness = synthetic.projected_thickness(axis, a, b, offsets)
    # Same arithmetic in another order: agreement to round-off.
    np.testing.assert_allclose(expected, counts * np.exp(-mu * thickness), rtol=1e-12)


@pytest.mark.parametrize("angle", [0.0, 0.6, -1.2])
def test_a_prolate_grains_shadow_lies_along_its_projected_axis(angle):
    a, b = RICE
    axis = _tilted_axis(angle, 0.4)
    pixel = 0.04
    _, expected = synthetic.render_frames(
        [150.0], [150.0], axis[None], grain="rice", shape=(300, 300), pixel_size_mm=pixel,
        seed=0, incident_counts=1.0, supersample=1)
    shadow = expected < 1.0
    rows, cols = np.nonzero(shadow)
    S, _ = synthetic.shadow_ellipses(axis[None], a, b)
    area = np.pi * np.sqrt(np.linalg.det(S[0])) / pixel**2
    # Counting pixel centres: the error is of the order of the perimeter (~500 px) over
    # the area (~10^4 px) times a fraction, well under 2 %.
    assert shadow.sum() == pytest.approx(area, rel=0.02)
    offsets = np.stack([cols - 150.0, rows - 150.0])
    moment = offsets @ offsets.T / offsets.shape[1]
    assert principal_angle(moment) == pytest.approx(angle, abs=0.01)
    elongation = np.sqrt(np.linalg.eigvalsh(moment))
    assert elongation[1] / elongation[0] > 3.0


def test_mean_counts_follow_beer_lambert():
    a, b = RICE
    axis = _tilted_axis(0.2, 0.0)
    mu, counts, n_frames = 0.6, 400.0, 400
    frames, expected = synthetic.render_frames(
        [12.0], [10.0], axis[None], grain="rice", shape=(20, 24), pixel_size_mm=0.25, seed=5,
        n_frames=n_frames, incident_counts=counts, attenuation_per_mm=mu, supersample=1)
    rows, cols = np.mgrid[0:20, 0:24]
    offsets = np.stack([(cols - 12.0) * 0.25, (rows - 10.0) * 0.25], axis=-1)
    beer_lambert = counts * np.exp(-mu * synthetic.projected_thickness(axis, a, b, offsets))
    assert beer_lambert.min() < 0.5 * counts
    # The mean of n Poisson counts has standard deviation sqrt(lambda / n): 4.5 sigma over
    # 480 pixels fails by chance with probability ~3e-3... for a fixed seed, never.
    sigma = np.sqrt(beer_lambert / n_frames)
    assert np.all(np.abs(frames.mean(axis=0) - beer_lambert) < 4.5 * sigma)
    variance_ratio = frames.var(axis=0, ddof=1) / beer_lambert
    assert variance_ratio.mean() == pytest.approx(1.0, abs=0.03)


@pytest.mark.parametrize("eigenvalues", [(1 / 3, 1 / 3, 1 / 3), (0.6, 0.25, 0.15),
                                         (0.9, 0.06, 0.04), (0.55, 0.45, 0.0)])
def test_sampled_axes_have_the_requested_second_moment(eigenvalues):
    A = _rotated(eigenvalues, 1)
    n = 200_000
    axes = synthetic.sample_axes(A, n, np.random.default_rng(2))
    np.testing.assert_allclose(np.linalg.norm(axes, axis=1), 1.0, atol=1e-12)
    # Each entry of p p^T is bounded by 1, so its mean's standard error is below 1/sqrt(n).
    np.testing.assert_allclose(axes.T @ axes / n, A, atol=4.5 / np.sqrt(n))


def _slow_hopper():
    return of.kinematic_hopper(nx=40, ny=50, spacing=1.712, outlet_width=10.0, width=66.0,
                               mean_velocity=10.0, r_g=(RICE[0] - RICE[1]) / (RICE[0] + RICE[1]))


def test_the_truth_of_grains_drawn_from_a_given_A_recovers_it():
    A = _rotated((0.6, 0.3, 0.1), 4)
    n_grains, n_frames = 3000, 3
    sequence = synthetic.synthesize(
        _slow_hopper(), grain="rice", n_grains=n_grains, n_frames=n_frames, shape=(96, 96),
        pixel_size_mm=0.5, fps_hz=20.0, depth_mm=10.0, seed=7, orientation=A, cell_px=32,
        warmup_s=0.0)
    truth = sequence.truth
    weights = truth.grains_per_cell[..., None, None]
    mean = np.nansum(truth.A * weights, axis=(0, 1)) / weights.sum()
    # The grains keep their draws from frame to frame, so the samples are the distinct
    # grains seen (the frames' count over n_frames), each entry bounded by 1.
    distinct = truth.grains_per_cell.sum() / n_frames
    np.testing.assert_allclose(mean, A, atol=4.5 / np.sqrt(distinct))
    assert np.all(np.isfinite(truth.A)) and truth.A.shape == (3, 3, 3, 3)
    np.testing.assert_allclose(np.trace(truth.A, axis1=-2, axis2=-1), 1.0, atol=1e-12)


def test_jeffery_rotation_in_simple_shear_follows_the_jeffery_orbit():
    a, b = RICE
    aspect = a / b
    lam = synthetic.jeffery_lambda((a - b) / (a + b))
    assert lam == pytest.approx((aspect**2 - 1) / (aspect**2 + 1), rel=1e-12)
    shear = 2.0  # 1/s; u = shear * y
    L = np.array([[0.0, shear], [0.0, 0.0]])
    period = np.pi * (aspect + 1 / aspect) / shear
    start = np.stack([_tilted_axis(0.3, 0.0), _tilted_axis(1.0, 0.6)])
    steps = 400
    dt = period / steps
    axes = start.copy()
    history = [axes]
    for _ in range(steps):
        axes = synthetic.jeffery_step(axes, np.broadcast_to(L, (2, 2, 2)), lam, dt)
        history.append(axes)
    history = np.array(history)

    def jeffery(_, p):
        L3 = np.zeros((3, 3))
        L3[:2, :2] = L
        D, W = 0.5 * (L3 + L3.T), 0.5 * (L3 - L3.T)
        return W @ p + lam * (D @ p - (p @ D @ p) * p)

    times = np.arange(steps + 1) * dt
    for k in range(2):
        exact = solve_ivp(jeffery, (0, period), start[k], t_eval=times, rtol=1e-11,
                          atol=1e-12).y.T
        # The step is exact for a constant gradient: only the ODE solver's error remains.
        np.testing.assert_allclose(history[:, k], exact, atol=1e-8)
    # In the shear plane A = p p^T returns after one period (p -> -p) and not before; out
    # of it A13, A23 change sign.
    A = history[..., :, None] * history[..., None, :]
    np.testing.assert_allclose(A[-1, 0], A[0, 0], atol=1e-9)
    assert np.abs(A[steps // 2, 0] - A[0, 0]).max() > 0.1
    np.testing.assert_allclose(A[-1, 1][:2, :2], A[0, 1][:2, :2], atol=1e-9)
    np.testing.assert_allclose(A[-1, 1][:2, 2], -A[0, 1][:2, 2], atol=1e-9)


def test_rotary_diffusion_relaxes_the_second_moment_at_psi_times_the_strain_rate():
    # Planar extension with lam = 0 turns nothing, so only the diffusion acts:
    # dA/dt = -psi |D'| (A - I/3), A_xx(t) = 1/3 + 2/3 exp(-psi |D'| t) from aligned grains.
    rate, psi, n, dt, steps = 1.0, 0.8, 20_000, 0.01, 100
    L = np.broadcast_to(np.diag([rate, -rate]), (n, 2, 2))
    strain = np.sqrt(2.0) * rate
    axes = np.tile([1.0, 0.0, 0.0], (n, 1))
    rng = np.random.default_rng(11)
    for _ in range(steps):
        axes = synthetic.jeffery_step(axes, L, 0.0, dt, psi, rng)
    expected = 1 / 3 + 2 / 3 * np.exp(-psi * strain * dt * steps)
    # Sampling error 1/sqrt(n) = 0.007, the Euler-Maruyama step's bias O(D_r dt) ~ 2e-3.
    assert np.mean(axes[:, 0] ** 2) == pytest.approx(expected, abs=0.02)


def _small_sequence(seed, **options):
    return synthetic.synthesize(
        _slow_hopper(), grain="rice", n_grains=1500, n_frames=4, shape=(64, 64),
        pixel_size_mm=0.8, fps_hz=10.0, depth_mm=10.0, seed=seed, cell_px=16, **options)


def test_a_seed_reproduces_a_sequence_and_another_seed_does_not():
    first, again, other = _small_sequence(3), _small_sequence(3), _small_sequence(4)
    # The same arithmetic in the same process: identical to the bit.
    np.testing.assert_array_equal(first.frames, again.frames)
    np.testing.assert_array_equal(first.truth.A, again.truth.A)
    assert np.abs(first.frames - other.frames).mean() > 1.0


def test_grains_keep_a_steady_uniform_density_through_the_outlet():
    scene = _slow_hopper()
    n_grains = 1500
    sequence = synthetic.synthesize(
        scene, grain="rice", n_grains=n_grains, n_frames=12, shape=(64, 64),
        pixel_size_mm=0.8, fps_hz=2.0, depth_mm=10.0, seed=2, cell_px=16)
    provenance = sequence.provenance
    assert provenance["re_entered_during_frames"] > 20
    x0, x1, _, y1 = provenance["domain_mm"]
    area_share = (64 * 0.8) ** 2 / ((x1 - x0) * (y1 - provenance["entry_y_mm"]))
    seen = np.array(provenance["grains_in_image"])
    expected = n_grains * area_share
    # Uniform placement: binomial scatter sqrt(N p (1 - p)) ~ 16 per frame; frames
    # correlated, so the mean is held to the same bound.
    sigma = np.sqrt(expected * (1 - area_share))
    assert np.all(np.abs(seen - expected) < 5 * sigma)
    cells = sequence.truth.grains_per_cell / 12
    assert cells.min() > 0.5 * cells.mean()


def test_save_and_load_round_trip(tmp_path):
    sequence = _small_sequence(1, orientation=np.eye(3) / 3.0)
    frames_path, truth_path = synthetic.save(sequence, tmp_path / "run" / "stack")
    assert frames_path.name == "stack.npy" and truth_path.name == "stack.truth.npz"
    np.testing.assert_array_equal(np.load(frames_path), sequence.frames)
    loaded = synthetic.load(tmp_path / "run" / "stack")
    np.testing.assert_array_equal(loaded.truth.A, sequence.truth.A)
    np.testing.assert_array_equal(loaded.open_beam, sequence.open_beam)
    assert loaded.provenance == sequence.provenance
    assert (loaded.grain, loaded.pixel_size_mm, loaded.fps_hz) == ("rice", 0.8, 10.0)


def test_static_patch_frames_are_seeded_counts():
    A = np.diag([0.8, 0.1, 0.1])
    frames, open_beam = synthetic.static_patch_frames(
        A, grain="lentil", n_grains=300, shape=(48, 48), pixel_size_mm=0.3, depth_mm=5.0,
        seed=9, n_frames=2)
    again, _ = synthetic.static_patch_frames(
        A, grain="lentil", n_grains=300, shape=(48, 48), pixel_size_mm=0.3, depth_mm=5.0,
        seed=9, n_frames=2)
    assert frames.shape == (2, 48, 48) and frames.dtype == np.float32
    np.testing.assert_array_equal(frames, again)
    assert np.all(open_beam == synthetic.DEFAULT_INCIDENT_COUNTS)
    assert frames.mean() < 0.95 * open_beam.mean()


def test_inputs_are_checked_with_one_clear_sentence():
    with pytest.raises(ConfigError, match="outside the velocity field's domain"):
        synthetic.synthesize(_slow_hopper(), grain="rice", n_grains=10, n_frames=1,
                             shape=(512, 512), pixel_size_mm=0.5, fps_hz=10.0,
                             depth_mm=10.0, seed=0)
    with pytest.raises(ConfigError, match="grain must be one of"):
        synthetic.grain_semi_axes("barley")


def test_the_compiled_substep_is_the_midpoint_rule_on_the_bilinear_field():
    from orientflow.imaging import _splat

    scene = _slow_hopper()
    grid, _, _ = synthetic._velocity_grid(scene, None, 1.0)
    rng = np.random.default_rng(8)
    n, dt = 200, 0.05
    x, y = rng.uniform(0, scene.x[-1], n), rng.uniform(0, scene.y[-1] - 5.0, n)
    axes = synthetic.sample_axes(np.eye(3) / 3, n, rng)
    start = grid(x, y)
    middle = grid(x + 0.5 * dt * start[:, 0], y + 0.5 * dt * start[:, 1])
    lam = synthetic.jeffery_lambda(scene.r_g)
    turned = synthetic.jeffery_step(axes, middle[:, 2:].reshape(n, 2, 2), lam, dt)
    bounds = np.array([scene.x[0], scene.x[-1], 0.0, scene.y[-1]])
    moved_x, moved_y, moved_axes, exited = x.copy(), y.copy(), axes.copy(), np.zeros(n, bool)
    _splat.advance_grains(moved_x, moved_y, moved_axes, np.ascontiguousarray(grid.values),
                          np.array([grid.x0, grid.y0, grid.dx, grid.dy]), bounds, dt, True,
                          lam, 0.0, np.empty((0, 3)), exited)
    # The same formulas in another order (numpy against the kernel): round-off only.
    np.testing.assert_allclose(moved_x, x + dt * middle[:, 0], rtol=0, atol=1e-10)
    np.testing.assert_allclose(moved_y, y + dt * middle[:, 1], rtol=0, atol=1e-10)
    np.testing.assert_allclose(moved_axes, turned, rtol=0, atol=1e-12)
    assert not exited.any()
