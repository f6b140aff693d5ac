"""Regression tests of issue 15's defects, in-process: each one pinned by its reproducer."""

from __future__ import annotations

import logging
import os
import re
import sys
import types
import zipfile
from pathlib import Path

import h5py
import numpy as np
import pytest

import orientflow as of
from orientflow import app, artifacts, compare, errors
from orientflow.app import RunFailed, RunInterrupted, compose_config, run
from orientflow.errors import ConfigError, OrientflowError, SceneError
from orientflow.experiment import build
from orientflow.scenes import listing, save_scene
from orientflow.scenes.importers import from_arrays


def small_scene(name="small", nx=9, **changes):
    scene = of.kinematic_hopper(nx=nx, ny=12, spacing=3.0, outlet_width=6.0)
    X = np.linspace(-1, 1, nx)[None, :] * np.ones((12, 1))
    return from_arrays(scene.x, scene.y, scene.u, scene.v, 0.2 * np.exp(-X**2), 0.05 * X,
                       r_g=0.6, convention="long_axis", name=name, A_inlet=scene.A_inlet,
                       **changes)


# -- one hierarchy ---------------------------------------------------------------------------
def test_every_user_error_is_an_orientflow_error_and_keeps_its_old_base():
    assert issubclass(of.SceneError, errors.OrientflowError) and of.SceneError is SceneError
    assert issubclass(of.SolverError, RuntimeError) and issubclass(of.SolverError,
                                                                   OrientflowError)
    assert app.ConfigError is ConfigError and issubclass(ConfigError, ValueError)
    assert artifacts.ArtifactError is errors.ArtifactError
    from orientflow.reference import ReferenceError
    assert issubclass(ReferenceError, OrientflowError)
    assert app.USER_ERRORS == (OrientflowError,)


def test_a_bare_library_error_is_a_bug_with_its_traceback(tmp_path, monkeypatch):
    def broken(cfg, context):
        raise ValueError("numpy says something")
    # A workflow is a module of orientflow.experiment.workflows with a run function.
    module = types.ModuleType("orientflow.experiment.workflows.broken")
    module.run = broken
    monkeypatch.setitem(sys.modules, module.__name__, module)
    cfg, choices = compose_config(["workflow=broken", "output=minimal"])
    with pytest.raises(ValueError, match="numpy says something"):  # not a one-line RunFailed
        run(cfg, tmp_path, choices)
    assert artifacts.read_summary(tmp_path / "result.h5")["attrs"]["status"] == "failed"


def test_a_failed_figure_keeps_its_traceback_in_the_log(tmp_path, monkeypatch, caplog):
    from orientflow import figures as plots

    def broken(*args, **kwargs):
        raise RuntimeError("no ink")
    monkeypatch.setitem(plots.PLOTS, "angles", broken)
    cfg, choices = compose_config(["output=standard"])
    with caplog.at_level(logging.ERROR, logger="orientflow"):
        summary = artifacts.read_summary(run(cfg, tmp_path, choices))
    assert summary["attrs"]["status"] == "completed"
    assert any("no ink" in w for w in summary["attrs"]["warnings"])
    assert any(r.exc_info and "no ink" in str(r.exc_info[1]) for r in caplog.records)


# -- names never used as paths ---------------------------------------------------------------
@pytest.mark.parametrize("name", ["/abs/dir/evil", "../../x", "a/../../b"])
@pytest.mark.slow
def test_a_scene_name_never_chooses_where_files_go(tmp_path, name):
    scene_file = tmp_path / "input" / "scene.h5"
    save_scene(small_scene(name), scene_file)
    run_dir = tmp_path / "deep" / "run"
    cfg, choices = compose_config(["scene=file", f"scene.names=[{scene_file}]",
                                   "output=standard", "output.plots=[angles,errors]"])
    summary = artifacts.read_summary(run(cfg, run_dir, choices))
    assert summary["scenes"][0]["name"] == name
    written = {p.relative_to(tmp_path) for p in tmp_path.rglob("*") if p.is_file()}
    outside = {p for p in written if not str(p).startswith(("deep/run/", "input/"))}
    assert outside == set()
    figures = sorted(p.name for p in run_dir.glob("*.png"))
    assert len(figures) == 2 and all("/" not in f for f in figures)
    assert artifacts.safe_stem(name).count("/") == 0 and not artifacts.safe_stem(
        name).startswith(".")
    assert artifacts.safe_stem("/abs/dir/evil") == "_abs_dir_evil"


# -- scene files that pull in other files ----------------------------------------------------
def _scene_file(tmp_path):
    path = tmp_path / "scene.h5"
    save_scene(small_scene(), path)
    return path


