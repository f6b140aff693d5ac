"""No orphans: every worker pool orientflow starts dies with its parent, also when the parent
is killed with SIGKILL or SIGTERM (orientflow.lifetime.watch_parent).

Each case starts a parent process that starts its pool and gives every worker a job that
sleeps; once every job runs (each writes a marker), the parent is killed and no worker may
be alive 5 s later.  The pools: the fit's (the worker initialiser of
orientflow.fitting.objective), the checks' processes and a local Dask cluster
(orientflow.fitting.executors), and the workers of a `hydra/launcher=joblib` sweep.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from orientflow.lifetime import watch_main

TESTS = Path(__file__).resolve().parent
GRACE_S = 5.0  # the limit: no worker alive this long after the parent died
START_TIMEOUT_S = 60.0  # generous: the machine may be loaded

POOLS = {
    "fit": """
        from concurrent.futures import ProcessPoolExecutor
        from orientflow.fitting.evaluation import init_worker
        import sleepers
        pool = ProcessPoolExecutor(2, initializer=init_worker, initargs=(None, os.getpid()))
        list(pool.map(sleepers.sleep_job, [600, 600]))
    """,
    "processes": """
        from orientflow.fitting.executors import make_executor
        import sleepers
        with make_executor("processes", 2) as executor:
            executor.map(sleepers.sleep_job, [600, 600])
    """,
    "dask": """
        from orientflow.fitting.executors import make_executor
        import sleepers
        with make_executor("dask", 1) as executor:
            executor.map(sleepers.sleep_job, [600])
    """,
}
WORKERS = {"fit": 2, "processes": 2, "dask": 1, "joblib": 2}


def _environment(markers: Path) -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(TESTS), os.environ.get("PYTHONPATH", "")]), "ORIENTFLOW_TEST_MARKERS": str(markers)}


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie, dead but not yet reaped, does not)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False
    return state not in ("Z", "X")


def _start(case: str, tmp_path: Path) -> tuple[subprocess.Popen, list[int]]:
    markers = tmp_path / "markers"
    markers.mkdir()
    if case == "joblib":
        command = [sys.executable, "-m", "orientflow", "-m", "hydra/launcher=joblib",
                   "hydra.launcher.n_jobs=2", f"hydra.sweep.dir={tmp_path / 'sweep'}",
                   "scene=synthetic_hopper", "scene.generator.nx=8", "scene.generator.ny=12",
                   "law._target_=sleepers.SleepingLaw", "solve.v_min=1e-3,2e-3",
                   "output=minimal"]
    else:
        script = "import os\n" + textwrap.dedent(POOLS[case])
        command = [sys.executable, "-c", script]
    parent = subprocess.Popen(command, env=_environment(markers), cwd=tmp_path,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        started = [int(p.stem) for p in markers.glob("*.started")]
        if len(started) >= WORKERS[case]:
            return parent, started
        if parent.poll() is not None:
            break
        time.sleep(0.1)
    parent.kill()
    parent.wait()
    pytest.fail(f"the {case} workers did not start within {START_TIMEOUT_S:g} s")


CASES = [pytest.param(case, number, id=f"{case}-{signal.Signals(number).name}",
                      marks=[pytest.mark.slow] if case in ("dask", "joblib") else [])
         for case in ("fit", "processes", "dask", "joblib")
         for number in (signal.SIGKILL, signal.SIGTERM)]


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads /proc")
@pytest.mark.parametrize(("case", "number"), CASES)
def test_workers_die_with_their_parent(case, number, tmp_path):
    parent, workers = _start(case, tmp_path)
    assert all(_alive(pid) for pid in workers) and parent.pid not in workers
    parent.send_signal(number)
    parent.wait()
    deadline = time.monotonic() + GRACE_S
    while time.monotonic() < deadline and any(_alive(pid) for pid in workers):
        time.sleep(0.1)
    survivors = [pid for pid in workers if _alive(pid)]
    for pid in survivors:  # leave nothing behind, then fail
        os.kill(pid, signal.SIGKILL)
    assert not survivors, f"{case} workers {survivors} outlived their parent by {GRACE_S} s"


def _job_watching(main_pid: int) -> int:
    """Fork a "sweep job" (a child of this process, not of ``main_pid``) that watches the
    command ``main_pid`` and would otherwise sleep 60 s; its pid."""
    pid = os.fork()
    if pid == 0:  # pragma: no cover  (the child)
        try:
            watch_main(main_pid)
            time.sleep(60)
        finally:
            os._exit(0)
    return pid


def _exit_status_within(pid: int, seconds: float) -> int | None:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            return os.waitstatus_to_exitcode(status)
        time.sleep(0.05)
    os.kill(pid, signal.SIGKILL)
    os.waitpid(pid, 0)
    return None


@pytest.mark.skipif(not hasattr(os, "fork"), reason="forks")
def test_a_sweep_job_ends_when_its_command_is_gone_even_if_it_started_after():
    # A SIGTERM to a joblib sweep whose jobs were still starting left both jobs fitting for
    # minutes: each watched "its parent", by then the process that had adopted it.
    command = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        job = _job_watching(command.pid)  # the command alive, not the job's parent
        time.sleep(0.3)
        assert os.waitpid(job, os.WNOHANG) == (0, 0)  # watching, still running
        command.kill()  # and not reaped yet: a zombie, as under subprocess.run(capture_output)
        assert _exit_status_within(job, GRACE_S) == 1  # watch_main's exit, not the sleep's
        late = _job_watching(command.pid)  # starts after the command died
        assert _exit_status_within(late, GRACE_S) == 1
        command.wait()
        assert _exit_status_within(_job_watching(command.pid), GRACE_S) == 1  # reaped too
    finally:
        command.kill()
        command.wait()
