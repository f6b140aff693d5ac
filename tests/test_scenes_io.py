"""Scene file format (round trip), importers (.mat, .npz, arrays), validation messages, CLI."""

import json
import re
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.io

import orientflow as of
from orientflow.kinematics import kinematics_of
from orientflow.projections import principal_angle, project_2d, visual_form
from orientflow.scenes import SceneError, load_scene, read_scene, save_scene
from orientflow.scenes.importers import from_arrays, from_mat, from_npz
from orientflow.scenes.listing import main as scenes_cli

ROOT = Path(__file__).resolve().parents[1]
NY, NX = 12, 9


def field_arrays():
    """Small made-up measurement data in orientflow's frame (y down, rows first)."""
    x = 1.5 * np.arange(NX) + 3.0
    y = 1.5 * np.arange(NY)
    X, Y = np.meshgrid(x - x.mean(), y)
    v = 5.0 + 3.0 * np.exp(-(X / 4.0) ** 2) * (1 + Y / 10)
    u = -0.2 * X * Y / 10
    q11 = 0.3 * np.cos(X / 3.0) - 0.1
    q12 = 0.1 * np.sin(X / 3.0 + Y / 7.0)
    return x, y, u, v, q11, q12


def assert_same_scene(a, b):
    for field in ("x", "y", "u", "v", "A_inlet", "grad_exact", "measurement",
                  "measurement_valid"):
        left, right = getattr(a, field), getattr(b, field)
        assert (left is None) == (right is None), field
        if left is not None:
            assert left.dtype == right.dtype, field
            np.testing.assert_array_equal(left, right, err_msg=field)
    assert (a.name, a.r_g, a.window, a.measurement_convention) == (
        b.name, b.r_g, b.window, b.measurement_convention)
    assert a.grain == b.grain and a.provenance == b.provenance


@pytest.fixture(scope="module")
def small_file(tmp_path_factory):
    x, y, u, v, q11, q12 = field_arrays()
    scene = from_arrays(x, y, u, v, q11, q12, r_g=-0.475, convention="long_axis",
                        name="small", window=(1, 10, 2, 8), grain={"material": "lentil"})
    path = tmp_path_factory.mktemp("scenes") / "small.h5"
    save_scene(scene, path)
    return path


def test_round_trip_of_a_packaged_scene_is_exact(tmp_path):
    scene = load_scene("lentil_10mm")
    path = save_scene(scene, tmp_path / "copy.h5")
    assert_same_scene(read_scene(path), scene)
    assert_same_scene(load_scene(str(path)), scene)
    assert path.stat().st_mode & 0o044  # readable by others, like any file, not private


def test_round_trip_of_a_minimal_scene_without_optional_parts(tmp_path):
    hopper = of.kinematic_hopper(nx=11, ny=15, spacing=12.0, window=None)
    minimal = of.Scene(x=hopper.x, y=hopper.y, u=hopper.u, v=hopper.v, r_g=0.3,
                       A_inlet=hopper.A_inlet, name="minimal")
    loaded = load_scene(save_scene(minimal, tmp_path / "minimal.h5"))
    assert_same_scene(loaded, minimal)
    with h5py.File(tmp_path / "minimal.h5") as f:
        assert sorted(f) == ["A_inlet", "u", "v", "x", "y"]
    solution = of.solve(loaded, of.Nadler())
    assert np.isfinite(solution.A).all() and of.score(solution, loaded) is None


def test_exact_gradient_survives_the_file_and_is_used_when_asked(tmp_path):
    hopper = of.kinematic_hopper(nx=11, ny=15, spacing=8.0, height_above_outlet=40.0)
    loaded = load_scene(save_scene(hopper, tmp_path / "hopper.h5"))
    np.testing.assert_array_equal(kinematics_of(loaded, exact=True).L, hopper.grad_exact)
    exact = of.solve(loaded, of.Nadler(), exact_gradient=True)
    differenced = of.solve(loaded, of.Nadler())
    np.testing.assert_array_equal(exact.A, of.solve(hopper, of.Nadler(),
                                                    exact_gradient=True).A)
    assert np.abs(exact.A - differenced.A).max() > 1e-6


