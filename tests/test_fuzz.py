"""Fuzz suite (issue 15): a corruption generator over the scene, import and result formats
and ``orientflow-scenes check`` (benchmarks/fuzz_inputs.py), and hypothesis over the app's
``solve``/``fit``/``output`` overrides.  Every input must end in a clear refusal or be
accepted and sane: no traceback, no hang, nothing accepted that is wrong."""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import os
import sys
from pathlib import Path

import numpy as np
import pytest
from hydra.errors import HydraException
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import orientflow as of
from orientflow import app
from orientflow.errors import ConfigError, OrientflowError
from orientflow.experiment import build, config

ROOT = Path(__file__).resolve().parents[1]


def _fuzz_module():
    spec = importlib.util.spec_from_file_location("fuzz_inputs",
                                                  ROOT / "benchmarks" / "fuzz_inputs.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["fuzz_inputs"] = module
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_corrupt_and_hostile_files_are_refused_clearly_or_accepted_sane(tmp_path):
    fuzz = _fuzz_module()
    outcomes = fuzz.campaign(seed=0, byte_count=12, directory=tmp_path)
    bad = [f"{o.outcome}: {o.source} {o.case.label}: {o.detail}" for o in outcomes
           if o.outcome in fuzz.BAD]
    assert len(outcomes) >= 150
    assert bad == []
    # Every structural mutation was refused, each in one line naming the file.
    structural = [o for o in outcomes if o.case.must_refuse]
    assert len(structural) >= 100 and all(o.outcome == "refused" for o in structural)
    refusals = {o.case.label: o.detail for o in outcomes if not o.cli}
    assert "external link" in refusals["u external link"]
    assert "external file" in refusals["v external storage"]
    assert "virtual dataset" in refusals["u virtual dataset"]
    assert "eigenvalues in [0, 1]" in refusals["A_inlet not positive semi-definite"]
    assert "format_version' must be a positive integer" in refusals["format_version 'one'"]
    # The benchmark's table (tests/test_benchmarks_smoke.py leaves fuzz_inputs.py to this
    # test, whose campaign is its --quick run with more byte cases).
    assert f"| **all** | {len(outcomes)} | " in fuzz.table(outcomes)


# -- hypothesis over the app's typed sections ----------------------------------------------
VALUES = st.one_of(
    st.integers(-5, 5), st.floats(allow_nan=True, allow_infinity=True, width=32),
    st.sampled_from(["abc", "raise", "mask", "auto", "planar", "err", "e_a", "mean", "sum",
                     "none", "penalty", "hard", "maps", "fields", "scalars", "null", "true",
                     "[lam_a]", "[]", "[angles]", "[nope]", "{lam_a:[0,1]}", "{lam_a:[1,0]}",
                     "{x:3}", "'-1'"]))
KEYS = st.one_of(
    st.sampled_from([f"{section}.{key}" for section in config.SECTIONS
                     for key in config.valid_keys(section)]),
    st.sampled_from(["solve.substep", "fit.num_worker", "output.plot", "solve.vmin"]))
PREFIX = st.sampled_from(["", "+", "++"])


def _value_text(value) -> str:
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") \
            if math.isinf(value) else repr(value)
    return str(value)


def _sane(cfg) -> None:
    """An accepted config builds its solve options and solves a small scene cleanly."""
    checked = config.validate(cfg)
    solve = checked.solve
    assert solve.substeps >= 1 and 0.0 <= solve.v_min < 1.0
    assert checked.fit.num_workers >= 1 and checked.output.dpi >= 10
    options = build.solve_options(cfg, build.build_scheme(cfg.scheme))
    scene = of.kinematic_hopper(nx=9, ny=12, spacing=3.0, outlet_width=6.0)
    try:
        solution = of.solve(scene, of.Nadler(), **options)
    except OrientflowError:
        return
    assert np.all(np.isfinite(solution.A))


ATTEMPTS = {"tried": 0, "refused": 0, "accepted": 0}


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(PREFIX, KEYS, VALUES), min_size=1, max_size=3))
@pytest.mark.slow
def test_hostile_overrides_fail_at_composition_or_run_sanely(overrides):
    texts = [f"{prefix}{key}={_value_text(value)}" for prefix, key, value in overrides]
    ATTEMPTS["tried"] += 1
    try:
        cfg, _ = app.compose_config(["scheme=implicit_linear", *texts])
    except ConfigError as error:
        ATTEMPTS["refused"] += 1
        assert "\n" not in str(error)
        return
    except HydraException as error:  # Hydra's own refusal (a type error, a bad override)
        ATTEMPTS["refused"] += 1
        assert str(error)
        return
    ATTEMPTS["accepted"] += 1
    _sane(cfg)


@pytest.mark.slow  # reads what the slow test above counted
def test_the_override_fuzzing_tried_both_refusals_and_acceptances():
    if ATTEMPTS["tried"] == 0:
        pytest.skip("runs after test_hostile_overrides_fail_at_composition_or_run_sanely")
    print(f"override fuzzing: {ATTEMPTS}")
    assert ATTEMPTS["tried"] >= 50 and ATTEMPTS["refused"] > 0 and ATTEMPTS["accepted"] > 0


def test_unknown_keys_are_refused_with_the_valid_keys_listed():
    for override in ("solve.substep=2", "+solve.substep=2", "++fit.num_worker=2",
                     "+output.plot=[angles]"):
        with pytest.raises(ConfigError, match=r"is not an option; \w+ takes "):
            app.compose_config([override])
    with pytest.raises(ConfigError, match="solve.v_min must be >= 0, got -1.0"):
        app.compose_config(["solve.v_min=-1"])
    with pytest.raises(ConfigError, match="fit.bounds.lam_a must have lower < upper"):
        app.compose_config(["fit.bounds={lam_a:[1,0]}"])
    cfg, _ = app.compose_config(["fit.bounds={lam_a:[0,1]}", "solve.max_courant=2"])
    assert cfg.fit.bounds == {"lam_a": [0, 1]} and cfg.solve.max_courant == 2.0