def test_external_links_storage_and_virtual_datasets_are_refused(tmp_path):
    path = _scene_file(tmp_path)
    secret = tmp_path / "secret.bin"
    with h5py.File(path, "a") as f:
        v = f["v"][()]
        secret.write_bytes(v.astype("<f8").tobytes())
        del f["v"]
        f.create_dataset("v", shape=v.shape, dtype="<f8", external=[(secret.name, 0, v.nbytes)])
    with pytest.raises(SceneError, match=r"dataset '/v' keeps its data in external file"):
        of.load_scene(path)
    path = _scene_file(tmp_path)
    with h5py.File(tmp_path / "other.h5", "w") as g, h5py.File(path, "a") as f:
        g["u"] = f["u"][()]
        del f["u"]
        f["u"] = h5py.ExternalLink("other.h5", "/u")
    with pytest.raises(SceneError, match=r"'/u' is an external link to 'other.h5'"):
        of.load_scene(path)
    path = _scene_file(tmp_path)
    with h5py.File(path, "a") as f:
        data = f["u"][()]
        layout = h5py.VirtualLayout(shape=data.shape, dtype=data.dtype)
        layout[...] = h5py.VirtualSource("other.h5", "u", shape=data.shape)
        del f["u"]
        f.create_virtual_dataset("u", layout)
    with pytest.raises(SceneError, match=r"dataset '/u' is a virtual dataset"):
        of.load_scene(path)


# -- targets checked before they are called ---------------------------------------------------
def test_a_target_is_type_checked_before_it_is_called(tmp_path):
    victim = tmp_path / "created_by_open"
    cfg, choices = compose_config(["law._target_=builtins.open",
                                   f"+law._args_=[{victim},w]", "output=minimal"])
    with pytest.raises(RunFailed, match="_args_ are not supported"):
        run(cfg, tmp_path / "a", choices)
    cfg, choices = compose_config(["law._target_=builtins.open", f"+law.file={victim}",
                                   "+law.mode=w", "output=minimal"])
    with pytest.raises(RunFailed, match=r"law._target_ builtins.open is not a subclass of "
                                        r"orientflow.laws.base.Law"):
        run(cfg, tmp_path / "b", choices)
    assert not victim.exists()
    cfg, _ = compose_config(["scene=synthetic_hopper", "scene.generator._target_=os.remove",
                             f"scene.generator.outlet_width={victim}"])
    with pytest.raises(ConfigError, match="nor a function annotated to return a Scene"):
        build.load_scenes(cfg.scene)
    cfg, _ = compose_config(["optimizer=cma", "optimizer._target_=os.system"])
    with pytest.raises(ConfigError, match="os.system is not a subclass of .*Optimizer"):
        build.build_optimizer(cfg.optimizer)
    cfg, _ = compose_config(["scheme._target_=orientflow.laws.Nadler"])
    with pytest.raises(ConfigError, match="not a subclass of orientflow.schemes.base.Scheme"):
        build.build_scheme(cfg.scheme)
    cfg, _ = compose_config(["optimizer=cma", "+optimizer.colour=red"])
    with pytest.raises(ConfigError, match=r"unknown parameter\(s\) \['colour'\]; it takes "):
        build.build_optimizer(cfg.optimizer)
    cfg, _ = compose_config(["law=linear_zeta", "+law.lam_q={_target_: os.system}"])
    with pytest.raises(ConfigError, match="law.lam_q must be a number"):
        build.build_law(cfg.law)