def test_mat_written_by_scipy_and_npz_written_by_numpy_give_the_arrays_scene(tmp_path):
    x, y, u, v, q11, q12 = field_arrays()
    X, Y = np.meshgrid(x, y)  # MATLAB users store meshgrids
    reference = from_arrays(x, y, u, v, q11, q12, r_g=0.634, convention="spectral",
                            name="run42", window=(4, 11, 1, 8))
    scipy.io.savemat(tmp_path / "run42.mat", {"X": X, "Y": Y, "U": u, "V": v, "q_xx": q11,
                                              "q_xy": q12, "win": np.array([5, 11, 2, 8])})
    (tmp_path / "map.yaml").write_text("x: X\ny: Y\nu: U\nv: V\nQ11: q_xx\nQ12: q_xy\n"
                                       "window: win\n")
    from_mat_scene = from_mat(tmp_path / "run42.mat", mapping=str(tmp_path / "map.yaml"),
                              r_g=0.634, convention="spectral")
    np.savez(tmp_path / "run42.npz", x=x, y=y, u=u, v=v, Q11=q11, Q12=q12, r_g=0.634,
             convention="spectral", window=np.array([4, 11, 1, 8]))
    from_npz_scene = load_scene(tmp_path / "run42.npz")
    for scene, source in ((from_mat_scene, "run42.mat"), (from_npz_scene, "run42.npz")):
        assert scene.provenance.pop("imported_from").endswith(source)
        assert_same_scene(scene, reference)
    # Spectral axes are perpendicular to the long axes, which for rice are the symmetry
    # axes: the lifted inlet is turned by 90 degrees from the measured spectral angle.
    turned = principal_angle(project_2d(reference.A_inlet)) - principal_angle(
        visual_form(reference.measurement[0]))
    np.testing.assert_allclose(np.abs(of.projections.wrap_axial(turned)), np.pi / 2,
                               atol=1e-12)


def test_mapping_dict_layout_and_y_axis_options(tmp_path):
    x, y, u, v, q11, q12 = field_arrays()
    reference = from_arrays(x, y, u, v, q11, q12, r_g=0.2, convention="long_axis")
    transposed = from_arrays(x, y, u.T, v.T, q11.T, q12.T, r_g=0.2, convention="long_axis",
                             layout="xy")
    assert_same_scene(transposed, reference)
    # The same data in a y-up frame: y and v negated, Q12 mirrored, rows still top first.
    upward = from_arrays(x, -y, u, -v, q11, -q12, r_g=0.2, convention="long_axis",
                         y_axis="up")
    assert_same_scene(upward, reference)
    np.savez(tmp_path / "renamed.npz", xs=x, ys=y, u=u, v=v, a=q11, b=q12)
    renamed = from_npz(tmp_path / "renamed.npz", mapping={"x": "xs", "y": "ys", "Q11": "a",
                                                          "Q12": "b"},
                       r_g=0.2, convention="long_axis", name="imported")
    renamed.provenance.pop("imported_from")
    assert_same_scene(renamed, reference)


def test_inlet_lifts_and_missing_measurements():
    x, y, u, v, q11, q12 = field_arrays()
    assert (q11[0] < 0).any()
    # The thesis lift (eq. 3.16) is not realisable where Q11 < 0: such an inlet is refused.
    n_negative = int((q11[0] < 0).sum())
    assert n_negative > 0
    with pytest.raises(SceneError, match=rf"A_inlet must hold realisable orientation tensors "
                                         rf"\(eigenvalues in \[0, 1\]\), but {n_negative} do"):
        from_arrays(x, y, u, v, q11, q12, r_g=0.634, convention="long_axis",
                    lift_method="thesis")
    positive = np.abs(q11)
    thesis = from_arrays(x, y, u, v, positive, q12 * 0.1, r_g=0.634, convention="long_axis",
                         lift_method="thesis")
    lifted = thesis.provenance["inlet_lift"]
    assert lifted["method"] == "thesis" and lifted["n_non_realisable"] == 0
    share = from_arrays(x, y, u, v, q11, q12, r_g=0.634, convention="long_axis",
                        lift_method="fixed_share", out_of_plane=0.25)
    assert of.check_realisable(share.A_inlet).ok
    np.testing.assert_allclose(share.A_inlet[:, 2, 2], 0.25)
    assert share.provenance["inlet_lift"]["out_of_plane"] == 0.25
    # The default lift round-trips: the lifted inlet projects back to the measured row.
    default = from_arrays(x, y, u, v, q11, q12, r_g=0.634, convention="long_axis")
    assert default.provenance["inlet_lift"] == {
        "method": "round_trip", "fraction": 1 / 3, "n_nodes": NX, "n_clipped": 0,
        "n_non_realisable": 0}
    assert of.check_realisable(default.A_inlet).ok
    np.testing.assert_allclose(project_2d(default.A_inlet), visual_form(default.measurement[0]),
                               rtol=0, atol=1e-15)
    holes = q11.copy()
    holes[5, 3] = np.nan
    with pytest.raises(SceneError, match=r"Q11/Q12 have 1 non-finite values, the first at "
                                         r"\(row, column\) \(5, 3\); pass missing='mask'"):
        from_arrays(x, y, u, v, holes, q12, r_g=0.634, convention="long_axis")
    masked = from_arrays(x, y, u, v, holes, q12, r_g=0.634, convention="long_axis",
                         missing="mask")
    assert masked.measurement_valid.sum() == NY * NX - 1 and not masked.measurement_valid[5, 3]
    solution = of.solve(masked, of.Nadler())
    assert of.score(solution, masked).n_nodes == int(solution.valid.sum()) - 1


