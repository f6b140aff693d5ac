"""result.h5: round trip at each output level, failed runs, atomic writes, foreign files."""

from __future__ import annotations

import dataclasses
import errno
import json
import os
import re
from pathlib import Path

import h5py
import numpy as np
import pytest

import orientflow
from orientflow import artifacts
from orientflow.artifacts import ArtifactError, RunRecord
from orientflow.experiment.run import SceneRecord
from orientflow.projections import project_2d, traceless_form


@pytest.fixture(scope="module")
def measured_scene_record():
    """A small analytic hopper 'measured' with its own Nadler solution: scores are 0."""
    scene = orientflow.kinematic_hopper(nx=30, ny=40, spacing=4.4, name="small_hopper")
    truth = orientflow.solve(scene, orientflow.Nadler(), "implicit", on_failure="mask")
    scene = dataclasses.replace(scene, measurement=traceless_form(project_2d(truth.A)),
                                window=(2, 38, 5, 25))
    solution = orientflow.solve(scene, orientflow.Nadler(), "implicit", on_failure="mask")
    return SceneRecord(scene=scene, solution=solution,
                       scores=orientflow.score(solution, scene), timings={"solve_s": 0.25})


def _record(scene_record, level, **extra):
    return RunRecord(status="completed", config_yaml="law:\n  _target_: x\n",
                     metadata={"choice_law": "nadler", "workflow": "solve_and_score"},
                     scenes=[scene_record], law=orientflow.Nadler(), output_level=level,
                     timings={"total_s": 1.5}, **extra)


@pytest.mark.parametrize("level", ["scalars", "maps", "fields"])
def test_round_trip_at_each_output_level(tmp_path, measured_scene_record, level):
    path = artifacts.write_result(tmp_path / "result.h5", _record(measured_scene_record, level))
    summary = artifacts.read_summary(path)
    attrs = summary["attrs"]
    assert attrs["schema"] == "orientflow.result" and attrs["schema_version"] == 1
    assert attrs["status"] == "completed" and attrs["output_level"] == level
    assert attrs["orientflow_version"] == orientflow.__version__
    assert re.fullmatch(r"[0-9a-f]{40}|unknown", attrs["git_commit"])
    assert attrs["choice_law"] == "nadler"
    assert summary["timings"] == {"total_s": 1.5}
    (scene,) = summary["scenes"]
    assert scene["name"] == "small_hopper" and scene["window"] == [2, 38, 5, 25]
    assert scene["provenance"]["generator"] == "orientflow.kinematic_hopper"
    assert scene["provenance"]["inlet_eigenvalues"] == [0.6, 0.25, 0.15]
    # Scored against its own solution: both scores vanish.
    assert scene["scores"]["err"] == pytest.approx(0.0, abs=1e-9)
    assert scene["scores"]["e_a"] == pytest.approx(0.0, abs=1e-12)
    assert scene["scores"]["n_nodes"] == measured_scene_record.scores.n_nodes > 500
    assert scene["timings"] == {"solve_s": 0.25}
    assert scene["diagnostics"]["newton_failures"] == 0
    arrays = artifacts.read_arrays(path, "small_hopper")
    if level == "scalars":
        assert arrays == {}
        return
    expected_maps = {"theta_model", "zeta_model", "valid", "theta_measured", "zeta_measured",
                     "err_map", "e_a_map", "scored"}
    assert expected_maps <= set(arrays)
    np.testing.assert_array_equal(arrays["scored"], measured_scene_record.scores.scored)
    np.testing.assert_allclose(arrays["theta_model"], arrays["theta_measured"], atol=1e-9)
    if level == "fields":
        np.testing.assert_array_equal(arrays["A"], measured_scene_record.solution.A)
        with h5py.File(path) as h5:
            assert h5["scenes/00_small_hopper/fields/x"].attrs["unit"] == "mm"
    else:
        assert "A" not in arrays


def test_failed_run_is_recorded_as_failed(tmp_path):
    record = RunRecord(status="failed", error="scene 'x.h5' cannot be loaded: no such file",
                       error_type="ConfigError")
    summary = artifacts.read_summary(artifacts.write_result(tmp_path / "result.h5", record))
    assert summary["attrs"]["status"] == "failed"
    assert summary["attrs"]["error"] == "scene 'x.h5' cannot be loaded: no such file"
    assert summary["scenes"] == [] and summary["law"] is None and summary["fit"] is None


def test_a_crash_while_writing_leaves_no_result(tmp_path, measured_scene_record):
    broken = dataclasses.replace(measured_scene_record, solution=object())
    with pytest.raises(AttributeError):
        artifacts.write_result(tmp_path / "result.h5", _record(broken, "maps"))
    assert list(tmp_path.iterdir()) == []