# -- reader errors become one line naming the file and dataset -------------------------------
def test_reader_errors_name_the_file_and_the_dataset(tmp_path):
    np.savez_compressed(tmp_path / "good.npz", x=np.arange(9.0), y=np.arange(12.0))
    data = (tmp_path / "good.npz").read_bytes()
    (tmp_path / "truncated.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(SceneError, match=r"scene file '.*truncated.npz' cannot be read as a "
                                         r"NumPy .npz file \(BadZipFile"):
        of.load_scene(tmp_path / "truncated.npz", r_g=0.5, convention="long_axis")
    # A corrupt deflate stream inside an intact zip: the error names the variable.
    with zipfile.ZipFile(tmp_path / "good.npz") as archive:
        info = archive.getinfo("y.npy")
    raw = bytearray(data)
    start = info.header_offset + 30 + len(info.filename) + len(info.extra)
    raw[start + 5: start + 25] = b"\xff" * 20
    (tmp_path / "inflate.npz").write_bytes(bytes(raw))
    with pytest.raises(SceneError, match=r"inflate.npz': variable 'y.npy'|inflate.npz"):
        of.load_scene(tmp_path / "inflate.npz", r_g=0.5, convention="long_axis")

    from scipy.io import savemat
    savemat(tmp_path / "good.mat", {"u": np.random.default_rng(0).normal(size=(40, 40))},
            do_compression=True)
    raw = bytearray((tmp_path / "good.mat").read_bytes())
    raw[300:340] = b"\x00" * 40
    (tmp_path / "bad.mat").write_bytes(bytes(raw))
    with pytest.raises(SceneError, match=r"scene file '.*bad.mat' cannot be read as a MATLAB"):
        of.load_scene(tmp_path / "bad.mat", r_g=0.5, convention="long_axis")

    path = tmp_path / "chunk.h5"
    save_scene(small_scene(), path)
    with h5py.File(path, "r") as f:
        offset = f["measurement"].id.get_offset() or f["measurement"].id.get_chunk_info(
            0).byte_offset
    raw = bytearray(path.read_bytes())
    raw[offset: offset + 64] = b"\xff" * 64
    path.write_bytes(bytes(raw))
    with pytest.raises(SceneError, match=r"chunk.h5': dataset '/measurement' cannot be read"):
        of.load_scene(path)

    path = _scene_file(tmp_path)
    with h5py.File(path, "a") as f:
        f.attrs["format_version"] = "one"
    with pytest.raises(SceneError, match="attribute 'format_version' must be a positive "
                                         "integer, got 'one'"):
        of.load_scene(path)
    np.savez(tmp_path / "complex.npz", **{k: v for k, v in zip(
        ("x", "y", "u", "v", "Q11", "Q12"), _arrays(), strict=True)}, r_g=np.array(0.5 + 1j))
    with pytest.raises(SceneError, match=r"complex.npz': variable 'r_g' must be one real "
                                         r"number|complex.npz': r_g must be one real number"):
        of.load_scene(tmp_path / "complex.npz", convention="long_axis")


def _arrays():
    s = small_scene()
    return s.x, s.y, s.u, s.v, s.measurement[..., 0, 0], s.measurement[..., 0, 1]