def test_importers_name_what_is_missing(tmp_path):
    x, y, u, v, q11, q12 = field_arrays()
    scipy.io.savemat(tmp_path / "partial.mat", {"x": x, "y": y, "u": u, "V": v, "Q11": q11,
                                                "Q12": q12})
    where = re.escape(f"scene file '{tmp_path / 'partial.mat'}'")
    with pytest.raises(SceneError, match=where + r": variable 'v' \(v\) is missing; the file "
                                                 r"holds \['Q11', 'Q12', 'V', 'u', 'x', 'y'\]"):
        load_scene(tmp_path / "partial.mat", r_g=0.5, convention="long_axis")
    with pytest.raises(SceneError, match=where + ": convention is neither a variable of the "
                                                 "file nor given as an option"):
        load_scene(tmp_path / "partial.mat", r_g=0.5, mapping={"v": "V"})
    with pytest.raises(SceneError, match=where + r": variable 'V' has 12 nodes of upward flow"):
        scipy.io.savemat(tmp_path / "partial.mat", {"x": x, "y": y, "u": u, "V": -v + 2 * v *
                                                    (np.arange(NX) > 0), "Q11": q11, "Q12": q12})
        load_scene(tmp_path / "partial.mat", r_g=0.5, convention="long_axis", mapping={"v": "V"})
    with pytest.raises(SceneError, match="mapping names unknown orientflow variables"):
        from_npz(tmp_path / "none.npz", mapping={"speed": "s"})
    with pytest.raises(SceneError, match="does not exist"):
        load_scene(tmp_path / "missing.mat")
    with pytest.raises(SceneError, match=r"unknown scene 'rice': give a packaged name"):
        load_scene("rice")


def rewrite(path, target, edit):
    """Copy the scene file at ``path`` to ``target`` and apply ``edit(h5 file)``."""
    target.write_bytes(Path(path).read_bytes())
    with h5py.File(target, "r+") as f:
        edit(f)
    return target


def replace(key, change):
    def edit(f):
        data = change(f[key][()])
        del f[key]
        f[key] = data
    return edit


def set_attr(key, value):
    def edit(f):
        f.attrs[key] = value
    return edit


def with_entry(value, index):
    def change(array):
        array = array.astype(float)
        array[index] = value
        return array
    return change


VALIDATION_CASES = {
    "missing dataset": (lambda f: f.__delitem__("v"),
                        "required dataset '/v' is missing"),
    "wrong shape": (replace("u", lambda a: a[:, :-1]),
                    r"dataset '/u' must have shape \(12, 9\), got \(12, 8\)"),
    "NaN": (replace("measurement", with_entry(np.nan, (3, 4, 0, 0))),
            r"dataset '/measurement' has 1 non-finite values \(NaN or inf\), the first at "
            r"index \(3, 4, 0, 0\)"),
    "infinite": (replace("u", with_entry(np.inf, (0, 0))),
                 "dataset '/u' has 1 non-finite values"),
    "non-symmetric tensor": (replace("A_inlet", with_entry(0.3, (2, 0, 1))),
                             "dataset '/A_inlet' must hold symmetric tensors, but 1 are not"),
    "non-trace-1 tensor": (replace("A_inlet", with_entry(0.9, (2, 2, 2))),
                           "dataset '/A_inlet' must hold tensors of trace 1, but 1 do not"),
    "measurement not traceless": (replace("measurement", with_entry(0.5, (1, 1, 1, 1))),
                                  r"dataset '/measurement' must hold tensors of trace 0 "
                                  r"\(Q11 = -Q22\)"),
    "upward flow": (replace("v", with_entry(-1.0, (7, 2))),
                    r"dataset '/v' has 1 nodes of upward flow .* the first at \(row, column\) "
                    r"\(7, 2\)"),
    "no flow": (replace("v", lambda a: np.zeros_like(a)),
                "dataset '/v' must be positive \\(downward\\) somewhere"),
    "non-monotonic grid": (replace("x", with_entry(0.0, 4)),
                           r"dataset '/x' must be strictly increasing \(monotonic\)"),
    "non-uniform grid": (replace("y", lambda a: a**1.1),
                         "dataset '/y' must be uniformly spaced"),
    "window outside the grid": (replace("window", lambda a: np.array([0, 13, 0, 9])),
                                r"dataset '/window' \(0, 13, 0, 9\) .* lies outside the 12 x 9"),
    "window not integers": (replace("window", lambda a: np.array([0.5, 5, 0, 9])),
                            r"dataset '/window' must hold 4 integers .* "
                            r"got \[0.5, 5.0, 0.0, 9.0\]"),
    "r_g outside (-1, 1)": (set_attr("r_g", 1.2),
                            r"attribute 'r_g' must be a number in \(-1, 1\), got 1.2"),
    "r_g missing": (lambda f: f.attrs.__delitem__("r_g"),
                    "required attribute 'r_g' \\(grain shape ratio\\) is missing"),
    "unknown convention": (set_attr("measurement_convention", "major"),
                           "attribute 'measurement_convention' must be one of"),
    "wrong units": (lambda f: f["u"].attrs.__setitem__("units", "m/s"),
                    "dataset '/u' has units 'm/s', expected 'mm/s'"),
    "bad JSON": (set_attr("provenance", "{not json"),
                 "attribute 'provenance' is not valid JSON"),
}


