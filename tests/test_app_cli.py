"""The command line in a temporary directory: default run, override run, a 4-job multirun on
the joblib launcher, the plugin law by name, bad input, and orientflow-compare over all of
their outputs.  The commands run once (module fixture); each test checks one.

Most commands call ``main`` in this process (tests/inprocess.py: same arguments, exit status
and output, without an interpreter start and the imports per command); real processes stay
where only they show it: the joblib sweep (its workers are processes the launcher starts)
and two runs started together, one of them the console script and the other the module form
``python -m orientflow``."""

from __future__ import annotations

import csv
import re
import subprocess
import sys
from pathlib import Path

import h5py
import inprocess
import pytest

from orientflow import compare

# Every test reads the outputs of ten orientflow runs (three of them processes).
pytestmark = pytest.mark.slow

BIN = Path(sys.executable).parent
RUN_DIR = re.compile(r"^\d{2}-\d{2}-\d{2}\.\d{6}_(?P<scene>[^_]+_\d+mm)_(?P<law>.+)_"
                     r"(?P<scheme>semi_lagrangian|crank_nicolson)$")

# inlet.fraction=keep where the inlet's estimate is not what a test checks (the default run
# keeps it): the estimate is about a dozen solves per run and half of the multirun's CPU.
COMMANDS = {
    "default": [],
    "override": ["law=linear_zeta", "scheme=crank_nicolson", "output=minimal",
                 "inlet.fraction=keep"],
    "multirun": ["-m", "scene=rice_10mm,lentil_10mm", "law=nadler,linear_zeta",
                 "output=minimal", "inlet.fraction=keep", "hydra/launcher=joblib",
                 "hydra.launcher.n_jobs=2"],
    "plugin": ["law=saturating_zeta", "output=minimal", "inlet.fraction=keep"],
    "out_of_bounds": ["law=linear_zeta", "law.lam_a=99", "output=minimal"],
    "unknown_law": ["law=no_such_law"],
    "unreadable_scene": ["scene=file", "scene.names=[broken.h5]", "output=minimal"],
    "unwritable": ["hydra.run.dir=a_file/run", "output=minimal"],
}


# A guard against a hung command, not a time limit: under load (the suite's two workers, other
# jobs on the machine) the joblib sweep, whose workers each import orientflow and load the
# compiled kernels, took over 120 s of wall time, and a timeout here fails the whole module.
TIMEOUT_S = 900


def _console_script():
    executable = BIN / "orientflow"
    assert executable.exists(), f"{executable} missing: run `bash tasks.sh setup`"
    return [str(executable)]


