"""Issue 15 through the real command line: a SIGKILLed fit leaves no orphan and nothing that
looks complete, Ctrl-C ends a fit cleanly, two sweeps into one directory lose nothing, a run
writes nothing outside its run directory, and hostile overrides fail before anything runs."""

from __future__ import annotations

import importlib.util
import os
import re
import signal
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import h5py
import inprocess
import pytest
from fork_interrupt import interrupt_at_next_fork

from orientflow.lifetime import init_worker, start_pool

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def _kill_module():
    spec = importlib.util.spec_from_file_location("kill_fit", ROOT / "benchmarks" / "kill_fit.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _orientflow(args, cwd, env=None, timeout=300):
    return subprocess.run([str(BIN / "orientflow"), *args], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout, env=env)


@pytest.fixture(scope="module")
def kill_campaign(tmp_path_factory):
    """benchmarks/kill_fit.py's quick run (one kill, one pair of sweeps), run here once:
    tests/test_benchmarks_smoke.py leaves that script to these tests."""
    module = _kill_module()
    row = module.kill_once(tmp_path_factory.mktemp("kill"), extra_delay_s=1.0)
    sweeps = module.concurrent_sweeps(tmp_path_factory.mktemp("sweeps"))
    return module, row, sweeps


@pytest.mark.slow
def test_sigkill_of_a_fit_with_two_workers_leaves_no_orphan_and_no_result(kill_campaign):
    _, row, _ = kill_campaign
    assert row["workers"] == 2
    assert row["orphans"] == 0
    assert row["result_h5"] is False
    assert row["compare_exit"] == 0 and row["compare_status"] == ["incomplete"]


@pytest.mark.slow
def test_two_identical_sweeps_into_one_directory_lose_no_result(kill_campaign):
    _, _, outcome = kill_campaign
    assert sorted(outcome["exit_codes"]) == [0, 1]
    assert outcome["lost"] == 0 and outcome["results_on_disk"] == 4
    assert "already holds another run" in outcome["refusals"][0] or \
        "claimed by another run" in outcome["refusals"][0]


@pytest.mark.slow
def test_the_kill_benchmark_reports_what_it_found(kill_campaign):
    module, row, sweeps = kill_campaign
    text, bad = module.summarise([row], sweeps)
    assert not bad and "1 SIGKILLs of a fit with 2 workers: 0 orphaned processes" in text



@pytest.fixture(autouse=True)
def _ctrl_c_as_at_a_terminal():
    """SIGINT handled as Python's default in this process (its subprocesses then start with
    the default too): an earlier test of the same worker, or the launcher, may have left it
    ignored, which every subprocess inherits, and Ctrl-C tests need what a terminal gives."""
    saved = signal.getsignal(signal.SIGINT)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, saved)

@pytest.mark.slow
def test_ctrl_c_ends_a_fit_with_a_short_message_and_the_history(tmp_path):
    run_dir = tmp_path / "run"
    process = subprocess.Popen(
        [str(BIN / "orientflow"), "scene=rice_10mm", "law=linear_zeta",
         # tol = xtol = 0: the simplex never converges, so only Ctrl-C ends the fit (with
         # the compiled kernels a one-scene fit can otherwise converge in under 4 s).
         "optimizer=nelder_mead", "optimizer.budget=100000", "optimizer.tol=0",
         "optimizer.xtol=0", "fit.num_workers=2",
         # A progress line after (nearly) every evaluation: the test interrupts once one is
         # recorded.
         "fit.progress_interval_s=0.01",
         # The scene's own inlet: the estimate of f before the fit (12 solves) is not what
         # is tested, and the fit's workers burn CPU while it runs.
         "inlet.fraction=keep",
         "output=minimal", f"hydra.run.dir={run_dir}"],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True)
    try:
        # Wait for the first recorded evaluation, not for a guessed time: on a loaded machine
        # the workers' first solves took over 4 s, and a Ctrl-C before any evaluation ends
        # the run without a history.
        deadline = time.time() + 240
        log = run_dir / "orientflow.log"
        while time.time() < deadline and process.poll() is None:
            if log.exists() and re.search(r"fit: [1-9]\d* evaluations", log.read_text()):
                break
            time.sleep(0.1)
        assert process.poll() is None, f"the fit ended by itself: {process.communicate()[1]}"
        os.killpg(process.pid, signal.SIGINT)  # what a terminal's Ctrl-C does
        _, err = process.communicate(timeout=120)
    finally:
        # A fit that missed the signal runs for its whole budget: never leave it behind.
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.communicate()
    assert process.returncode == 130
    assert "Traceback" not in err
    assert "fit interrupted by the user (Ctrl-C)" in err.strip().splitlines()[-1]
    with h5py.File(run_dir / "result.h5") as h5:
        assert h5.attrs["status"] == "interrupted"
        n = h5["fit/history/objective"].shape[0]
        assert n == h5["fit"].attrs["n_evaluations"]
    assert n >= 1


