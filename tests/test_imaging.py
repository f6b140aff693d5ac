"""orientflow.imaging: stacks, the spectral structure tensor, its calibration, velocimetry,
the scene from radiographs and ``orientflow-measure``, end to end on synthetic radiographs."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from orientflow.imaging.orientation import (
    Calibration,
    FrameAverage,
    PatchGrid,
    neighbour_mean,
    spectral_q,
)
from orientflow.imaging.stack import ImagingError, attenuation, read_stack
from orientflow.projections import principal_angle, visual_form, wrap_axial


def _stripes(angle: float, wavelength_px: float = 9.0, shape=(128, 128)) -> np.ndarray:
    """A cosine whose wave vector points at ``angle`` (x right, y down): stripes along
    ``angle + pi/2``."""
    rows, cols = np.mgrid[0:shape[0], 0:shape[1]]
    phase = (cols * np.cos(angle) + rows * np.sin(angle)) / wavelength_px
    return np.cos(2 * np.pi * phase)[None]


@pytest.mark.parametrize("angle", [0.0, 0.3, -1.0, 1.4])
def test_spectral_axis_is_the_wave_vector_perpendicular_to_the_stripes(angle):
    grid = PatchGrid.covering((128, 128), 64, 32)
    Q11, Q12 = spectral_q(_stripes(angle), grid)
    Q = np.stack([np.stack([Q11, Q12], -1), np.stack([Q12, -Q11], -1)], -2)
    # The Hann window spreads a pure tone over a few bins: |Q| 0.98-0.99, not exactly 1.
    assert np.all(np.sqrt(2) * np.hypot(Q11, Q12) > 0.97)
    error = wrap_axial(principal_angle(visual_form(Q)) - angle)
    assert np.abs(error).max() < 0.01


def test_white_noise_reads_isotropic_once_components_are_averaged_and_debiased():
    rng = np.random.default_rng(1)
    noise = rng.normal(size=(40, 128, 128)).astype(np.float32)
    Q11, Q12 = spectral_q(noise, PatchGrid.covering((128, 128), 64, 32))
    average = FrameAverage.of(Q11, Q12)
    single = np.sqrt(2) * np.hypot(Q11, Q12)
    # One frame's magnitude is biased up by the noise; the mean of 40 frames' components much
    # less, and the debiased magnitude is near 0 (scatter/sqrt(40) ~ 0.005).
    assert single.mean() > 3 * average.magnitude.mean()
    assert average.debiased_magnitude().mean() < 0.01


def test_noise_of_the_mean_covers_identical_and_independent_frames():
    rng = np.random.default_rng(2)
    one_view = rng.normal(scale=0.1, size=(1, 200))
    frozen = FrameAverage.of(np.repeat(one_view, 10, axis=0), np.zeros((10, 200)))
    moving = FrameAverage.of(rng.normal(scale=0.1, size=(10, 200)), np.zeros((10, 200)))
    frame_noise = 2 * 0.1**2  # 2 (var Q11 + var Q12) of one frame
    # Identical frames: the scatter is 0 and the mean keeps a whole frame's noise.
    np.testing.assert_allclose(frozen.mean_square_error(frame_noise), frame_noise)
    # Independent frames: frame_noise / n at best; the scatter of 10 frames is itself noisy
    # (+-47 % per node) and the clip at frame_noise / n lifts the median (measured 1.5x).
    median = np.median(moving.mean_square_error(frame_noise))
    assert frame_noise / 10 <= median < 2 * frame_noise / 10
    assert np.all(frozen.mean_square_error() < 1e-30)  # the scatter alone: 0 (round-off)


def test_patch_grid_centres_and_errors():
    grid = PatchGrid.covering((100, 120), 32, 16, roi=(4, 100, 8, 120))
    rows, cols = grid.centres_px()
    assert (grid.n_rows, grid.n_cols) == (5, 6)
    assert rows[0] == 4 + 15.5 and cols[0] == 8 + 15.5
    image = np.arange(100 * 120, dtype=float).reshape(100, 120)
    patches = grid.patches(image)
    assert patches.shape == (5, 6, 32, 32) and patches[1, 2, 0, 0] == image[20, 40]
    with pytest.raises(ImagingError, match="fewer than 3 x 3"):
        PatchGrid.covering((64, 64), 64, 16)
    with pytest.raises(ImagingError, match="not inside"):
        PatchGrid.covering((64, 64), 16, 8, roi=(0, 80, 0, 64))
    with pytest.raises(ImagingError, match="start .* less than its stop"):  # R0, R1 swapped
        PatchGrid.covering((64, 64), 16, 8, roi=(60, 0, 0, 64))


def test_neighbour_mean_averages_components_over_valid_nodes_only():
    rng = np.random.default_rng(0)
    Q11 = 0.2 + 0.05 * rng.standard_normal((12, 12))
    Q12 = np.full((12, 12), -0.1)
    valid = np.ones((12, 12), dtype=bool)
    valid[:, :2] = False
    Q11[:, :2] = 9.0  # invalid nodes: neither used nor changed
    S11, S12 = neighbour_mean(Q11, Q12, valid, 3)
    np.testing.assert_array_equal(S11[:, :2], 9.0)
    np.testing.assert_allclose(S12[valid], -0.1)
    assert S11[4, 4] == pytest.approx(Q11[3:6, 3:6].mean())
    assert S11[0, 2] == pytest.approx(Q11[0:2, 2:4].mean())  # the corner of the valid nodes
    assert S11[valid].std() < 0.6 * Q11[valid].std()
    assert neighbour_mean(Q11, Q12, valid, 1)[0] is Q11
    with pytest.raises(ImagingError, match="odd"):
        neighbour_mean(Q11, Q12, valid, 2)


def test_calibration_maps_monotonically_and_round_trips_as_json():
    calibration = Calibration((0.0, 0.2, 0.45), (0.0, 0.5, 1.0), {"grain": "rice"}, {"rms": 0.05})
    np.testing.assert_allclose(calibration.order_of(np.array([0.1, 0.325, 0.9])),
                               [0.25, 0.75, 1.0])
    again = Calibration.from_json(calibration.to_json())
    assert again == calibration
    average = FrameAverage(np.array([0.1]), np.array([0.0]), np.zeros(1), np.zeros(1), 4)
    Q11, Q12 = calibration.apply(average)
    assert Q11[0] == pytest.approx(calibration.order_of(np.sqrt(2) * 0.1) / np.sqrt(2))
    with pytest.raises(ImagingError, match="increasing"):
        Calibration((0.2, 0.1), (0.0, 1.0))
    with pytest.raises(ImagingError, match="not a calibration"):
        Calibration.from_json("{}")
    scaled = Calibration((0.0, 0.2, 0.45), (0.0, 0.5, 1.0), scale=0.8)
    np.testing.assert_allclose(scaled.order_of(np.array([0.1, 0.9])), [0.2, 0.8])
    assert Calibration.from_json(scaled.to_json()).scale == 0.8
    with pytest.raises(ImagingError, match="scale"):
        Calibration((0.0, 1.0), (0.0, 1.0), scale=0.0)


def test_flow_scale_is_fitted_on_its_own_training_flow():
    from orientflow.imaging.calibration import calibrate, flow_scale

    # A small static table and a 5-frame training flow (about 1 s of CPU together); the
    # full-size numbers are in docs/imaging.md.
    table = calibrate(grain="rice", pixel_size_mm=0.5, depth_mm=10.0, n_grains=700,
                      patches=3, n_frames=2, accuracy_frames=2, orders=(0.0, 0.5, 1.0))
    scaled = flow_scale(table, fps_hz=50.0, shape=(192, 192), n_frames=5)
    flow = scaled.accuracy["flow"]
    # Flowing rice reads a little more ordered than the static renders at the same second
    # moment (benchmarks: scales 0.86-0.89); a wrong truth grid or density would be far off.
    assert 0.6 < scaled.scale < 1.2 and flow["nodes"] >= 49
    assert flow["mean_abs"] < 0.2
    assert scaled.conditions["flow_training"]["n_grains"] > 0
    assert scaled.spectral == table.spectral


def test_stack_formats_read_alike(tmp_path):
    tifffile = pytest.importorskip("tifffile")
    frames = np.random.default_rng(0).integers(0, 4000, size=(3, 12, 10)).astype(np.uint16)
    np.save(tmp_path / "s.npy", frames)
    tifffile.imwrite(tmp_path / "s.tif", frames, photometric="minisblack")
    frames.astype("<u2").tofile(tmp_path / "s.seq")
    log = {"detector": {"image_size": {"height": 12, "width": 10}, "frames": [[0], [1], [2]],
                        "rotate": 0}}
    (tmp_path / "s.log").write_text(json.dumps(log))
    for name in ("s.npy", "s.tif", "s.seq", "s.log"):
        read = read_stack(tmp_path / name)
        assert read.dtype == np.float32 and read.shape == (3, 12, 10)
        np.testing.assert_array_equal(read, frames)
    log["detector"]["rotate"] = 1
    (tmp_path / "s.log").write_text(json.dumps(log))
    np.testing.assert_array_equal(read_stack(tmp_path / "s.seq"),
                                  np.rot90(frames, k=1, axes=(2, 1)))


def _norpix_seq(path, frames, *, version, header_size, image_format=100, allocated=None,
                padding=16):
    """A Norpix StreamPix .seq written from the format's published header layout: the
    header, then per frame the pixels, an 8-byte time stamp and padding."""
    n_frames, rows, cols = frames.shape
    image_bytes = frames[0].nbytes
    true_size = image_bytes + 8 + padding
    header = bytearray(header_size)
    header[0:4] = (0xFEED).to_bytes(4, "little")
    header[4:28] = "Norpix seq".encode("utf-16-le").ljust(24, b"\0")
    header[28:36] = np.array([version, header_size], "<i4").tobytes()
    header[548:584] = np.array([cols, rows, 8 * frames.itemsize, 8 * frames.itemsize,
                                image_bytes, image_format,
                                n_frames if allocated is None else allocated, 0, true_size],
                               "<u4").tobytes()
    header[584:592] = np.array([100.0], "<f8").tobytes()
    with open(path, "wb") as handle:
        handle.write(bytes(header))
        for index, frame in enumerate(frames):
            handle.write(frame.astype(frame.dtype.newbyteorder("<")).tobytes())
            handle.write(np.array([1_700_000_000 + index, 0], "<u4").tobytes())
            handle.write(bytes(padding))


def test_norpix_seq_reads_back_exactly(tmp_path):
    rng = np.random.default_rng(1)
    frames16 = rng.integers(0, 65536, size=(3, 12, 10)).astype(np.uint16)
    _norpix_seq(tmp_path / "v5.seq", frames16, version=5, header_size=8192)
    read = read_stack(tmp_path / "v5.seq")  # no .log needed
    assert read.dtype == np.float32 and read.shape == (3, 12, 10)
    np.testing.assert_array_equal(read, frames16)
    # 8-bit, the old 1024-byte header, and a recording stopped before its allocated frames.
    frames8 = rng.integers(0, 256, size=(2, 7, 9)).astype(np.uint8)
    _norpix_seq(tmp_path / "v3.seq", frames8, version=3, header_size=1024, allocated=50)
    np.testing.assert_array_equal(read_stack(tmp_path / "v3.seq"), frames8)
    _norpix_seq(tmp_path / "rgb.seq", frames8, version=3, header_size=1024, image_format=200)
    with pytest.raises(ImagingError, match="only monochrome"):
        read_stack(tmp_path / "rgb.seq")


def test_stack_errors_are_one_sentence(tmp_path):
    with pytest.raises(ImagingError, match="no such file"):
        read_stack(tmp_path / "missing.npy")
    (tmp_path / "x.png").write_bytes(b"")
    with pytest.raises(ImagingError, match="unknown stack format"):
        read_stack(tmp_path / "x.png")
    np.zeros(10, "<u2").tofile(tmp_path / "a.seq")
    with pytest.raises(ImagingError, match="needs its .log"):
        read_stack(tmp_path / "a.seq")
    (tmp_path / "a.log").write_text("Mon Jan 1\nMODE 0\n")
    with pytest.raises(ImagingError, match="old plain-text logs"):
        read_stack(tmp_path / "a.seq")
    (tmp_path / "a.log").write_text(json.dumps(
        {"detector": {"image_size": {"height": 4, "width": 4}, "frames": [0]}}))
    with pytest.raises(ImagingError, match="holds 10 pixels"):
        read_stack(tmp_path / "a.seq")
    np.save(tmp_path / "v.npy", np.zeros(5))
    with pytest.raises(ImagingError, match=r"\(frames, rows, cols\)"):
        read_stack(tmp_path / "v.npy")


def test_attenuation_is_minus_log_of_the_transmission():
    flat = np.full((4, 4), 1000.0)
    frames = np.stack([flat * np.exp(-0.5), flat * np.exp(-1.0), np.zeros((4, 4))])
    absorbed = attenuation(frames, flat)
    np.testing.assert_allclose(absorbed[:2, 0, 0], [0.5, 1.0], rtol=1e-6)
    assert np.isfinite(absorbed).all() and absorbed[2, 0, 0] == pytest.approx(np.log(2000.0))


def test_piv_recovers_a_known_shift_with_rows_down():
    pytest.importorskip("openpiv")
    from scipy.ndimage import gaussian_filter

    from orientflow.imaging.velocity import PIVSettings, pair_displacement

    texture = gaussian_filter(np.random.default_rng(0).random((300, 300)), 1.5)
    frame_a = texture[20:276, 20:276]
    frame_b = texture[17:273, 19:275]  # content moves 3 px down and 1 px right
    field, thresholds = pair_displacement(frame_a, frame_b, PIVSettings())
    inner = (slice(2, -2), slice(2, -2))
    # windef 64/32/16 on a clean shift: about 0.02 px rms (measured).
    assert np.sqrt(np.mean((field.v[inner] - 3.0) ** 2)) < 0.1
    assert np.sqrt(np.mean((field.u[inner] - 1.0) ** 2)) < 0.1
    assert field.valid[inner].mean() > 0.95
    assert thresholds["median_residual_max"] >= 2.0


def test_missing_openpiv_is_one_sentence(monkeypatch):
    import builtins

    from orientflow.imaging import velocity

    real_import = builtins.__import__

    def no_openpiv(name, *args, **kwargs):
        if name.startswith("openpiv"):
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_openpiv)
    with pytest.raises(ImagingError, match=r"orientflow\[imaging\]"):
        velocity._openpiv()


# -- end to end on synthetic radiographs (CI size) -------------------------------------------
CI = {"grain": "rice", "n_grains": 3000, "n_frames": 10, "shape": (256, 256),
      "pixel_size_mm": 0.5, "fps_hz": 50.0, "depth_mm": 10.0, "seed": 3, "cell_px": 16}


@pytest.fixture(scope="module")
def ci_sequence():
    pytest.importorskip("openpiv")
    from orientflow.imaging import synthetic
    from orientflow.scenes.hopper import kinematic_hopper

    hopper = kinematic_hopper(width=130.0, outlet_width=10.0, nx=78, ny=100)
    return synthetic.synthesize(hopper, **CI)


@pytest.fixture(scope="module")
def ci_measurement(ci_sequence):
    from orientflow.imaging.calibration import calibrate_for
    from orientflow.imaging.measure import MeasureSettings, measure
    from orientflow.imaging.velocity import PIVSettings

    sequence = ci_sequence
    calibration = calibrate_for(sequence.frames, grain="rice", pixel_size_mm=0.5,
                                depth_mm=10.0, flat=sequence.open_beam)
    # Four pairs per frame gap (the gap-1 pilot serves as gap 1): the CPU budget of CI.
    settings = MeasureSettings(piv=PIVSettings(pairs_per_gap=4, pilot_pairs=4))
    return measure(sequence.frames, pixel_size_mm=0.5, fps_hz=50.0, grain="rice",
                   flat=sequence.open_beam, calibration=calibration, name="ci",
                   settings=settings)


def test_end_to_end_errors_on_a_ci_sized_sequence(ci_sequence, ci_measurement):
    from orientflow.imaging.accuracy import accuracy

    errors = accuracy(ci_measurement, ci_sequence.truth)
    # Measured on this sequence (10 frames, before the default 3 x 3 averaging of Q over
    # nodes; not re-measured with it, but it passes): velocity 0.032 of the max speed, angle
    # 0.093 rad, calibrated |Q| mean absolute error 0.111 (bias +0.015; few frames of slow
    # rows barely differ, so their noise does not average out).  The bounds leave room for
    # other BLAS/FFT round-off and seeds' luck, not for a broken method (a 90-degree
    # convention slip gives an angle error near pi/2, no calibration a |Q| error near 0.2).
    assert errors["velocity_rms_over_max_speed"] < 0.06
    assert errors["angle_mean_abs_rad"] < 0.15
    assert errors["order_mean_abs_error"] < 0.18
    assert errors["angle_nodes"] > 100 and errors["velocity_nodes"] > 50


def test_scene_records_its_provenance_and_proposes_inlet_and_window(ci_measurement):
    scene = ci_measurement.scene
    assert scene.measurement_convention == "spectral"
    provenance = scene.provenance
    assert provenance["orientation"]["calibration"]["calibrated"] is True
    assert provenance["orientation"]["patch_px"] == 64
    noise = np.array(provenance["orientation"]["standard_error_of_Q"])
    assert noise.shape == scene.shape and np.all(noise > 0)
    assert provenance["velocity"]["frame_gaps"][0] == 1
    assert len(provenance["velocity"]["frame_gaps"]) > 1  # slow top, fast bottom
    assert provenance["velocity"]["noise_mm_s"] > 0
    assert "openpiv" in provenance["tools"]
    r0, r1, c0, c1 = scene.window
    assert r0 == 1 and r1 <= scene.shape[0] - 2 and c1 - c0 >= 3
    assert scene.dx == pytest.approx(16 * 0.5)


@pytest.mark.slow
def test_command_writes_a_scene_the_app_solves(ci_sequence, tmp_path, capsys):
    from orientflow import artifacts
    from orientflow.app import compose_config, run
    from orientflow.imaging.measure import main

    np.save(tmp_path / "stack.npy", ci_sequence.frames[:4])
    np.save(tmp_path / "flat.npy", ci_sequence.open_beam)
    walls = np.zeros(ci_sequence.open_beam.shape, dtype=np.uint8)
    walls[:, :40] = 1  # covers the first column of nodes (centres at 31.5 px)
    np.save(tmp_path / "walls.npy", walls)
    status = main([str(tmp_path / "stack.npy"), "--pixel-size", "0.5", "--fps", "50",
                   "--grain", "rice", "-o", str(tmp_path / "scene.h5"), "--flat",
                   str(tmp_path / "flat.npy"), "--wall-mask", str(tmp_path / "walls.npy"),
                   "--pairs", "2", "--max-gap", "2", "--step", "32"])
    assert status == 0, capsys.readouterr().err
    with h5py.File(tmp_path / "scene.h5") as f:
        assert f.attrs["measurement_convention"] == "spectral"
        valid = np.asarray(f["measurement_valid"], dtype=bool)
        assert not valid[:, 0].any()  # the wall column
        assert np.all(np.asarray(f["v"])[:, 0] == 0)
    cfg, choices = compose_config(["scene=file", f"scene.names=[{tmp_path / 'scene.h5'}]",
                                   "output=minimal"])
    summary = artifacts.read_summary(run(cfg, tmp_path / "run", choices))
    assert np.isfinite(summary["scenes"][0]["scores"]["e_a"])


def test_command_errors_are_one_line(tmp_path, capsys):
    from orientflow.imaging.measure import main

    np.save(tmp_path / "stack.npy", np.ones((2, 40, 40), np.float32))
    status = main([str(tmp_path / "stack.npy"), "--pixel-size", "0.5", "--fps", "50",
                   "--grain", "rice", "-o", str(tmp_path / "o.h5")])
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1 and "fewer than 3 x 3" in err
    status = main([str(tmp_path / "stack.npy"), "--pixel-size", "0.5", "--fps", "50",
                   "--grain", "rice", "-o", str(tmp_path / "o.h5"), "--calibration", "auto"])
    assert status == 2 and "--depth" in capsys.readouterr().err
    # Refused before any measuring: a name no scene may have, a wall mask with a NaN pixel.
    with pytest.raises(SystemExit) as exit_info:
        main([str(tmp_path / "stack.npy"), "--pixel-size", "0.5", "--fps", "50", "--grain",
              "rice", "-o", str(tmp_path / "o.h5"), "--name", "x" * 100_000])
    assert exit_info.value.code == 2 and "--name" in capsys.readouterr().err
    walls = np.zeros((40, 40))
    walls[3, 4] = np.nan
    np.save(tmp_path / "walls.npy", walls)
    status = main([str(tmp_path / "stack.npy"), "--pixel-size", "0.5", "--fps", "50",
                   "--grain", "rice", "-o", str(tmp_path / "o.h5"), "--patch", "8", "--step",
                   "4", "--windows", "8", "--wall-mask", str(tmp_path / "walls.npy")])
    assert status == 2 and "wall mask holds 1 NaN" in capsys.readouterr().err