def _orientflow(args, cwd, name=""):
    if name != "multirun":
        return inprocess.orientflow(args, cwd)
    return subprocess.run([*_console_script(), *args], cwd=cwd, capture_output=True,
                          text=True, timeout=TIMEOUT_S)


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    cwd = tmp_path_factory.mktemp("cli")
    (cwd / "broken.h5").write_bytes(b"this is not HDF5")
    (cwd / "a_file").write_text("a file where the run directory should go")
    done = {}
    for name, args in COMMANDS.items():
        before = set((cwd / "outputs").rglob("result.h5")) if (cwd / "outputs").exists() else set()
        result = _orientflow(args, cwd, name)
        after = set((cwd / "outputs").rglob("result.h5")) if (cwd / "outputs").exists() else set()
        done[name] = (result, sorted(after - before))
    # Two runs started together must not share a directory; the second is the module form,
    # which must work as well as the console script (each a process: an interpreter start
    # and the imports, about 2.5 s of CPU, so the module form has no run of its own).
    together = [subprocess.Popen([*command, "+experiment=quick"], cwd=cwd,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
                for command in (_console_script(), [sys.executable, "-m", "orientflow"])]
    done["together"] = [p.wait(timeout=TIMEOUT_S) for p in together]
    return cwd, done


def _status(path):
    with h5py.File(path) as h5:
        return h5.attrs["status"], h5.attrs["error"]


def test_default_run_writes_its_directory(workspace):
    cwd, done = workspace
    result, (path,) = done["default"]
    assert result.returncode == 0, result.stderr
    match = RUN_DIR.match(path.parent.name)
    assert match and match["scene"] == "rice_10mm" and match["law"] == "nadler"
    assert match["scheme"] == "semi_lagrangian"
    assert path.parent.parent.parent == cwd / "outputs"
    assert {p.name for p in path.parent.iterdir()} >= {
        "result.h5", "orientflow.log", ".hydra", "rice_10mm_angles.png"}
    assert (path.parent / ".hydra" / "config.yaml").exists()
    assert "rice_10mm: solved" in (path.parent / "orientflow.log").read_text()
    assert _status(path) == ("completed", "")


def test_override_run_lands_in_its_own_directory(workspace):
    _, done = workspace
    result, (path,) = done["override"]
    assert result.returncode == 0, result.stderr
    # Named by what differs: the choices, then the other overrides in short form.
    assert path.parent.name.endswith(
        "_rice_10mm_linear_zeta_crank_nicolson_output=minimal+fraction=keep")
    assert path.parent != done["default"][1][0].parent


def test_multirun_puts_four_jobs_in_one_sweep_directory(workspace):
    _, done = workspace
    result, paths = done["multirun"]
    assert result.returncode == 0, result.stderr
    assert "Joblib" in result.stdout + result.stderr
    assert len({p.parent.parent for p in paths}) == 1
    assert paths[0].parent.parent.name.endswith(
        "_multirun_scene=rice_10mm,lentil_10mm+law=nadler,linear_zeta+output=minimal"
        "+fraction=keep")
    assert sorted(p.parent.name for p in paths) == [
        f"{k}_{scene}_{law}_semi_lagrangian_output=minimal+fraction=keep"
        for k, (scene, law) in enumerate(
            [("rice_10mm", "nadler"), ("rice_10mm", "linear_zeta"),
             ("lentil_10mm", "nadler"), ("lentil_10mm", "linear_zeta")])]
    assert all(_status(p)[0] == "completed" for p in paths)


def test_plugin_law_is_selected_by_name(workspace):
    _, done = workspace
    result, (path,) = done["plugin"]
    assert result.returncode == 0, result.stderr
    with h5py.File(path) as h5:
        assert h5["law"].attrs["class"] == "orientflow_saturating_law.law.SaturatingZeta"


def test_out_of_bounds_parameter_fails_clearly(workspace):
    _, done = workspace
    result, (path,) = done["out_of_bounds"]
    assert result.returncode == 1
    assert "parameter lam_a=99.0 is outside its bounds [-5.0, 5.0]" in result.stderr
    assert "Traceback" not in result.stderr
    status, error = _status(path)
    assert status == "failed" and "lam_a=99.0" in error


def test_unknown_law_fails_before_any_run_directory(workspace):
    _, done = workspace
    result, paths = done["unknown_law"]
    assert result.returncode == 1
    assert "Could not find 'law/no_such_law'" in result.stderr
    assert "nadler" in result.stderr  # Hydra lists the available options
    assert paths == []


def test_unreadable_scene_file_fails_clearly(workspace):
    _, done = workspace
    result, (path,) = done["unreadable_scene"]
    assert result.returncode == 1
    assert "scene 'broken.h5' cannot be loaded" in result.stderr
    assert "Traceback" not in result.stderr
    assert _status(path)[0] == "failed"


def test_unwritable_output_directory_fails_clearly(workspace):
    cwd, done = workspace
    result, paths = done["unwritable"]
    assert result.returncode == 1
    assert result.stderr.strip().splitlines() == [
        "orientflow: output directory 'a_file/run' is not writable (Not a directory); set "
        "hydra.run.dir (or hydra.sweep.dir) to a writable place"]
    assert paths == []


def test_compare_lists_every_run_with_its_status(workspace, monkeypatch, capsys):
    cwd, _ = workspace
    (cwd / "outputs" / "killed" / ".hydra").mkdir(parents=True)
    monkeypatch.chdir(cwd)
    # The entry point of orientflow-compare, in this process (tests/test_reliability_cli.py's
    # kill test runs the console script).
    assert compare.main(["outputs", "--csv", "runs.csv", "--markdown", "runs.md",
                         "--figure", "runs.png"]) == 0
    result = capsys.readouterr()
    with open(cwd / "runs.csv") as handle:
        rows = list(csv.DictReader(handle))
    table = sorted((r["scene"], r["law"], r["scheme"], r["status"]) for r in rows)
    assert table == sorted([
        ("rice_10mm", "nadler", "semi_lagrangian", "completed"),
        ("rice_10mm", "linear_zeta", "crank_nicolson", "completed"),
        ("rice_10mm", "nadler", "semi_lagrangian", "completed"),
        ("rice_10mm", "linear_zeta", "semi_lagrangian", "completed"),
        ("lentil_10mm", "nadler", "semi_lagrangian", "completed"),
        ("lentil_10mm", "linear_zeta", "semi_lagrangian", "completed"),
        ("rice_10mm", "saturating_zeta", "semi_lagrangian", "completed"),
        ("rice_10mm", "linear_zeta", "semi_lagrangian", "failed"),
        ("broken", "nadler", "semi_lagrangian", "failed"),
        ("", "", "", "incomplete"),
        ("kinematic_hopper_W0-10mm_B-2mm", "nadler", "semi_lagrangian", "completed"),
        ("kinematic_hopper_W0-10mm_B-2mm", "nadler", "semi_lagrangian", "completed"),
    ])
    completed = [r for r in rows if r["status"] == "completed" and r["e_a_percent"]]
    assert len(completed) == 7
    assert all(0.0 < float(r["e_a_percent"]) < 100.0 for r in completed)
    # Sorted by E_A, failed and incomplete rows (no E_A) last.
    e_a = [float(r["e_a_percent"]) for r in completed]
    assert e_a == sorted(e_a) and rows[: len(completed)] == completed
    assert "| rice_10mm | planar | saturating_zeta |" in (cwd / "runs.md").read_text()
    assert (cwd / "runs.png").stat().st_size > 10_000
    assert "9 completed, 2 failed, 1 incomplete" in result.err


def test_runs_started_together_get_their_own_directories(workspace):
    cwd, done = workspace
    assert done["together"] == [0, 0]
    quick = sorted((cwd / "outputs").glob(
        "*/*_synthetic_hopper_nadler_semi_lagrangian_experiment=quick"))
    assert len(quick) == 2
    assert all((d / "result.h5").exists() for d in quick)