def test_a_ctrl_c_while_a_pool_forks_its_workers_is_not_lost():
    # Python drops a KeyboardInterrupt raised in an at-fork hook ("Exception ignored"): a
    # Ctrl-C then was lost and the fit ran on.  start_pool must raise it after the fork.
    pool = ProcessPoolExecutor(2, initializer=init_worker, initargs=(os.getpid(),))
    try:
        with pytest.raises(KeyboardInterrupt), interrupt_at_next_fork():
            start_pool(pool)
        assert len(pool._processes) == 2
    finally:
        pool.shutdown(wait=True)


def _tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


@pytest.mark.slow
def test_a_run_writes_nothing_outside_its_run_directory(tmp_path):
    cwd, home = tmp_path / "work", tmp_path / "home"
    cwd.mkdir()
    home.mkdir()
    (cwd / "existing.txt").write_text("untouched")
    env = {**os.environ, "HOME": str(home), "XDG_CACHE_HOME": str(home / ".cache"),
           "XDG_CONFIG_HOME": str(home / ".config"), "MPLCONFIGDIR": str(home / "mpl")}
    env.pop("ORIENTFLOW_COMPOSE_CACHE", None)  # its default place is part of the claim
    before_cwd, before_home = _tree(cwd), _tree(home)
    # inlet.fraction=keep: the inlet's estimation writes nothing and is not what is tested.
    result = _orientflow(["output=full", "inlet.fraction=keep", "hydra.run.dir=outputs/run"],
                         cwd, env)
    assert result.returncode == 0, result.stderr
    new = _tree(cwd) - before_cwd
    outside = sorted(p for p in new if p not in ("outputs", "outputs/run")
                     and not p.startswith("outputs/run/"))
    assert outside == []
    assert {"outputs/run/result.h5", "outputs/run/orientflow.log",
            "outputs/run/rice_10mm_angles.png"} <= new
    # Only matplotlib's font cache and the composed-config cache, each in the directory it
    # was given (MPLCONFIGDIR, XDG_CACHE_HOME), may appear.
    written = _tree(home) - before_home
    allowed = ("mpl", ".cache/orientflow/compose/")
    assert all(p.startswith(allowed) or allowed[1].startswith(p + "/") for p in written), written
    assert any(p.startswith(".cache/orientflow/compose/") for p in written)
    assert (cwd / "existing.txt").read_text() == "untouched"


@pytest.mark.slow
def test_hostile_overrides_fail_before_anything_is_written(tmp_path):
    # The command's main in this process (tests/inprocess.py): what is tested is its exit
    # status and message and what it writes, not the process.
    victim = tmp_path / "victim"
    cases = {
        # One per path of the command: the key check before Hydra (with or without "+",
        # one code path; test_fuzz.py composes both) and the callback's value check.
        "solve.substep=2": "solve.substep is not an option; solve takes substeps, v_min",
        "solve.v_min=-1": "solve.v_min must be >= 0, got -1.0",
    }
    for override, message in cases.items():
        result = inprocess.orientflow([override, "hydra.run.dir=run"], tmp_path)
        assert result.returncode == 1
        assert result.stderr.strip().splitlines() == [f"orientflow: {message}"] or \
            result.stderr.strip().splitlines()[-1].startswith(f"orientflow: {message}")
        assert not (tmp_path / "run").exists()
    result = inprocess.orientflow(["--cfg", "job", "solve.v_min=-1"], tmp_path)
    assert result.returncode == 1 and "solve.v_min must be >= 0" in result.stderr
    result = inprocess.orientflow(["law._target_=builtins.open", f"+law.file={victim}",
                                   "+law.mode=w", "output=minimal", "hydra.run.dir=run2"],
                                  tmp_path)
    assert result.returncode == 1 and not victim.exists()
    assert "is not a subclass of orientflow.laws.base.Law" in result.stderr
    assert "Traceback" not in result.stderr
    # A reused run directory is refused and its result is kept.
    first = inprocess.orientflow(["+experiment=quick", "hydra.run.dir=again"], tmp_path)
    assert first.returncode == 0
    kept = (tmp_path / "again" / "result.h5").read_bytes()
    second = inprocess.orientflow(["+experiment=quick", "hydra.run.dir=again"], tmp_path)
    assert second.returncode == 1 and "already holds another run" in second.stderr
    assert (tmp_path / "again" / "result.h5").read_bytes() == kept