# -- issue 24: classes of hostile input the campaign above did not hold --------------------
def _soft_link_to_external(f, path):
    import h5py

    with h5py.File(path.with_name("other.h5"), "w") as other:
        other["u"] = f["u"][()]
    del f["u"]
    f["ext_u"] = h5py.ExternalLink("other.h5", "/u")
    f["u"] = h5py.SoftLink("/ext_u")


def _external_validation(f, path):
    import h5py

    with h5py.File(path.with_name("other.h5"), "w") as other:
        other.create_group("val")["u_clean"] = f["u"][()]
    f["validation"] = h5py.ExternalLink("other.h5", "/val")


def _external_inside_validation(f, path):
    import h5py

    with h5py.File(path.with_name("other.h5"), "w") as other:
        other["u"] = f["u"][()]
    f.create_group("validation")["u_clean"] = h5py.ExternalLink("other.h5", "/u")


def _soft_link_loop(f, path):
    import h5py

    del f["u"]
    f["u"] = h5py.SoftLink("/w")
    f["w"] = h5py.SoftLink("/u")


def _huge_validation(f, path):
    # 40000 x 30000 doubles declared, nothing stored: a few kB on disk, 9.6 GB if read.
    f.create_group("validation").create_dataset("big", shape=(40000, 30000), dtype="f8",
                                                chunks=(1000, 1000), compression="gzip")


def _float32(f, path):
    for key in ("x", "y", "u", "v", "A_inlet", "measurement"):
        data = f[key][()].astype(np.float32)
        if key == "x":
            data = data + np.float32(1000.0)  # coordinates far from 0: float32 steps vary
        del f[key]
        f[key] = data


def _npy_header_only(name, shape, dtype):
    """An .npz writer whose member ``name`` declares ``shape`` but holds no data."""
    import zipfile

    def write(path):
        fuzz = sys.modules["fuzz_inputs"]
        variables = fuzz._import_variables()
        with zipfile.ZipFile(path, "w") as archive:
            for key, value in variables.items():
                if key != name:
                    with archive.open(f"{key}.npy", "w") as member:
                        np.lib.format.write_array(member, np.asarray(value))
            with archive.open(f"{name}.npy", "w") as member:
                np.lib.format.write_array_header_1_0(member, {
                    "descr": np.lib.format.dtype_to_descr(np.dtype(dtype)),
                    "fortran_order": False, "shape": shape})
    return write


def issue24_cases():
    """The hostile classes of issue 24 that reach the scene readers, one input each (and
    one per format where the class applies to several)."""
    fuzz = _fuzz_module()
    Case, h5, with_ = fuzz.Case, fuzz._h5_case, fuzz._with

    def scaled(key, factor):
        return fuzz._transform(key, lambda a: a * factor)

    def traceless_huge(a):
        a = a.copy()
        a[0, 0, 0, 0], a[0, 0, 1, 1] = 1e300, -1e300
        return a

    cases = [
        h5("soft link to an external link", _soft_link_to_external),
        h5("external /validation group", _external_validation),
        h5("external link inside /validation", _external_inside_validation),
        h5("soft link loop", _soft_link_loop),
        h5("/validation of 40000 x 30000", _huge_validation),
        h5("v stored as booleans", fuzz._transform("v", lambda a: a > 0)),
        h5("|Q|_F = 7", scaled("measurement", 7.0 / 0.3)),
        h5("Q in degrees", scaled("measurement", 180.0 / np.pi)),
        h5("Q11 = 1e300", fuzz._transform("measurement", traceless_huge)),
        h5("spacing 1e-320", fuzz._transform("x", lambda a: np.arange(a.size) * 1e-320)),
        h5("v = 1e-310", fuzz._transform("v", lambda a: a * 1e-310)),
    ]
    float32 = h5("float32 scene", _float32)
    cases.append(dataclasses.replace(float32, must_refuse=False))
    for fmt, writer in (("npz", fuzz._npz_writer), ("mat", fuzz._mat_writer)):
        suffix = f".{fmt}"
        cases += [
            Case(fmt, "v as booleans", writer(with_(v=lambda d: d["v"] > 0)), True, suffix),
            Case(fmt, "|Q|_F = 7", writer(with_(Q11=lambda d: 5 + d["Q11"])), True, suffix),
            Case(fmt, "grid of 6 M nodes", writer(with_(
                x=np.arange(3000.0), y=np.arange(2000.0),
                u=np.zeros((2000, 3000), np.int8), v=np.ones((2000, 3000), np.int8),
                Q11=np.zeros((2000, 3000), np.int8), Q12=np.zeros((2000, 3000), np.int8))),
                 True, suffix),
            Case(fmt, "name with terminal escapes", writer(with_(
                name=np.array("\x1b[31mred\x1b[0m\nline"))), False, suffix),
            Case(fmt, "float32 arrays", writer(lambda d: {
                k: np.asarray(v, np.float32) + (np.float32(1000) if k == "x" else 0)
                for k, v in d.items()}), False, suffix),
        ]
    cases.append(Case("npz", "int8 u of 40000 x 30000 (header)",
                      _npy_header_only("u", (40000, 30000), np.int8), True, ".npz"))
    return cases


ISSUE24_COUNTS: dict[str, int] = {}


@pytest.mark.slow
def test_issue24_classes_are_refused_clearly_or_accepted_sane(tmp_path):
    fuzz = _fuzz_module()
    cases = issue24_cases()
    outcomes = [fuzz.run_case(case, tmp_path) for case in cases]
    outcomes += [fuzz.run_case(case, tmp_path, cli=True) for case in cases[::2]]
    bad = [f"{o.outcome}: {o.source} {o.case.label}: {o.detail}" for o in outcomes
           if o.outcome in fuzz.BAD]
    assert bad == []
    ISSUE24_COUNTS.update({outcome: sum(o.outcome == outcome for o in outcomes)
                           for outcome in fuzz.OUTCOMES})
    print(f"issue 24 classes: {len(outcomes)} inputs, {ISSUE24_COUNTS}")
    refusals = {o.case.label: o.detail for o in outcomes if not o.cli and o.case.format
                in ("scene.h5", "npz")}
    assert "through an external link" in refusals["soft link to an external link"]
    assert "at most 1" in refusals["|Q|_F = 7"] and "degrees" in refusals["|Q|_F = 7"]
    assert "booleans" in refusals["v stored as booleans"]
    assert "more than the 4000000" in refusals["grid of 6 M nodes"]
    assert "more than the 36000000" in refusals["int8 u of 40000 x 30000 (header)"]
    accepted = [o for o in outcomes if not o.case.must_refuse]
    assert accepted and all(o.outcome == "accepted_sane" for o in accepted)