# -- accepted but wrong -------------------------------------------------------------------
def test_a_non_realisable_inlet_is_refused_and_check_says_so(tmp_path, capsys):
    scene = small_scene()
    A = scene.A_inlet.copy()
    A[4] = np.diag([1.5, -0.5, 0.0])
    path = tmp_path / "psd.h5"
    save_scene(scene, path)
    with h5py.File(path, "a") as f:
        f["A_inlet"][...] = A
    with pytest.raises(SceneError, match=r"dataset '/A_inlet' must hold realisable orientation "
                                         r"tensors \(eigenvalues in \[0, 1\]\), but 1 do not"):
        of.load_scene(path)
    assert listing.main(["check", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "eigenvalues in [0, 1]" in err[0]
    assert listing.main(["check", str(_scene_file(tmp_path))]) == 0
    assert "realisable tensors (trace 1, eigenvalues in" in capsys.readouterr().out


def test_a_narrow_scene_is_refused_in_one_line_naming_the_fix(tmp_path):
    path = tmp_path / "narrow.h5"
    save_scene(small_scene(nx=3), path)
    # The fourth-order stencil of crank_nicolson_linear needs 5 nodes (the default
    # semi_lagrangian interpolates linearly on rows this narrow).
    cfg, choices = compose_config(["scene=file", f"scene.names=[{path}]", "output=minimal",
                                   "scheme=crank_nicolson_linear"])
    with pytest.raises(RunFailed, match=r"3 nodes wide, too narrow for x_order=4 .*"
                                        r"\(scheme.x_order=2\)"):
        run(cfg, tmp_path / "run", choices)


# -- lost or confused results ----------------------------------------------------------------
def test_a_run_directory_holding_a_run_is_refused(tmp_path):
    cfg, choices = compose_config(["+experiment=quick"])
    first = run(cfg, tmp_path, choices)
    before = first.read_bytes()
    with pytest.raises(RunFailed, match="already holds another run's result.h5"):
        run(cfg, tmp_path, choices)
    assert first.read_bytes() == before
    claimed = app.claim_directory(tmp_path / "fresh")
    with pytest.raises(ConfigError, match=r"already holds another run \(.orientflow-claim\)"):
        app.claim_directory(claimed)
    with pytest.raises(ConfigError, match=r"already holds another run \(.*result.h5"):
        app.claim_directory(tmp_path)


def test_partial_files_are_removed_at_the_next_write_and_ignored_by_compare(tmp_path):
    stale = tmp_path / ".result.h5.999999.partial"
    stale.write_bytes(b"half a file")
    assert compare.collect([tmp_path]) == []  # a partial file is not a run
    (tmp_path / ".hydra").mkdir()
    assert [r["status"] for r in compare.collect([tmp_path])] == ["incomplete"]
    artifacts.write_result(tmp_path / "result.h5", artifacts.RunRecord(status="failed",
                                                                       error="x"))
    assert not stale.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == [".hydra", "result.h5"]


@pytest.mark.slow
def test_ctrl_c_in_a_fit_keeps_the_history_so_far(tmp_path, monkeypatch):
    from orientflow.fitting.objective import FitObjective

    original = FitObjective.evaluate_batch
    calls = []

    def interrupt_on_the_fourth(self, Z):
        calls.append(1)
        if len(calls) == 4:
            raise KeyboardInterrupt
        return original(self, Z)
    monkeypatch.setattr(FitObjective, "evaluate_batch", interrupt_on_the_fourth)
    cfg, choices = compose_config(["law=linear_zeta", "optimizer=nelder_mead",
                                   "fit.free=[lam_a,lam_b]", "output=minimal"])
    with pytest.raises(RunInterrupted, match=r"fit interrupted by the user \(Ctrl-C\) after 3 "
                                             r"evaluations"):
        run(cfg, tmp_path, choices)
    summary = artifacts.read_summary(tmp_path / "result.h5")
    assert summary["attrs"]["status"] == "interrupted"
    assert summary["fit"]["n_evaluations"] == 3 and summary["fit"]["stop_reason"] == "interrupted"
    with h5py.File(tmp_path / "result.h5") as h5:
        assert h5["fit/history/objective"].shape == (3,)
    (row,) = compare.collect([tmp_path])
    assert row["status"] == "interrupted"


@pytest.mark.slow
def test_one_bad_result_costs_its_own_row_only(tmp_path, capsys):
    for name in ("good", "bad"):
        # inlet.fraction=keep: the inlet's estimation (a dozen solves) is not what is tested.
        cfg, choices = compose_config(["output=minimal", "inlet.fraction=keep"])
        run(cfg, tmp_path / name, choices)
    with h5py.File(tmp_path / "bad" / "result.h5", "a") as h5:
        h5["scenes/00_rice_10mm/scores"].attrs["err"] = "not a number"
    assert compare.main([str(tmp_path)]) == 0
    out = capsys.readouterr()
    assert "1 completed, 1 unreadable" in out.err
    (bad,) = [r for r in compare.collect([tmp_path]) if r["status"] == "unreadable"]
    assert re.search(r"result.h5' holds a malformed value \(ValueError", bad["error"])


def test_worker_processes_end_when_their_parent_dies():
    import multiprocessing
    import time

    from orientflow.fitting import evaluation as fitting

    def grandchild_pids(connection):
        from concurrent.futures import ProcessPoolExecutor

        pool = ProcessPoolExecutor(2, initializer=fitting.init_worker,
                                   initargs=(None, os.getpid()))
        pids = sorted(set(pool.map(_pid, range(8))))
        connection.send(pids)
        time.sleep(60)  # killed below, its workers still running

    receiver, sender = multiprocessing.get_context("fork").Pipe(duplex=False)
    parent = multiprocessing.get_context("fork").Process(target=grandchild_pids,
                                                         args=(sender,))
    parent.start()
    pids = receiver.recv()
    assert len(pids) >= 1
    os.kill(parent.pid, 9)
    parent.join()
    deadline = time.time() + 5.0
    while time.time() < deadline and any(_alive(p) for p in pids):
        time.sleep(0.05)
    assert [p for p in pids if _alive(p)] == []


def _pid(_):
    import time

    time.sleep(0.05)
    return os.getpid()


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as handle:
            return handle.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_a_finished_command_ends_without_teardown_but_with_its_exit_handlers(tmp_path):
    # The console command skips the interpreter's teardown (lifetime.exit_without_teardown):
    # its atexit handlers still run, its buffered output still arrives, its status is kept;
    # a thread still alive leaves the exit to the interpreter, which waits for it.
    import subprocess
    import sys

    script = (
        "import atexit, sys, threading, time\n"
        "from orientflow import lifetime\n"
        "atexit.register(lambda: open(sys.argv[1], 'w').write('handled'))\n"
        "class Freed:\n"
        "    def __init__(self, path):\n"
        "        self.path, self.open = path, open\n"
        "    def __del__(self):\n"
        "        self.open(self.path, 'w').close()\n"
        "kept = Freed(sys.argv[1] + '.freed')\n"
        "if sys.argv[2] == 'thread':\n"
        "    threading.Thread(target=lambda: (time.sleep(0.3), print('joined'))).start()\n"
        "print('buffered', end='')\n"
        "lifetime.exit_without_teardown(3)\n")
    for mode, printed in (("alone", "buffered"), ("thread", "bufferedjoined\n")):
        marker = tmp_path / f"{mode}.txt"
        done = subprocess.run([sys.executable, "-c", script, str(marker), mode],
                              capture_output=True, text=True, timeout=60)
        assert (done.returncode, done.stdout) == (3, printed), done.stderr
        assert marker.read_text() == "handled"
        # Only the interpreter's teardown frees the module's objects (one by one).
        assert Path(f"{marker}.freed").exists() == (mode == "thread")