@pytest.mark.parametrize("case", VALIDATION_CASES)
def test_malformed_scene_files_are_refused_with_one_clear_message(small_file, tmp_path, case):
    edit, message = VALIDATION_CASES[case]
    path = rewrite(small_file, tmp_path / "bad.h5", edit)
    with pytest.raises(SceneError) as error:
        load_scene(path)
    text = str(error.value)
    assert text.startswith(f"scene file '{path}': ")
    assert re.search(message, text), text
    assert "\n" not in text


def test_whole_numbers_stored_as_doubles_are_accepted(small_file, tmp_path):
    """MATLAB's h5write stores integers as doubles and scalars as 1-element arrays."""
    def edit(f):
        replace("window", lambda a: a.astype(float))(f)
        f.attrs["r_g"] = np.array([-0.475])
    scene = load_scene(rewrite(small_file, tmp_path / "doubles.h5", edit))
    assert scene.window == (1, 10, 2, 8) and scene.r_g == -0.475


def test_unreadable_file_is_refused(tmp_path):
    (tmp_path / "junk.h5").write_text("not an HDF5 file")
    with pytest.raises(SceneError, match=r"scene file '.*junk.h5' cannot be read as HDF5"):
        load_scene(tmp_path / "junk.h5")


def test_cli_lists_packaged_scenes_as_synthetic(capsys):
    assert scenes_cli([]) == 0
    out = capsys.readouterr().out
    for name in of.scenes.PACKAGED_SCENES:
        assert f"{name}: SYNTHETIC" in out
    assert out.count("truth: SceneTruth") == len(of.scenes.io.ALL_PACKAGED_SCENES)
    assert "seed 201" in out
    assert out.count("round_trip lift of the measured first row") == len(
        of.scenes.io.ALL_PACKAGED_SCENES)
    assert scenes_cli(["list", "beads_3mm_10mm"]) == 0
    detail = capsys.readouterr().out
    assert '"truth"' in detail and "r_g = +0.0333" in detail
    assert scenes_cli(["list", "rice_11mm"]) == 2
    assert "unknown packaged scene(s) rice_11mm" in capsys.readouterr().err


def test_cli_convert_writes_nothing_for_a_refused_scene(tmp_path, capsys):
    x, y, u, v, q11, q12 = field_arrays()
    np.savez(tmp_path / "bad.npz", x=x, y=y, u=u, v=-v, Q11=q11, Q12=q12)
    out = tmp_path / "out.h5"
    status = scenes_cli(["convert", str(tmp_path / "bad.npz"), str(out), "--r-g", "0.6",
                         "--convention", "long_axis"])
    err = capsys.readouterr().err
    assert status == 2 and "nothing flows" in err and err.count("\n") == 1
    assert not out.exists() and list(tmp_path.iterdir()) == [tmp_path / "bad.npz"]