def test_convert_refuses_its_source_and_foreign_suffixes(tmp_path, capsys):
    from orientflow.scenes import listing, save_scene

    fuzz = _fuzz_module()
    source = save_scene(fuzz.base_scene(), tmp_path / "keep.h5")
    before = source.read_bytes()
    (tmp_path / "link.h5").symlink_to(source)
    os.link(source, tmp_path / "hard.h5")
    npz = tmp_path / "keep.npz"
    fuzz._npz_writer()(npz)
    npz_bytes = npz.read_bytes()
    options = ["--r-g", "0.6", "--convention", "long_axis"]
    for arguments in (["keep.h5", "keep.h5"], ["keep.h5", "link.h5"], ["keep.h5", "hard.h5"],
                      ["keep.npz", "keep.npz", *options], ["keep.npz", "out.npz", *options],
                      ["keep.npz", "out.mat", *options], ["keep.npz", "out.h5/", *options]):
        paths = [f"{tmp_path}/{a}" if a.startswith(("keep", "link", "hard", "out")) else a
                 for a in arguments]
        assert listing.main(["convert", *paths]) == 2
        (line,) = capsys.readouterr().err.strip().splitlines()
        assert "overwrite its source" in line or "must end in .h5 or .hdf5" in line or \
            "names a directory" in line
    assert source.read_bytes() == before and npz.read_bytes() == npz_bytes
    assert not any((tmp_path / name).exists() for name in ("out.npz", "out.mat", "out.h5"))
    assert listing.main(["convert", str(npz), str(tmp_path / "out.h5"), *options]) == 0
    assert of.load_scene(tmp_path / "out.h5").name == "keep"


# -- classes found by the adversarial pass of issue 24 (benchmarks/adversarial.py) ----------
def _adversarial_module():
    spec = importlib.util.spec_from_file_location("adversarial",
                                                  ROOT / "benchmarks" / "adversarial.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["adversarial"] = module
    spec.loader.exec_module(module)
    return module


def test_an_enumeration_is_refused_where_numbers_are_meant(tmp_path):
    import h5py

    from orientflow.errors import SceneError

    adversarial = _adversarial_module()
    labels = h5py.enum_dtype({"LOW": 0, "HIGH": 1}, basetype="i1")
    path = adversarial.write_h5(tmp_path / "s.h5", adversarial.replace(
        "u", np.zeros((adversarial.NY, adversarial.NX), "i1"), dtype=labels))
    with pytest.raises(SceneError, match=r"'/u' is an enumeration of the labels "
                                         r"(HIGH, LOW|LOW, HIGH), not numbers"):
        of.load_scene(path)


def test_an_unused_lift_option_out_of_range_is_still_refused():
    from orientflow.errors import SceneError

    adversarial = _adversarial_module()
    for option in ("lift_fraction", "out_of_plane"):  # unused: A_inlet is given
        with pytest.raises(SceneError, match=rf"{option} must be a number in \[0, 1\], got 2"):
            _scene_with(adversarial, option, 2)


def _scene_with(adversarial, option, value):
    from orientflow.scenes.importers import from_arrays

    a = adversarial.base_arrays()
    return from_arrays(a["x"], a["y"], a["u"], a["v"], a["Q11"], a["Q12"], r_g=0.6,
                       convention="long_axis", A_inlet=a["A_inlet"], **{option: value})


def test_a_speed_out_of_range_names_the_component_that_holds_it():
    from orientflow.errors import SceneError

    adversarial = _adversarial_module()
    a = adversarial.base_arrays()
    u = a["u"].copy()
    u[5, 4] = 1e200
    with pytest.raises(SceneError, match=r"'u'|u has a largest speed"):
        of.Scene(x=a["x"], y=a["y"], u=u, v=a["v"], A_inlet=a["A_inlet"], r_g=0.6)


@pytest.mark.parametrize("overrides", [
    "scheme=implicit scheme.tol=-1", "scheme=implicit scheme.max_iterations=0",
    "scheme=implicit_fsolve scheme.tol=0", "checks.seed=-1",
    "law=linear_zeta fit.free=[lam_a,lam_a]"])
def test_settings_that_would_fail_every_step_or_a_later_check_are_refused(overrides, tmp_path):
    from orientflow.app import RunFailed, compose_config, run

    with pytest.raises((ConfigError, RunFailed), match=r"tol must be|max_iterations must be|"
                                                       r"checks.seed must be|"
                                                       r"fit.free names lam_a more than once"):
        cfg, choices = compose_config(["scene=synthetic_hopper", "scene.generator.nx=8",
                                       "scene.generator.ny=10", *overrides.split()])
        run(cfg, tmp_path / "run", choices)


def test_a_result_that_is_not_a_regular_file_is_unreadable_at_once(tmp_path):
    import time

    from orientflow import compare

    run = tmp_path / "run"
    run.mkdir()
    os.mkfifo(run / "result.h5")  # opening a FIFO for reading waits for a writer for ever
    started = time.monotonic()
    (row,) = compare.rows_of_run(run)
    assert row["status"] == "unreadable" and "not a regular file" in row["error"]
    assert time.monotonic() - started < 5.0


def test_a_result_that_is_a_symbolic_link_is_not_followed(tmp_path):
    from orientflow import compare

    for name in ("r1", "r2"):
        (tmp_path / name / ".hydra").mkdir(parents=True)
    (tmp_path / "r2" / "result.h5").write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 64)
    (tmp_path / "r2" / ".hydra" / "overrides.yaml").write_text("- law=linear_zeta\n")
    (tmp_path / "r1" / "result.h5").symlink_to("../r2/result.h5")  # another run's data
    (tmp_path / "r1" / ".hydra" / "overrides.yaml").symlink_to("../../r2/.hydra/overrides.yaml")
    (row,) = compare.rows_of_run(tmp_path / "r1")
    assert row["status"] == "unreadable" and "symbolic link" in row["error"]
    assert row["overrides"] == []
    (tmp_path / "r3").mkdir()
    (tmp_path / "r3" / "result.h5").symlink_to("/nonexistent/result.h5")  # was "incomplete"
    (row,) = compare.rows_of_run(tmp_path / "r3")
    assert row["status"] == "unreadable" and "symbolic link" in row["error"]
    (tmp_path / "r2" / "failure.json").write_text('{"error": "r2 failed"}')
    (tmp_path / "r4").mkdir()
    (tmp_path / "r4" / "failure.json").symlink_to("../r2/failure.json")
    (row,) = compare.rows_of_run(tmp_path / "r4")
    assert "r2 failed" not in row["error"]