def test_a_previous_result_survives_a_crashed_rewrite(tmp_path, measured_scene_record):
    path = artifacts.write_result(tmp_path / "result.h5",
                                  _record(measured_scene_record, "scalars"))
    broken = dataclasses.replace(measured_scene_record, solution=object())
    with pytest.raises(AttributeError):
        artifacts.write_result(path, _record(broken, "maps"))
    assert artifacts.read_summary(path)["attrs"]["output_level"] == "scalars"
    assert [p.name for p in tmp_path.iterdir()] == ["result.h5"]


def test_foreign_and_broken_files_raise_artifact_error(tmp_path):
    with h5py.File(tmp_path / "other.h5", "w") as h5:
        h5.attrs["schema"] = "someone.else"
    with pytest.raises(ArtifactError, match="is not an orientflow result"):
        artifacts.read_summary(tmp_path / "other.h5")
    (tmp_path / "junk.h5").write_bytes(b"\x00" * 64)
    with pytest.raises(ArtifactError, match="cannot be read"):
        artifacts.read_summary(tmp_path / "junk.h5")


def test_unknown_output_level_is_refused(tmp_path, measured_scene_record):
    with pytest.raises(ValueError, match="output level must be one of"):
        artifacts.write_result(tmp_path / "r.h5", _record(measured_scene_record, "everything"))


def test_git_commit_only_for_the_top_of_a_work_tree(tmp_path):
    import shutil
    import subprocess

    if shutil.which("git") is None:
        pytest.skip("git is not installed")

    def git(*args):
        subprocess.run(["git", "-C", str(tmp_path), "-c", "user.name=t", "-c",
                        "user.email=t@example.org", *args], check=True, capture_output=True)

    git("init", "-q")
    assert artifacts.git_commit(tmp_path) == ("unknown", None)  # no commit yet
    (tmp_path / "tracked.txt").write_text("a")
    git("add", "tracked.txt")
    git("commit", "-q", "-m", "first")
    commit, dirty = artifacts.git_commit(tmp_path)
    assert re.fullmatch(r"[0-9a-f]{40}", commit) and dirty is False
    (tmp_path / "tracked.txt").write_text("b")
    assert artifacts.git_commit(tmp_path) == (commit, True)
    # A package installed somewhere inside another repository reports no commit.
    (tmp_path / "venv" / "site-packages").mkdir(parents=True)
    assert artifacts.git_commit(tmp_path / "venv" / "site-packages") == ("unknown", None)


def test_read_arrays_finds_scenes_by_name_or_index(tmp_path, measured_scene_record):
    odd = dataclasses.replace(measured_scene_record,
                              scene=dataclasses.replace(measured_scene_record.scene,
                                                        name="run/7"))
    record = _record(measured_scene_record, "maps")
    record.scenes.append(odd)
    path = artifacts.write_result(tmp_path / "result.h5", record)
    assert [s["name"] for s in artifacts.read_summary(path)["scenes"]] == ["small_hopper",
                                                                           "run/7"]
    by_name = artifacts.read_arrays(path, "run/7", ["zeta_model"])
    by_index = artifacts.read_arrays(path, 1, ["zeta_model"])
    np.testing.assert_array_equal(by_name["zeta_model"], by_index["zeta_model"])
    with pytest.raises(ArtifactError, match="has no scene 'nope'"):
        artifacts.read_arrays(path, "nope")


# -- issue 24: hostile metadata, failed writes, the checkpoint after a fit ------------------
HOSTILE_PROVENANCE = {"source": "a\x00b", "file": "caf\udce9.npz", "": "empty key",
                      "big": 10**30, "nested": {"deep": [1, 10**30, "x\x00"]}, "n": 3}


def test_hostile_metadata_is_written_and_every_value_read_back(tmp_path,
                                                               measured_scene_record):
    scene = dataclasses.replace(measured_scene_record.scene, provenance=HOSTILE_PROVENANCE,
                                grain={"material": "\udcff", "": 1})
    record = _record(dataclasses.replace(measured_scene_record, scene=scene), "scalars")
    record.metadata.update({"choice_law": "nad\x00ler", "huge": -(10**40)})
    summary = artifacts.read_summary(artifacts.write_result(tmp_path / "result.h5", record))
    # The provenance's JSON keeps every value exactly (NULs and surrogates as escapes).
    assert summary["scenes"][0]["provenance"] == HOSTILE_PROVENANCE
    assert summary["attrs"]["choice_law"] == "nad\\x00ler"
    assert summary["attrs"]["huge"] == str(-(10**40))
    assert summary["scenes"][0]["grain"] == {"material": "\\udcff", "(empty)": 1}
    with h5py.File(tmp_path / "result.h5") as h5:
        attrs = h5["scenes/00_small_hopper/provenance"].attrs
        assert attrs["big"] == str(10**30) and attrs["(empty)"] == "empty key"