@pytest.mark.slow
def test_cli_convert_of_a_mat_file_as_documented(tmp_path):
    """The command of docs/scene-format.md, through the installed console script."""
    x, y, u, v, q11, q12 = field_arrays()
    scipy.io.savemat(tmp_path / "run42.mat", {"x": x, "y": y, "U": u, "V": v, "q_xx": q11,
                                              "q_xy": q12})
    script = Path(sys.executable).with_name("orientflow-scenes")
    run = subprocess.run(
        [str(script), "convert", "run42.mat", "run42.h5", "--r-g", "0.634", "--convention",
         "long_axis", "--map", "u=U", "--map", "v=V", "--map", "Q11=q_xx", "--map",
         "Q12=q_xy", "--window-matlab", "2", "11", "2", "8"],
        cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    scene = load_scene(tmp_path / "run42.h5")
    assert scene.window == (1, 11, 1, 8) and scene.name == "run42"
    np.testing.assert_array_equal(scene.measurement[..., 0, 1], q12)
    bad = subprocess.run([str(script), "check", "nowhere.h5"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    assert bad.stderr.strip() == ("orientflow-scenes: error: scene file 'nowhere.h5' does not "
                                  "exist or is not a file")


def test_scene_format_doc_examples_run(tmp_path, monkeypatch):
    """The h5py and from_arrays examples of docs/scene-format.md, run as a user would."""
    text = (ROOT / "docs" / "scene-format.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(blocks[0] + "\n" + blocks[1], "scene-format.md", "exec"), namespace)
    scene = load_scene(tmp_path / "my_scene.h5")
    assert scene.name == "my_rice_run" and scene.window == (2, 55, 5, 35)
    assert json.loads(json.dumps(scene.provenance))["inlet_lift"]["n_non_realisable"] == 0


def test_a_float32_scene_is_accepted_and_marched_like_its_float64_original(tmp_path):
    """Issue 24: a float32 inlet is within the loader's tolerance but not within the march's
    1e-8 (5851 of 6000 nodes were masked); float32 coordinates far from 0 are uniform only
    to their precision.  Accepted, repaired to within the march's tolerance, solved alike."""
    scene = of.kinematic_hopper(nx=16, ny=22, spacing=4.0, name="f64")
    path = tmp_path / "f32.h5"
    save_scene(scene, path)
    with h5py.File(path, "r+") as f:
        for key in ("x", "y", "u", "v", "A_inlet"):
            data = f[key][()].astype(np.float32) + np.float32(1000.0 if key == "x" else 0.0)
            del f[key]
            f[key] = data
    single = read_scene(path)
    assert not of.check_realisable(scene.A_inlet.astype(np.float32), tol=1e-8).ok
    assert of.check_realisable(single.A_inlet, tol=1e-8).ok
    np.testing.assert_array_equal(np.diff(single.x, 2), 0.0 * np.diff(single.x, 2))
    double, simple = (of.solve(s, of.Nadler(), on_failure="mask") for s in (scene, single))
    assert simple.diagnostics.n_masked == double.diagnostics.n_masked
    # float32 data: agreement to a few float32 roundings of order-1 values, not bit for bit.
    np.testing.assert_allclose(simple.A, double.A, atol=1e-5)


def test_scene_checks_name_the_unit_mistake():
    x, y, u, v, q11, q12 = field_arrays()
    for change, message in (
            ({"Q11": 7 * q11 + 3}, r"\|Q\|_F .* at most 1 .* degrees"),
            ({"v": v > 0}, "v must be numbers, got booleans"),
            ({"x": x * 1e-320}, "spacing of .* mm, outside .* are the coordinates in mm"),
            ({"v": v * 1e-310, "u": u * 1e-310}, "is the velocity in mm/s")):
        arrays = {"x": x, "y": y, "u": u, "v": v, "Q11": q11, "Q12": q12} | change
        with pytest.raises(SceneError, match=message):
            from_arrays(**arrays, r_g=0.5, convention="long_axis")
    with pytest.raises(SceneError, match="more than the 4000000 orientflow solves"):
        from_arrays(x, y, np.broadcast_to(0.0, (2001, 2000)), v, q11, q12, r_g=0.5,
                    convention="long_axis")


def test_metadata_that_cannot_be_written_is_refused_at_load():
    scene = of.kinematic_hopper(nx=9, ny=12, spacing=3.0, outlet_width=6.0)
    import dataclasses

    with pytest.raises(SceneError, match="provenance must hold only JSON values"):
        dataclasses.replace(scene, provenance={"when": object()})
    with pytest.raises(SceneError, match="grain must be a dict"):
        dataclasses.replace(scene, grain=["rice"])
    # What a file can hold is fine, whatever its text: NULs, surrogates, empty keys, big ints.
    dataclasses.replace(scene, provenance={"": "a\x00b", "big": 10**30, "s": "\udcff"})