def test_compare_never_writes_a_table_over_a_result(tmp_path, capsys):
    from orientflow import compare

    run = tmp_path / "run"
    run.mkdir()
    (run / "result.h5").write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 64)
    (tmp_path / "scene.h5").write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 64)
    for option, target in (("--csv", run / "result.h5"), ("--markdown", tmp_path / "scene.h5"),
                           ("--html", tmp_path / "other" / "result.h5")):
        assert compare.main([str(tmp_path), option, str(target)]) == 2
        assert "refusing to overwrite" in capsys.readouterr().err
    assert (run / "result.h5").read_bytes().startswith(b"\x89HDF")
    assert (tmp_path / "scene.h5").read_bytes().startswith(b"\x89HDF")


def test_a_damaged_hydra_file_costs_its_own_columns_not_the_table(tmp_path):
    from orientflow import compare

    # Run a: every side file undecodable; run b: one nested past the recursion limit
    # (yaml's RecursionError costs ~2 s to raise, and all three files go through the same
    # reader, runs.read._read_yaml; run a shows each caller copes with the None it returns).
    for name, files in (("a", dict.fromkeys(("overrides.yaml", "hydra.yaml", "config.yaml"),
                                            b"\xc7\xff garbage")),
                        ("b", {"overrides.yaml": b"[" * 100_000, "hydra.yaml": b"x: [",
                               "config.yaml": b"{"})):
        (tmp_path / name / ".hydra").mkdir(parents=True)
        for file, data in files.items():
            (tmp_path / name / ".hydra" / file).write_bytes(data)
    rows = compare.collect([tmp_path])
    assert [row["status"] for row in rows] == ["incomplete", "incomplete"]


class _MisbehavingLaw(of.Nadler):
    """A plugin law (defined outside orientflow) whose output is set by ``mode``."""

    mode = "shape"

    def compute(self, x):
        lam, psi = super().compute(x)
        if self.mode == "raise":
            raise ValueError("my law broke")
        if self.mode == "exit":
            sys.exit(3)
        return {"shape": (np.zeros(7), np.zeros(3)), "none": None,
                "complex": (lam + 1j, psi), "text": ("lam", "psi"),
                "masked": (np.ma.masked_all(np.shape(lam)), psi)}[self.mode]


@pytest.mark.parametrize("mode, message", [
    ("shape", r"returned lam of shape \(7,\), which does not broadcast"),
    ("none", r"must return \(lam, psi\), got NoneType"),
    ("complex", r"returned lam of dtype complex128; it must be real"),
    ("text", r"returned lam of dtype <U3"), ("masked", r"returned lam with masked values"),
    ("raise", r"failed: ValueError: my law broke"), ("exit", r"failed: SystemExit: 3")])
def test_a_misbehaving_plugin_law_fails_in_one_sentence_naming_it(mode, message, monkeypatch):
    from orientflow.errors import SolverError

    monkeypatch.setattr(_MisbehavingLaw, "mode", mode)
    law = _MisbehavingLaw()
    law.inputs = ("r_g", "A")
    scene = of.kinematic_hopper(nx=8, ny=10, window=None)
    with pytest.raises(SolverError, match=rf"law _MisbehavingLaw (\(a plugin\) )?{message}"):
        of.solve(scene, law, exact_gradient=True, on_failure="mask")


@pytest.mark.parametrize("frames, message", [
    (np.zeros((0, 0, 0)), r"non-empty \(frames, rows, cols\) array of numbers"),
    (np.full((3, 300, 300), np.nan), r"hold 270000 NaN or infinite pixel"),
    (np.ones((3, 300, 300)), r"constant"),
    (np.random.default_rng(0).random((3, 96, 96)), r"3 x 3 patches of 64 px"),
    (np.random.default_rng(0).random((3, 300, 96)), r"holds 8 x 2 first-pass PIV windows")])
def test_a_stack_orientflow_cannot_measure_is_refused_before_any_work(frames, message):
    from orientflow.imaging.measure import measure
    from orientflow.imaging.stack import ImagingError

    with pytest.raises(ImagingError, match=message):
        measure(frames, pixel_size_mm=0.1, fps_hz=100.0, grain="rice",
                settings=_small_patches() if frames.shape[1] == 300 else None)


def _small_patches():
    from orientflow.imaging.measure import MeasureSettings

    return MeasureSettings(patch_px=16, step_px=8)


class _UnbuildableLaw(of.Nadler):
    def __init__(self, **values):
        raise RuntimeError("cannot build")


def test_a_plugin_law_that_cannot_be_built_is_one_sentence():
    from omegaconf import OmegaConf

    with pytest.raises(ConfigError, match=r"\(a plugin\) failed to build: RuntimeError: "
                                          r"cannot build"):
        build.build_law(OmegaConf.create({"_target_": f"{__name__}._UnbuildableLaw"}))


def test_ctrl_c_while_a_command_imports_ends_in_one_line(monkeypatch, capsys):
    import signal

    from orientflow import lifetime

    monkeypatch.setattr(sys, "argv", ["/venv/bin/orientflow-scenes", "list"])
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        lifetime.quiet_interrupt_while_importing()
        handler = signal.getsignal(signal.SIGINT)
        with pytest.raises(SystemExit) as exited:
            handler(signal.SIGINT, None)
        assert exited.value.code == 130
        assert capsys.readouterr().err == "orientflow-scenes: interrupted by the user (Ctrl-C)\n"
        lifetime.command("x")(lambda: 0)()  # main starts: Python's handler is back
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, previous)