def test_json_attributes_round_trip_whatever_they_hold():
    value = {(1, 2): {3, 1}, "a": np.arange(3), "b": [np.float32(0.5), None, "\x00"]}
    assert json.loads(artifacts.to_json(value)) == {"[1, 2]": [1, 3], "a": [0, 1, 2],
                                                    "b": [0.5, None, "\x00"]}
    assert artifacts.to_json(value).isascii()


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EFBIG, errno.EROFS, errno.EACCES])
def test_a_failed_write_is_one_error_naming_path_and_cause(tmp_path, monkeypatch,
                                                           measured_scene_record, code):
    def refuse(handle, data):
        raise OSError(code, os.strerror(code))

    monkeypatch.setattr(os, "write", refuse)
    with pytest.raises(artifacts.ResultWriteError) as caught:
        artifacts.write_result(tmp_path / "result.h5", _record(measured_scene_record, "maps"))
    assert str(caught.value) == (f"cannot write {str(tmp_path / 'result.h5')!r}: "
                                 f"{os.strerror(code)} ({errno.errorcode[code]})")
    assert caught.value.errno == code and list(tmp_path.iterdir()) == []


def test_the_failure_record_goes_where_it_can(tmp_path, monkeypatch, capsys):
    entry = {"error": "cannot write 'x': No space left on device (ENOSPC)"}
    written = artifacts.write_failure_record(tmp_path, entry)
    assert written == str(tmp_path / artifacts.FAILURE_NAME)
    assert artifacts.read_failure_record(tmp_path)["error"] == entry["error"]
    (tmp_path / artifacts.FAILURE_NAME).unlink()

    def no_new_file(path, data):
        raise artifacts.write_error(path, OSError(errno.ENOSPC, "No space left on device"))

    monkeypatch.setattr(artifacts.files, "write_bytes_atomically", no_new_file)
    (tmp_path / artifacts.CLAIM_NAME).write_text("pid 1 started now\n")
    assert artifacts.write_failure_record(tmp_path, entry) == str(tmp_path /
                                                                  artifacts.CLAIM_NAME)
    record = artifacts.read_failure_record(tmp_path)
    assert record["status"] == "failed" and record["error"] == entry["error"]
    (tmp_path / artifacts.CLAIM_NAME).unlink()
    assert artifacts.write_failure_record(tmp_path, entry) == "stderr"
    assert "No space left on device" in capsys.readouterr().err
    assert artifacts.read_failure_record(tmp_path) is None


def test_a_run_that_cannot_write_its_result_fails_in_one_sentence(tmp_path, monkeypatch):
    from orientflow import app, compare

    real = artifacts.write_bytes_atomically

    def full_disk(path, data):
        if Path(path).name == artifacts.RESULT_NAME:
            raise artifacts.write_error(path, OSError(errno.ENOSPC, "No space left on device"))
        return real(path, data)

    monkeypatch.setattr(artifacts.files, "write_bytes_atomically", full_disk)
    cfg, choices = app.compose_config(["+experiment=quick"])
    with pytest.raises(app.RunFailed, match=r"cannot write '.*result.h5': No space left on "
                                            r"device \(ENOSPC\)$"):
        app.run(cfg, tmp_path, choices)
    assert not (tmp_path / artifacts.RESULT_NAME).exists()
    (row,) = compare.rows_of_run(tmp_path)
    assert row["status"] == "failed" and "No space left on device" in row["error"]


@pytest.fixture(scope="module")
def tiny_fit_config(tmp_path_factory):
    """A 3-evaluation fit of lam_a on a 16 x 22 hopper measured with its own Nadler
    solution (about 2 s of CPU; the packaged 78 x 100 scene takes tens of seconds)."""
    from orientflow import app
    from orientflow.scenes.io import save_scene

    scene = orientflow.kinematic_hopper(nx=16, ny=22, spacing=8.0, name="tiny_hopper")
    truth = orientflow.solve(scene, orientflow.Nadler(), "implicit", on_failure="mask")
    scene = dataclasses.replace(scene, measurement=traceless_form(project_2d(truth.A)))
    path = save_scene(scene, tmp_path_factory.mktemp("scene") / "tiny_hopper.h5")
    return app.compose_config(["scene=file", f"scene.names=[{path}]", "law=linear_zeta",
                               "optimizer=nelder_mead", "optimizer.budget=3",
                               "fit.free=[lam_a]", "output=minimal"])


