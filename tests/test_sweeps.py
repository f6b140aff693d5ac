"""Sweeps through the real command line: run names, compare rows and figure labels say what
differs; swept optimizers take common overrides; docs/running.md's cluster section runs (the
submitit launcher's local flavour) and its SLURM command composes.

The command's ``main`` runs in this process (tests/inprocess.py) where its arguments, exit
status and output are the claim: Hydra's basic launcher runs a sweep's jobs in the calling
process anyway.  The submitit sweep stays a process (its launcher starts a process per job),
as does tab completion (bash calls the console script).  ``inlet.fraction=keep`` where the
inlet's estimate (about a dozen solves a run) is not what is checked."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import inprocess
import pytest

from orientflow import compare, report

ROOT = Path(__file__).resolve().parents[1]
ORIENTFLOW = [sys.executable, "-m", "orientflow"]


def _orientflow(args: list[str], cwd: Path, timeout: float = 240) -> subprocess.CompletedProcess:
    env = {**os.environ, "HYDRA_FULL_ERROR": "1"}
    done = subprocess.run([*ORIENTFLOW, *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env=env)
    assert done.returncode == 0, done.stderr[-3000:]
    return done


def _orientflow_here(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    done = inprocess.orientflow(args, cwd, env={**os.environ, "HYDRA_FULL_ERROR": "1"})
    assert done.returncode == 0, done.stderr[-3000:]
    return done


@pytest.fixture(scope="module")
def lam_a_sweep(tmp_path_factory):
    """``-m law=linear_zeta law.lam_a=0.1,0.5,1.0`` run in a fresh directory."""
    cwd = tmp_path_factory.mktemp("sweep")
    _orientflow_here(["-m", "law=linear_zeta", "law.lam_a=0.1,0.5,1.0", "output=minimal",
                      "inlet.fraction=keep"], cwd)
    return cwd


@pytest.mark.slow
def test_a_three_value_sweep_names_each_value_in_dirs_rows_and_labels(lam_a_sweep, tmp_path):
    (sweep,) = (lam_a_sweep / "outputs").glob("*/*")
    assert sweep.name.endswith(
        "_multirun_law=linear_zeta+lam_a=0.1,0.5,1.0+output=minimal+fraction=keep")
    jobs = sorted(p.name for p in sweep.iterdir() if p.is_dir())
    assert jobs == [f"{n}_rice_10mm_linear_zeta_semi_lagrangian_lam_a={v}+output=minimal"
                    "+fraction=keep"
                    for n, v in enumerate(["0.1", "0.5", "1.0"])]

    rows = compare.sort_rows(compare.collect([lam_a_sweep]), "law.lam_a")
    assert [r["law.lam_a"] for r in rows] == [0.1, 0.5, 1.0]
    assert all(r["status"] == "completed" for r in rows)
    assert len({r["e_a_percent"] for r in rows}) == 3  # three different runs, not one
    for row, value in zip(rows, ["0.1", "0.5", "1.0"], strict=True):
        assert f"lam_a={value}" in row["run"]
    columns = compare.columns_of(rows)
    assert columns[columns.index("optimizer") + 1] == "law.lam_a"  # swept keys follow it
    text = compare.to_text(rows).splitlines()
    assert text[1].split()[:8] == ["run", "scene", "geometry", "law", "scheme", "closure",
                                   "optimizer", "law.lam_a"]
    assert [line.split()[7] for line in text[3:]] == ["0.1", "0.5", "1"]
    assert [len(compare.filter_rows(rows, [f"lam_a={v}"])) for v in ("0.1", "0.5", "1")] == [
        1, 1, 1]

    labels = report.plot_comparison(rows, tmp_path / "c.png")
    assert labels == ["lam_a=0.1", "lam_a=0.5", "lam_a=1"]
    drawn = report.plot_sweep(rows, "e_a", "law.lam_a", tmp_path / "s.png")
    assert drawn.x == [0.1, 0.5, 1.0]
    assert [x for x, _ in drawn.series["all runs"]] == [0.1, 0.5, 1.0]
    page = report.write_html(rows, tmp_path / "r.html").read_text()
    assert page.count("data:image/png;base64,") >= 2  # comparison and E_A against lam_a
    assert all(f">{v}</td>" in page for v in ("0.1", "0.5", "1"))


@pytest.mark.slow
def test_compare_command_line_draws_a_sweep_and_writes_the_report(lam_a_sweep, tmp_path,
                                                                   capsys):
    # The command's main(argv) in this process: its arguments and output are the claim, not
    # a new interpreter (tests/test_app_cli.py runs the console scripts themselves).
    out = tmp_path / "e_a.png"
    status = compare.main([str(lam_a_sweep), "--sort", "lam_a", "--plot",
                           f"e_a:law.lam_a:{out}", "--html", str(tmp_path / "r.html")])
    stderr = capsys.readouterr().err
    assert status == 0, stderr
    assert out.stat().st_size > 5_000 and (tmp_path / "r.html").stat().st_size > 20_000
    assert "3 completed" in stderr


@pytest.mark.slow
def test_swept_optimizers_take_the_common_keys(tmp_path):
    _orientflow_here(["-m", "optimizer=nelder_mead,cma", "optimizer.budget=4", "law=linear_zeta",
                 "fit.free=[lam_a,lam_b]", "output=minimal", "inlet.fraction=keep",
                 "fit.uncertainty=false"], tmp_path)  # the keys are the claim, not the fit
    rows = compare.sort_rows(compare.collect([tmp_path]), "optimizer")
    assert [(r["optimizer"], r["status"]) for r in rows] == [("cma", "completed"),
                                                             ("nelder_mead", "completed")]
    assert "optimizer.budget" not in rows[0]  # set alike in both: not what differs


def _readme_commands(section: str) -> list[str]:
    """The indented command lines of a section of docs/running.md (where the README points
    for sweeps), continuation lines joined."""
    text = (ROOT / "docs" / "running.md").read_text()
    start = text.index(section)
    end = text.find("\n## ", start + 1)
    body = text[start:end if end > 0 else None].replace("\\\n", " ")
    return [line.strip() for line in body.splitlines()
            if line.startswith("    .venv/bin/orientflow")]


@pytest.mark.slow
def test_readme_cluster_section_runs_with_submitit_local(tmp_path):
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher",
                        reason="the submitit extra is not installed (bash tasks.sh test "
                               "installs it)")
    commands = _readme_commands("### On a cluster")
    local = [c for c in commands if "submitit_local" in c]
    slurm = [c for c in commands if "submitit_slurm" in c]
    assert len(local) == 1 and len(slurm) == 1, commands
    args = shlex.split(local[0])[1:]
    _orientflow([*args, "output=minimal", "inlet.fraction=keep"], tmp_path)
    (sweep,) = (tmp_path / "outputs").glob("*/*_multirun*")
    assert (sweep / ".submitit").is_dir()
    rows = compare.collect([sweep])
    assert len(rows) == 2 and {r["status"] for r in rows} == {"completed"}
    # SLURM is not here: check that the command's launcher keys exist (compose, no submit).
    slurm_args = [a.replace("<partition>", "debug") for a in shlex.split(slurm[0])[1:]
                  if a != "-m" and not re.fullmatch(r"[\w.]+=[^=]*,[^=]*", a)]
    done = _orientflow_here([*slurm_args, "--cfg", "hydra"], tmp_path)
    assert "partition: debug" in done.stdout and "timeout_min: 30" in done.stdout


@pytest.mark.slow
def test_readme_tab_completion_completes_law_names():
    (install,) = [line.strip() for line in (ROOT / "docs" / "running.md").read_text().splitlines()
                  if line.startswith("    eval") and "-sc install=bash" in line]
    script = (f'PATH={shlex.quote(str(Path(sys.executable).parent))}:$PATH; {install}; '
              "COMP_LINE='orientflow law=lin'; COMP_POINT=${#COMP_LINE}; COMP_CWORD=1; "
              'hydra_bash_completion; echo "${COMPREPLY[@]}"')
    done = subprocess.run(["bash", "-c", script], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)
    assert done.stdout.split() == ["law=linear_zeta"], done.stderr