# -- classes found by the third session's fresh pass (benchmarks/adversarial.py --session 3)
@pytest.mark.parametrize("suffix", [".h5", ".npz", ".mat"])
def test_a_scene_path_that_cannot_be_reached_is_one_sentence(suffix, tmp_path):
    # pathlib's is_file() raises for EACCES (a directory on the way that cannot be searched,
    # found as an unprivileged user) and ENAMETOOLONG (tested here: root ignores EACCES).
    from orientflow.errors import SceneError

    with pytest.raises(SceneError, match=r"cannot be reached \(File name too long\)"):
        of.load_scene(tmp_path / ("n" * 5000 + suffix))


def test_a_top_level_key_nothing_reads_is_refused():
    with pytest.raises(ConfigError, match=r"'foo' is not a key of the config; its keys are "
                                          r"checks, closure, experiment, fit, "):
        app.check_override_keys(["+foo=bar"])
    app.check_override_keys(["+experiment=quick", "++solve.v_min=1e-3"])  # keys it reads


def test_a_gradient_target_that_is_no_estimator_is_refused_by_its_type():
    from omegaconf import OmegaConf

    node = OmegaConf.create({"_target_": "os.getcwd", "divergence_free": True})
    with pytest.raises(ConfigError, match=r"os.getcwd is not a subclass of "
                                          r"orientflow.gradients.GradientEstimator"):
        build.build_gradient(node)


def test_a_run_directory_that_is_a_link_to_nothing_is_named_as_such(tmp_path):
    (tmp_path / "dangling").symlink_to("nowhere/at/all")
    with pytest.raises(ConfigError, match=r"exists and is not a directory \(a file, or a link "
                                          r"to nothing\)"):
        app.claim_directory(tmp_path / "dangling")


def test_compare_lists_a_run_it_cannot_read_and_escapes_terminal_codes(tmp_path):
    # As an unprivileged user a run directory of mode 000 vanished from the table and an
    # unreadable .hydra was a traceback; os.listdir fails the same way for a name too long.
    from orientflow import compare

    (row,) = compare.rows_of_run(tmp_path / ("n" * 5000))
    assert row["status"] == "unreadable" and "cannot be read (File name too long)" in \
        row["error"]
    run = tmp_path / "\x1b[2Jrun"
    (run / ".hydra").mkdir(parents=True)
    (run / ".hydra" / "overrides.yaml").write_text('- "law.name=\\e]0;x\\a"\n')  # ESC, BEL
    (row,) = compare.rows_of_run(run)
    assert "\x1b" not in row["run"] and "\\x1b[2Jrun" in row["run"]
    assert row["overrides"] and not any("\x1b" in o or "\x07" in o for o in row["overrides"])


@pytest.mark.parametrize("depth", ["-1", "nan", "0"])
def test_an_unused_measure_option_out_of_range_is_still_refused(depth, capsys):
    from orientflow.imaging import measure

    with pytest.raises(SystemExit) as exit_info:  # --depth is used by --calibration auto only
        measure._parse(["s.npy", "--pixel-size", "0.1", "--fps", "100", "--grain", "rice",
                        "-o", "o.h5", "--depth", depth])
    assert exit_info.value.code == 2
    assert "--depth must be a positive number of mm" in capsys.readouterr().err


# -- classes found by the fourth session's fresh pass (benchmarks/adversarial.py --session 4)
def test_law_new_refuses_what_it_cannot_write_in_one_sentence_and_leaves_nothing(
        tmp_path, capsys):
    # A file, a link to nothing, a name too long for the file system: tracebacks before.
    from orientflow import law_template

    (tmp_path / "afile").write_text("keep")
    (tmp_path / "dangling").symlink_to("nowhere")
    for name, directory, message in (
            ("mylaw", "afile", "exists and is not a directory"),
            ("mylaw", "dangling", "exists and is not a directory"),
            ("a" * 300, "pkg", "cannot write the package into"),
            ("mylaw", "/".join(["d" * 200] * 25), "cannot write the package into")):
        assert law_template.main(["new", name, str(tmp_path / directory)]) == 2
        assert message in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "dangling"]
    assert (tmp_path / "afile").read_text() == "keep"


def test_a_command_whose_stdout_fails_or_is_closed_ends_in_one_sentence(monkeypatch, capsys):
    # >/dev/full was an OSError traceback in every command; >&- an AttributeError.
    import errno

    from orientflow import lifetime

    class Full:
        def write(self, text):
            raise OSError(errno.ENOSPC, "No space left on device")

        def flush(self):
            pass

    @lifetime.command("orientflow-x")
    def main():
        print("a table")
        return 0

    @lifetime.command("orientflow-y")
    def writes_itself():  # as compare does, and Hydra's --cfg, which caught the error
        sys.stdout.write("a table\n")
        return 0

    monkeypatch.setattr(sys, "stdout", None)
    assert main() == 0 and writes_itself() == 0
    monkeypatch.setattr(lifetime, "_silence_stdout", lambda: None)
    for command in (main, writes_itself):
        monkeypatch.setattr(sys, "stdout", Full())
        with pytest.raises(SystemExit) as exit_info:
            command()
        assert exit_info.value.code == 1
        assert "cannot write to its standard output (No space left on device)" in \
            capsys.readouterr().err
        assert isinstance(sys.stdout, Full)  # restored


def test_a_run_directory_out_of_inodes_is_refused_before_hydra_writes(monkeypatch, tmp_path):
    # A tmpfs with room for 3 files: Hydra's log handler failed with a traceback.
    stats = os.statvfs(tmp_path)
    fields = {name: getattr(stats, name) for name in dir(stats) if name.startswith("f_")}
    fields.update(f_files=100, f_favail=1, f_ffree=1)
    monkeypatch.setattr(app.os, "statvfs", lambda path: type("S", (), fields)())
    with pytest.raises(ConfigError, match=r"room for 1 more files, fewer than the 64"):
        app.claim_directory(tmp_path / "run")