def test_the_fit_is_written_before_the_checks_and_survives_their_failure(tmp_path,
                                                                         monkeypatch,
                                                                         tiny_fit_config):
    """Issue 21.6: a failure after the fit (here the model-comparison table of the
    uncertainty report, where the README's fit once died of a ZeroDivisionError) is a
    warning; the run completes with its fit."""
    from orientflow import app
    from orientflow import uncertainty_report as run_module

    seen = {}

    def broken_rows(entries):
        seen.update(artifacts.read_summary(tmp_path / artifacts.RESULT_NAME))
        raise ZeroDivisionError("float division by zero")

    monkeypatch.setattr(run_module, "model_rows", broken_rows)
    cfg, choices = tiny_fit_config
    summary = artifacts.read_summary(app.run(cfg, tmp_path, choices))
    # The checkpoint, read while the checks ran: the fit is already safe.
    assert seen["attrs"]["status"] == artifacts.STATUS_CHECKPOINT
    assert seen["fit"]["n_evaluations"] == 3
    assert summary["attrs"]["status"] == "completed" and summary["scenes"][0]["scores"]
    assert summary["fit"]["best_parameters"] == seen["fit"]["best_parameters"]
    assert any("report after the fit failed (ZeroDivisionError: float division by zero)" in w
               for w in summary["attrs"]["warnings"])


def test_a_failure_after_the_fit_keeps_the_fit_in_the_failed_result(tmp_path, monkeypatch,
                                                                    tiny_fit_config):
    from orientflow import app
    from orientflow.experiment.workflows import solve_and_score

    def broken_solve(*args, **kwargs):
        raise RuntimeError("solve after the fit broke")

    monkeypatch.setattr(solve_and_score, "solve_scenes", broken_solve)
    cfg, choices = tiny_fit_config
    with pytest.raises(RuntimeError, match="solve after the fit broke"):
        app.run(cfg, tmp_path, choices)
    summary = artifacts.read_summary(tmp_path / artifacts.RESULT_NAME)
    assert summary["attrs"]["status"] == "failed" and summary["fit"]["n_evaluations"] == 3


def test_a_directory_made_read_only_after_the_fit_fails_in_one_sentence(
        tmp_path, monkeypatch, capsys, tiny_fit_config):
    """EROFS from the checkpoint on: no file can be written, so the failure record goes to
    stderr and the run ends with one sentence (RunFailed, exit status 1 from the CLI)."""
    from orientflow import app

    def read_only(path, data):
        raise artifacts.write_error(path, OSError(errno.EROFS, "Read-only file system"))

    monkeypatch.setattr(artifacts.files, "write_bytes_atomically", read_only)
    cfg, choices = tiny_fit_config
    with pytest.raises(app.RunFailed, match=r"^orientflow: cannot write '.*result.h5': "
                                            r"Read-only file system \(EROFS\)$"):
        app.run(cfg, tmp_path, choices)
    assert "failure record (could not be written in" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_a_long_list_of_failed_rows_is_written(tmp_path, measured_scene_record):
    """HDF5 refuses a numeric attribute over 64 kB: 10000 failed rows go in as JSON text."""
    solution = dataclasses.replace(measured_scene_record.solution)
    solution.diagnostics = dataclasses.replace(solution.diagnostics,
                                               failed_rows=list(range(10000)))
    record = _record(dataclasses.replace(measured_scene_record, solution=solution), "scalars")
    summary = artifacts.read_summary(artifacts.write_result(tmp_path / "result.h5", record))
    assert summary["scenes"][0]["diagnostics"]["failed_rows"] == list(range(10000))


def test_compare_lists_a_checkpoint_as_incomplete_or_failed(tmp_path):
    from orientflow import compare

    record = RunRecord(status=artifacts.STATUS_CHECKPOINT, law=orientflow.Nadler())
    artifacts.write_result(tmp_path / artifacts.RESULT_NAME, record)
    (row,) = compare.rows_of_run(tmp_path)
    assert row["status"] == "incomplete" and "stopped after its fit" in row["error"]
    artifacts.write_failure_record(tmp_path, {"error": "cannot write 'r': disk full"})
    (row,) = compare.rows_of_run(tmp_path)
    assert row["status"] == "failed" and row["error"] == "cannot write 'r': disk full"