def test_a_law_time_limit_that_expires_at_once_is_still_one_sentence():
    # ORIENTFLOW_LAW_TIME_LIMIT_S=0.000001: the alarm came before the limit's try block and
    # its internal exception escaped as a traceback.
    import time

    from orientflow import lifetime

    for _ in range(50):
        with pytest.raises(lifetime.LawTimeLimit, match="did not return within 1e-06 s"):
            with lifetime.time_limit(1e-6, "law X"):
                time.sleep(0.002)


def test_an_unknown_numba_mode_is_a_config_error(monkeypatch):
    from orientflow.schemes import kernels

    monkeypatch.setenv("ORIENTFLOW_NUMBA", "banana")
    with pytest.raises(ConfigError, match="ORIENTFLOW_NUMBA must be one of"):
        kernels.mode()


def test_compare_follows_no_link_inside_a_result(tmp_path):
    # /scenes an external link to another run's result, or a scene's scores one: compare
    # showed the other run's values as this run's, completed.
    import h5py

    from orientflow.artifacts import read
    from orientflow.artifacts.record import SCHEMA
    from orientflow.errors import ArtifactError

    with h5py.File(tmp_path / "other.h5", "w") as other:
        other.create_group("scenes/s0/scores").attrs["e_a"] = 0.1
    for where, link in (("scenes", h5py.ExternalLink("other.h5", "/scenes")),
                        ("scenes/s0/scores", h5py.ExternalLink("other.h5", "/scenes/s0/scores")),
                        ("scenes/s0/scores", h5py.SoftLink("/elsewhere"))):
        with h5py.File(tmp_path / "result.h5", "w") as f:
            f.attrs["schema"] = SCHEMA
            f.create_group("timings")
            f.create_group("scenes/s0").attrs["name"] = "s0"
            f.create_group("elsewhere").attrs["e_a"] = 0.2
            if where in f:
                del f[where]
            f[where] = link
        kind = "external" if isinstance(link, h5py.ExternalLink) else "soft"
        with pytest.raises(ArtifactError, match=f"{kind} link at '/{where}'.*links are not "
                                                "followed"):
            read.read_summary(tmp_path / "result.h5")


def test_removing_a_section_or_emptying_a_group_is_refused_in_one_sentence():
    # ~solve ran on the schema's defaults without a word; law=null was Hydra's ValueError.
    from orientflow.experiment.overrides import check_override_keys

    with pytest.raises(ConfigError, match=r"~solve would remove solve, which every run reads"):
        check_override_keys(["~solve"])
    with pytest.raises(ConfigError, match=r"law=null: the config group law needs an option; "
                                          r"its options are .*nadler"):
        check_override_keys(["law=null"])
    check_override_keys(["~fit.free", "+experiment=thesis", "law=nadler"])


def test_a_run_directory_that_cannot_be_resolved_is_one_sentence(capsys):
    from omegaconf import OmegaConf

    config = OmegaConf.create({"hydra": {"run": {"dir": "${oc.env:ADV_SURELY_UNSET}"}}})
    with pytest.raises(SystemExit) as exit_info:
        app.OutputDirectoryCheck._directory(config, "run")
    assert exit_info.value.code == 1
    assert "hydra.run.dir cannot be resolved: " in capsys.readouterr().err


def test_a_mapping_file_that_is_a_fifo_is_refused_at_once(tmp_path):
    from orientflow.scenes.importers import read_mapping

    os.mkfifo(tmp_path / "m.yaml")  # reading it would wait for a writer for ever
    with pytest.raises(OrientflowError, match="does not exist or is not a file"):
        read_mapping(tmp_path / "m.yaml")


def test_the_thesis_workflow_refuses_a_scene_without_a_measurement_before_fitting(tmp_path):
    # It fitted for minutes, then a ValueError traceback when the fits were scored.
    cfg, choices = app.compose_config(["scene=synthetic_hopper", "scene.generator.nx=12",
                                       "scene.generator.ny=16", "experiment=thesis",
                                       "output=minimal", "inlet.fraction=keep"])
    with pytest.raises(app.RunFailed, match=r"thesis workflow fits and scores against "
                                            r"measurements; scene\(s\) .* have none"):
        app.run(cfg, tmp_path, choices)


@pytest.mark.parametrize("override, message", [
    ("checks.bootstrap=1000000000", r"checks.bootstrap must be .*<= 100000"),
    ("checks.profile_points=100000000", r"checks.profile_points must be .*<= 1001")])
def test_checks_that_would_never_end_are_refused_on_composing(override, message):
    # Each replicate or profile point is a refit: 1e9 of them ran until the case's limit.
    with pytest.raises(ConfigError, match=message):
        config.ChecksConfig(**{override.split("=")[0].split(".")[1]:
                               int(override.split("=")[1])}).check()


def test_a_dask_scheduler_that_does_not_answer_is_one_sentence(monkeypatch):
    # checks.address of a port nobody listens on: a 30 s wait, then a traceback in the log.
    import types

    from orientflow.fitting import executors

    def refuse(address):
        raise OSError(f"Timed out trying to connect to {address} after 30 s")

    fake = types.ModuleType("distributed")  # no import of Dask (seconds of CPU)
    fake.Client, fake.LocalCluster = refuse, None
    monkeypatch.setitem(sys.modules, "distributed", fake)
    with pytest.raises(OrientflowError, match=r"no Dask scheduler answers at checks.address="
                                              r"'tcp://127.0.0.1:9' \(Timed out"):
        with executors.DaskExecutor("tcp://127.0.0.1:9"):
            pass


def test_hydra_errors_a_command_line_would_meet_are_refused_before_hydra(monkeypatch, capsys):
    # Both were Hydra's tracebacks: an interval for the basic sweeper, and --cfg --resolve
    # of a value that cannot be resolved (printed before orientflow could check it).
    from orientflow.experiment.overrides import check_override_keys

    with pytest.raises(ConfigError, match=r"the default sweeper cannot sample an interval"):
        check_override_keys(["-m", "law=linear_zeta", "law.lam_a=interval(0,1)"])
    check_override_keys(["-m", "hydra/sweeper=optuna", "law=linear_zeta",
                         "law.lam_a=interval(0,1)"])
    monkeypatch.setattr(app, "_hydra_app", lambda: pytest.fail("Hydra ran"))
    monkeypatch.setattr(sys, "argv", ["orientflow", "solve.v_min=${oc.env:ADV_SURELY_UNSET}",
                                      "--cfg", "job", "--resolve"])
    with pytest.raises(SystemExit) as exit_info:
        app.main()
    assert exit_info.value.code == 1
    assert "solve.v_min cannot be resolved" in capsys.readouterr().err


def test_compare_reads_no_side_file_that_is_a_fifo(tmp_path):
    # .hydra/overrides.yaml, failure.json or the claim a FIFO: compare waited for a writer.
    import time

    from orientflow import compare

    run = tmp_path / "run"
    (run / ".hydra").mkdir(parents=True)
    for name in (".hydra/overrides.yaml", ".hydra/config.yaml", ".hydra/hydra.yaml",
                 "failure.json", ".orientflow-claim"):
        os.mkfifo(run / name)
    started = time.monotonic()
    (row,) = compare.rows_of_run(run)
    assert row["overrides"] == [] and time.monotonic() - started < 5.0


@pytest.mark.parametrize("windows, neighbours, message", [
    ((1, 1), 3, r"--windows must be PIV windows of at least 8 px"),
    ((0,), 3, r"--windows must be PIV windows of at least 8 px"),
    ((32, 64), 3, r"each no larger than the one before, got \[32, 64\]"),
    ((32, 16), 1000001, r"--neighbours 1000001 is more than the region's"),
    ((32, 16), 3, r"constant after the dark and flat correction")])  # a dark of 5 counts
def test_measure_settings_openpiv_or_the_grid_cannot_take_are_refused(windows, neighbours,
                                                                        message):
    # OpenPIV's ValueErrors (an unpacking, "overlap has to be smaller") were tracebacks; an
    # average over a million neighbours was accepted.
    from dataclasses import replace

    from orientflow.imaging import measure
    from orientflow.imaging.stack import ImagingError
    from orientflow.imaging.velocity import PIVSettings

    settings = measure.MeasureSettings(patch_px=32, step_px=16, neighbours=neighbours,
                                       piv=replace(PIVSettings(), windows=windows))
    dark = np.full((128, 128), 5.0) if "dark" in message else None
    with pytest.raises(ImagingError, match=message):
        measure.measure(np.random.default_rng(0).random((3, 128, 128)), pixel_size_mm=0.1,
                        fps_hz=100.0, grain="rice", settings=settings, dark=dark)


def test_measure_refuses_a_zero_gap_and_a_calibration_that_is_not_an_object(capsys):
    # --max-gap 0 ran as 1 without a word; a JSON list was an AttributeError traceback.
    from orientflow.imaging import measure
    from orientflow.imaging.orientation import Calibration
    from orientflow.imaging.stack import ImagingError

    with pytest.raises(SystemExit):
        measure._parse(["s.npy", "--pixel-size", "0.1", "--fps", "100", "--grain", "rice",
                        "-o", "o.h5", "--max-gap", "0"])
    assert "--max-gap must be a positive number of frames, got 0" in capsys.readouterr().err
    with pytest.raises(ImagingError, match="not a calibration"):
        Calibration.from_json("[1, 2, 3]")


# -- the fifth session's adversarial pass (issue 24; benchmarks/adversarial.py --session 5) --
@pytest.mark.parametrize("value", ["-5", "nan", "1e400", "0", "abc", "1e9"])
def test_a_law_time_limit_out_of_range_is_refused_not_replaced(monkeypatch, value):
    # -5, nan and 1e400 fell back to the 60 s default without a word.
    from orientflow import lifetime

    monkeypatch.setenv(lifetime.LAW_TIME_LIMIT_VARIABLE, value)
    with pytest.raises(ConfigError, match="ORIENTFLOW_LAW_TIME_LIMIT_S must be a number of "
                                          "seconds above 0"):
        lifetime.law_time_limit_s()
    monkeypatch.setenv(lifetime.LAW_TIME_LIMIT_VARIABLE, " 2.5 ")
    assert lifetime.law_time_limit_s() == 2.5


def test_a_law_that_defeats_its_time_limit_is_ended_by_the_watchdog(monkeypatch):
    # A law catching BaseException around its sleep (or ignoring SIGALRM) ran for ever: the
    # alarm is a signal in the law's own process.  The watchdog thread records and ends the
    # process; here os._exit only notes it, so that the test's process lives on.
    import threading

    from orientflow import lifetime

    ended, said = threading.Event(), []
    monkeypatch.setattr(lifetime, "_WATCHDOG", None)  # this test's watchdog ends with it
    monkeypatch.setattr(lifetime, "WATCHDOG_GRACE_S", 0.05)
    monkeypatch.setattr(lifetime.os, "_exit", lambda status: ended.set())
    with lifetime.on_hard_stop(said.append), lifetime.time_limit(0.05, "law Stubborn"):
        while True:
            try:
                if ended.wait(0.01):
                    break
            except BaseException:  # noqa: S110  (the stubborn law's own swallowing)
                pass
    assert said and said[0].startswith("law Stubborn did not return within 0.05 s and did "
                                       "not stop when its time limit expired")
    assert not lifetime._HARD_STOP_HOOKS


def test_a_worker_that_ends_abruptly_is_one_sentence():
    # The watchdog ending a fit's worker broke the pool: BrokenProcessPool's traceback.
    import os

    from orientflow import lifetime
    from orientflow.fitting.executors import ProcessExecutor

    with pytest.raises(lifetime.WorkerLost, match="a worker process ended abruptly while "
                                                  "running _exit"):
        ProcessExecutor(1).map(os._exit, [3])


def test_a_command_in_a_removed_working_directory_is_one_sentence(monkeypatch, capsys):
    # cwd removed under the shell: Hydra's os.getcwd() FileNotFoundError traceback.
    from orientflow import lifetime

    def gone() -> str:
        raise FileNotFoundError(2, "No such file or directory")

    monkeypatch.setattr(lifetime.os, "getcwd", gone)
    with pytest.raises(SystemExit) as exit_info:
        lifetime.command("orientflow")(lambda: 0)()
    assert exit_info.value.code == 1
    assert "the working directory no longer exists" in capsys.readouterr().err


def test_compare_lists_claimed_runs_and_result_directories(tmp_path):
    # Among 300 runs, a result.h5 that is a directory and a run with only its claim were
    # left out of the table (silently); a sweep's claimed directory is not a run.
    from orientflow.runs.read import find_runs

    (tmp_path / "sweep" / "0" / ".hydra").mkdir(parents=True)
    for claimed in ("sweep", "stopped"):
        (tmp_path / claimed).mkdir(exist_ok=True)
        (tmp_path / claimed / ".orientflow-claim").write_text("pid 1\n")
    (tmp_path / "dir_result" / "result.h5").mkdir(parents=True)
    (tmp_path / "failed").mkdir()
    (tmp_path / "failed" / "failure.json").write_text("{}")
    assert [p.name for p in find_runs([tmp_path])] == ["dir_result", "failed", "stopped", "0"]


def test_the_package_sets_the_start_up_ctrl_c_handler_before_loading_lifetime(monkeypatch):
    # Ctrl-C while lifetime.py itself was found and loaded was Python's traceback (0.25 s
    # after start at load 28): orientflow/__init__.py sets a handler first; lifetime hands a
    # command its own and any other program named orientflow* Python's default again.
    import signal

    import orientflow
    from orientflow import lifetime

    previous = signal.getsignal(signal.SIGINT)
    try:
        for program, expected in (("/venv/bin/orientflow-scenes",
                                   lifetime._interrupted_while_importing),
                                  ("orientflow_analysis.py", signal.default_int_handler)):
            monkeypatch.setattr(sys, "argv", [program])
            signal.signal(signal.SIGINT, orientflow._interrupted_while_importing)
            lifetime.quiet_interrupt_while_importing()
            assert signal.getsignal(signal.SIGINT) is expected
    finally:
        signal.signal(signal.SIGINT, previous)


def test_a_narrow_stdout_encoding_gets_escapes_not_a_traceback(monkeypatch, capsys):
    # PYTHONIOENCODING=ascii: compare over a scene named in another alphabet was a
    # UnicodeEncodeError traceback.
    import io

    from orientflow import lifetime

    raw = io.BytesIO()
    narrow = io.TextIOWrapper(raw, encoding="ascii")
    monkeypatch.setattr(sys, "stdout", narrow)
    lifetime.command("orientflow-compare")(lambda: print("\u00e9t\u00e9_\u65e5\u672c"))()
    narrow.flush()
    assert raw.getvalue() == b"\\xe9t\\xe9_\\u65e5\\u672c\n"


def test_law_new_refuses_the_name_of_a_law_of_orientflow():
    # `orientflow-law new nadler` wrote a plugin whose law=nadler collided with the builtin.
    from orientflow import law_template

    with pytest.raises(ValueError, match="'nadler' is one of orientflow's own laws"):
        law_template.names("nadler")
    assert law_template.names("nadler_variant")["cls"] == "NadlerVariant"


@pytest.mark.parametrize("override, message", [
    ("scene.generator.B=range(2,3,0)", "range\\(\\) arg 3 must not be zero"),
    ("scene.generator.B=glob(*)", "scene.generator.B is not one"),
    ("law=glob(zz*)", "gives no value to sweep over"),
    ("scene.generator.B=range(0,1000000000)", "more than 100,000 values"),
    ("hydra.launcher.n_jobs=0", "joblib needs a number of jobs other than 0")])
def test_sweeps_that_end_in_a_traceback_or_no_job_are_refused(override, message):
    # range(2,3,0) and joblib's n_jobs=0 were ValueError tracebacks; glob(*) of a value
    # launched 0 jobs and exited 0.
    from orientflow.experiment.overrides import check_override_keys

    with pytest.raises(ConfigError, match=message):
        check_override_keys(["-m", override])
    check_override_keys(["-m", "scene.generator.B=range(2,4)", "law=glob(n*)"])


@pytest.mark.parametrize("override", ["hydra.job.name=../../x", "hydra.job.name=.."])
def test_a_job_name_with_a_path_is_refused(override):
    # hydra.job.name=../../x wrote x.log two directories above the run.
    from orientflow.experiment.overrides import check_override_keys

    with pytest.raises(ConfigError, match="the job name names the run's log file"):
        check_override_keys([override])
    check_override_keys(["hydra.job.name=my_job"])


def test_a_relative_scene_path_is_read_from_where_the_command_started(monkeypatch, tmp_path):
    # hydra.job.chdir=true: the run moved into its directory and "small.h5", which exists
    # where the command started, was "does not exist".
    from hydra.core.hydra_config import HydraConfig

    from orientflow.experiment import build

    (tmp_path / "small.h5").write_bytes(b"")
    (tmp_path / "run").mkdir()
    monkeypatch.chdir(tmp_path / "run")
    monkeypatch.setattr(HydraConfig, "get", staticmethod(
        lambda: type("C", (), {"runtime": type("R", (), {"cwd": str(tmp_path)})})()))
    assert build._from_start_directory("small.h5") == str(tmp_path / "small.h5")
    assert build._from_start_directory("rice_10mm") == "rice_10mm"


@pytest.mark.parametrize("where", ["flat", "piv_frames"])
def test_measure_refuses_a_nan_column_in_the_flat_or_the_piv_images(where):
    # A NaN column of --flat or --piv-stack passed the frames' check and reached OpenPIV:
    # "too many values to unpack" traceback.
    from dataclasses import replace

    from orientflow.imaging import measure
    from orientflow.imaging.stack import ImagingError
    from orientflow.imaging.velocity import PIVSettings

    settings = measure.MeasureSettings(patch_px=32, step_px=16,
                                       piv=replace(PIVSettings(), windows=(32, 16)))
    frames = np.random.default_rng(0).random((3, 128, 128)) + 0.5
    bad = (np.ones((128, 128)) if where == "flat" else frames.copy())
    bad[..., 9] = np.nan
    label = "flat" if where == "flat" else "PIV images"
    with pytest.raises(ImagingError, match=f"the {label} holds? (128|384) NaN or infinite"):
        measure.measure(frames, pixel_size_mm=0.1, fps_hz=100.0, grain="rice",
                        settings=settings, **{where: bad})
