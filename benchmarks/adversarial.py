"""An outside tester's adversarial pass over every orientflow command (issue 24).

Each case runs one command as a user would (a subprocess under ``nice``, its own session,
a 60 s limit, ``ADV_CASE=<token>`` in its environment so that its descendants can be found)
and sorts what happened into

* ``refused``: a non-zero exit with a short message and no traceback (the clear refusal);
* ``accepted``: exit 0, and the case's own check of what was written passed;
* bad outcomes: ``traceback`` (a Python traceback on stdout or stderr), ``crash`` (killed by
  a signal the case did not send, or exit status >= 128 unasked), ``hang`` (no exit within
  the limit), ``orphan`` (a process of the case alive 5 s after the command ended),
  ``lost file`` (something that existed or was reported written is missing or damaged),
  ``accepted but wrong`` (exit 0 where the input is invalid, or a check of the output
  failed) and ``wrong refusal`` (a valid input refused).

The cases are new: none of them is in issue 24's list, tests/test_fuzz.py or
benchmarks/fuzz_inputs.py.  Groups: scene files (.h5/.npz/.mat) through ``orientflow-scenes
check`` and the app, ``convert``, overrides of every config group, interpolations, plugin
laws that misbehave, file-system faults, signals, concurrent runs, ``orientflow-compare`` on
damaged runs, ``orientflow-measure``.

    nice .venv/bin/python benchmarks/adversarial.py            # every case, ~10 min
    nice .venv/bin/python benchmarks/adversarial.py --quick    # 4 cases, ~10 s of CPU
    nice .venv/bin/python benchmarks/adversarial.py -k compare # cases whose label matches
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import threading
import time
import uuid
from collections import Counter
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

BENCHMARKS = Path(__file__).resolve().parent
ROOT = BENCHMARKS.parent
BIN = Path(sys.executable).parent
TIMEOUT_S = 60.0
# The limits scale with the machine's load (--load-scale; 1 on an idle machine).
LOAD_SCALE = 1.0
ORPHAN_GRACE_S = 5.0
OUTCOMES = ("refused", "accepted", "traceback", "crash", "hang", "orphan", "lost file",
            "accepted but wrong", "wrong refusal")
BAD = OUTCOMES[2:]
Check = Callable[["Result", Path], "str | None"]


_SESSION = 2  # cases registered from now on belong to this pass (3: the third session's)
# Root without CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH and CAP_FOWNER is held to a file's
# permission bits like any owner (the interpreter lives under /root, mode 700, which an
# unprivileged user such as nobody cannot reach).
WITHOUT_OVERRIDE = ["setpriv", "--bounding-set", "-dac_override,-dac_read_search,-fowner",
                    "--inh-caps", "-dac_override,-dac_read_search,-fowner"]


@dataclass
class Case:
    """One adversarial case: ``setup(work)`` prepares files and returns the command line;
    ``expect`` is "refuse", "accept" or "either" (acceptance then needs ``check``)."""

    group: str
    label: str
    setup: Callable[[Path], list[str]]
    expect: str = "refuse"
    check: Check | None = None
    # (signal, or a fault ``fault(work)`` to inject; when: a condition or seconds)
    kill: tuple[Any, Callable[[Path], bool] | float] | None = None
    env: dict[str, str] = field(default_factory=dict)
    ulimit_f: int | None = None  # blocks of 512 bytes (bash's ulimit -f on Linux: 1024)
    concurrent: int = 1  # run the command this many times at once
    expected_status: tuple[int, ...] = ()  # statuses that count as the intended end
    delay: float = 0.0  # s between ``kill``'s condition becoming true and the signal
    # Run the command without the capabilities that let root ignore file permissions, so
    # that read-only directories and unreadable files refuse it as they would a user.
    unprivileged: bool = False
    session: int = field(default_factory=lambda: _SESSION)  # the pass that added the case
    # A small tmpfs mounted at work/mnt before ``setup`` (mount options, e.g. "size=16k" or
    # "ro,size=16k"): a real ENOSPC or EROFS, not the EFBIG of ``ulimit -f``.
    tmpfs: str | None = None
    # "full": the command's stdout is /dev/full; "closed": fd 1 is closed.
    stdout_to: str | None = None
    timeout_s: float = TIMEOUT_S  # the limit before the load scaling (a hang past it)


@dataclass
class Result:
    case: Case
    outcome: str
    detail: str
    status: int | None = None
    stdout: str = ""
    stderr: str = ""


def cli(name: str) -> str:
    return str(BIN / name)


# -- base inputs ---------------------------------------------------------------------------
NX, NY = 9, 12


def base_arrays() -> dict[str, Any]:
    """A small analytic hopper (9 x 12 nodes, 3 mm) with a smooth made-up measurement."""
    import orientflow as of

    scene = of.kinematic_hopper(nx=NX, ny=NY, spacing=3.0, outlet_width=6.0)
    X = np.linspace(-1.0, 1.0, NX)[None, :] * np.ones((NY, 1))
    rng = np.random.default_rng(1)
    return {"x": scene.x, "y": scene.y, "u": scene.u, "v": scene.v,
            "Q11": 0.2 * np.exp(-X**2) + 0.01 * rng.normal(size=(NY, NX)),
            "Q12": 0.05 * X, "A_inlet": scene.A_inlet}


def base_scene(**changes: Any):
    from orientflow.scenes.importers import from_arrays

    a = base_arrays()
    a.update(changes)
    return from_arrays(a["x"], a["y"], a["u"], a["v"], a["Q11"], a["Q12"], r_g=0.6,
                       convention="long_axis", name=changes.get("name", "adv_base"),
                       A_inlet=a["A_inlet"], window=(1, 10, 1, 8))


def write_h5(path: Path, edit: Callable[[Any], None] | None = None, **h5_options: Any) -> Path:
    import h5py

    from orientflow.scenes import save_scene

    save_scene(base_scene(), path)
    if edit is not None:
        with h5py.File(path, "a", **h5_options) as f:
            edit(f)
    return path


def replace(key: str, data: Any, **options: Any) -> Callable[[Any], None]:
    def edit(f: Any) -> None:
        if key in f:
            del f[key]
        f.create_dataset(key, data=data, **options)
    return edit


def transform(key: str, change: Callable[[np.ndarray], Any]) -> Callable[[Any], None]:
    def edit(f: Any) -> None:
        data = change(f[key][()].copy())
        del f[key]
        f[key] = data
    return edit


def attr(key: str, value: Any) -> Callable[[Any], None]:
    def edit(f: Any) -> None:
        f.attrs[key] = value
    return edit


def chain(*edits: Callable[[Any], None]) -> Callable[[Any], None]:
    def edit(f: Any) -> None:
        for one in edits:
            one(f)
    return edit


def write_npz(path: Path, drop: tuple[str, ...] = (), **changes: Any) -> Path:
    a = {k: v for k, v in base_arrays().items() if k not in drop}
    a.update({"r_g": 0.6, "convention": "long_axis", "name": "adv_npz"})
    a.update(changes)
    np.savez(path, **a)
    return path


def write_mat(path: Path, drop: tuple[str, ...] = (), **changes: Any) -> Path:
    import scipy.io

    a = {k: v for k, v in base_arrays().items() if k not in drop}
    a.update({"r_g": 0.6, "convention": "long_axis", "name": "adv_mat"})
    a.update(changes)
    scipy.io.savemat(path, a)
    return path


def grid_scene_arrays(nx: int, ny: int) -> dict[str, Any]:
    """Arrays of an ``nx`` x ``ny`` grid (3 mm), downward flow, an isotropic inlet."""
    x, y = np.arange(nx) * 3.0, np.arange(ny) * 3.0
    return {"x": x, "y": y, "u": np.zeros((ny, nx)), "v": np.ones((ny, nx)),
            "Q11": np.full((ny, nx), 0.1), "Q12": np.zeros((ny, nx)),
            "A_inlet": np.broadcast_to(np.eye(3) / 3, (nx, 3, 3)).copy()}


# -- checks of what an accepted command wrote ---------------------------------------------
def result_of(run: Path) -> dict[str, Any]:
    """status, per-scene scores and the run's attributes of a run's result.h5."""
    import h5py

    with h5py.File(run / "result.h5", "r") as f:
        out: dict[str, Any] = {"status": f.attrs.get("status"), "scores": {}}
        for name, group in f.get("scenes", {}).items():
            scores = group.get("scores")
            out["scores"][name] = ({k: float(np.asarray(v)) for k, v in scores.attrs.items()
                                    if np.asarray(v).dtype.kind in "fi"}
                                   if scores is not None else {})
    return out


def run_completed(run_dir: str = "run") -> Check:
    """The run wrote a result.h5 marked completed whose scores are finite where present."""
    def check(result: Result, work: Path) -> str | None:
        run = work / run_dir
        if result.status != 0:
            return None
        if not (run / "result.h5").is_file():
            return "lost file: exit 0 but no result.h5"
        record = result_of(run)
        status = record["status"]
        status = status.decode() if isinstance(status, bytes) else status
        if status != "completed":
            return f"accepted but wrong: exit 0 with status {status!r}"
        for scene, scores in record["scores"].items():
            bad = {k: v for k, v in scores.items() if not np.isfinite(v)}
            if bad:
                return f"accepted but wrong: scene {scene} completed with scores {bad}"
        return None
    return check


def compare_status(run_dir: str, allowed: tuple[str, ...]) -> Check:
    """orientflow-compare shows the run (after the case's command) with one of ``allowed``."""
    def check(result: Result, work: Path) -> str | None:
        done = subprocess.run([cli("orientflow-compare"), str(work / run_dir), "--format",
                               "csv"], capture_output=True, text=True, timeout=2 * TIMEOUT_S)
        if "Traceback" in done.stderr + done.stdout:
            return "traceback: compare of the run: " + last_line(done.stderr)
        statuses = [line.split(",")[-2] if line.count(",") else "" for line in
                    done.stdout.splitlines()[1:]]
        header = done.stdout.splitlines()[0].split(",") if done.stdout else []
        if "status" in header:
            column = header.index("status")
            statuses = [row.split(",")[column] for row in done.stdout.splitlines()[1:]
                        if row.count(",") >= column]
        if not statuses and "no runs" not in done.stdout + done.stderr:
            return None if "none" in allowed else f"lost file: compare shows no row " \
                                                  f"({last_line(done.stderr)})"
        wrong = [s for s in statuses if s not in allowed]
        if wrong:
            return f"accepted but wrong: compare shows {wrong} (expected one of {allowed})"
        return None
    return check


def both(*checks: Check) -> Check:
    def check(result: Result, work: Path) -> str | None:
        for one in checks:
            problem = one(result, work)
            if problem:
                return problem
        return None
    return check


def file_intact(path: str, digest: str | None = None) -> Check:
    def check(result: Result, work: Path) -> str | None:
        target = work / path
        if not target.exists():
            return f"lost file: {path} is gone"
        return None
    return check


def output_lacks(text: str) -> Check:
    def check(result: Result, work: Path) -> str | None:
        if text in result.stdout + result.stderr:
            return f"accepted but wrong: the output holds {text!r}"
        return None
    return check


def last_line(text: str) -> str:
    lines = [line for line in text.strip().splitlines() if line.strip()]
    return lines[-1][:200] if lines else ""


# -- the runner ----------------------------------------------------------------------------
def _processes_with(token: str) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            environ = (entry / "environ").read_bytes()
        except OSError:
            continue
        if f"ADV_CASE={token}".encode() in environ.split(b"\0"):
            found.append(int(entry.name))
    return found


def _kill_all(pids: list[int]) -> None:
    for pid in pids:
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass


def _default_signals() -> None:
    """A user's shell starts commands with Ctrl-C (and SIGQUIT) at their defaults; a harness
    started in the background (``cmd &``) ignores both, and its children would inherit that."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGQUIT, signal.SIG_DFL)


def run_case(case: Case, base: Path) -> Result:
    work = base / "".join(c if c.isalnum() or c in "-." else "_" for c in case.label)[:80]
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    if case.tmpfs is not None:
        (work / "mnt").mkdir()
        options = case.tmpfs.replace("ro,", "")  # mounted writable, made read-only after setup
        mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs",
                                  str(work / "mnt")], capture_output=True, text=True)
        if mounted.returncode != 0:
            return Result(case, "traceback", f"harness: cannot mount a tmpfs: "
                                             f"{mounted.stderr.strip()}")
    try:
        return _run_mounted(case, work)
    finally:
        if case.tmpfs is not None:
            subprocess.run(["umount", "-l", str(work / "mnt")], capture_output=True)
            if not any(work.iterdir()) or not (work / "ADV_OUTPUT.txt").exists():
                shutil.rmtree(work, ignore_errors=True)


def _run_mounted(case: Case, work: Path) -> Result:
    try:
        argv = case.setup(work)
    except Exception as error:  # the harness's own failure: report it, never hide it
        return Result(case, "traceback", f"harness setup failed: {error!r}")
    if case.tmpfs is not None and case.tmpfs.startswith("ro,"):
        subprocess.run(["mount", "-o", "remount,ro", str(work / "mnt")], check=True)
    token = uuid.uuid4().hex
    env = {**os.environ, "ADV_CASE": token, "PYTHONPATH": str(work), "HYDRA_FULL_ERROR": "0",
           "COLUMNS": "200", **case.env}
    prefix: list[str] = []  # the harness runs under nice; its children inherit it
    if case.unprivileged:
        prefix = list(WITHOUT_OVERRIDE)
    if case.ulimit_f is not None:
        prefix = ["bash", "-c", f'ulimit -f {case.ulimit_f}; exec "$@"', "bash", *prefix]
    if case.stdout_to == "full":
        prefix = ["bash", "-c", 'exec "$@" >/dev/full', "bash", *prefix]
    elif case.stdout_to == "closed":
        prefix = ["bash", "-c", 'exec "$@" >&-', "bash", *prefix]
    if case.env.get("ADV_UNSET"):
        env.pop(case.env["ADV_UNSET"], None)
    if case.env.get("ADV_ULIMIT_V"):  # KiB of address space
        prefix = ["bash", "-c", f'ulimit -v {case.env["ADV_ULIMIT_V"]}; exec "$@"', "bash",
                  *prefix]
    if case.env.get("ADV_CWD_GONE"):  # the working directory removed under the command
        prefix = ["bash", "-c", 'mkdir gone && cd gone && rmdir ../gone && exec "$@"', "bash",
                  *prefix]
    if case.env.get("ADV_ULIMIT_N"):
        prefix = ["bash", "-c", f'ulimit -n {case.env["ADV_ULIMIT_N"]}; exec "$@"', "bash",
                  *prefix]
    processes = [subprocess.Popen(prefix + argv, cwd=work, env=env, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True, start_new_session=True,
                                  preexec_fn=_default_signals)
                 for _ in range(case.concurrent)]
    if case.kill is not None:
        signum, when = case.kill
        deadline = time.monotonic() + case.timeout_s * LOAD_SCALE
        if callable(when):
            while not when(work) and time.monotonic() < deadline \
                    and processes[0].poll() is None:
                time.sleep(0.05)
        else:
            time.sleep(when)
        time.sleep(case.delay)
        if callable(signum):  # a fault injected while the command runs, not a signal
            try:
                signum(work)
            except Exception as error:  # the harness's own failure: report it
                for process in processes:
                    os.killpg(process.pid, signal.SIGKILL)
                    process.communicate()
                return Result(case, "traceback", f"harness fault failed: {error!r}")
        elif processes[0].poll() is None:
            processes[0].send_signal(signum)
            if case.env.get("ADV_DOUBLE_SIGNAL"):
                time.sleep(0.3)
                if processes[0].poll() is None:
                    processes[0].send_signal(signum)
    outputs = []
    hung = held = False
    for process in processes:
        try:
            outputs.append(process.communicate(timeout=case.timeout_s * LOAD_SCALE))
        except subprocess.TimeoutExpired:
            # The command itself may have ended while a descendant still holds its output
            # open: that is an orphan, not a hang of the command.
            held = held or process.poll() is not None
            hung = hung or process.poll() is None
            os.killpg(process.pid, signal.SIGKILL)
            outputs.append(process.communicate())
    statuses = [p.returncode for p in processes]
    stdout = "\n".join(o[0] for o in outputs)
    stderr = "\n".join(o[1] for o in outputs)
    orphans: list[int] = []
    end = time.monotonic() + ORPHAN_GRACE_S
    while time.monotonic() < end:
        orphans = _processes_with(token)
        if not orphans:
            break
        time.sleep(0.25)
    _kill_all(orphans)
    result = Result(case, "", "", statuses[0], stdout, stderr)
    signalled = case.kill[0] if case.kill and not callable(case.kill[0]) else None
    if hung:
        result.outcome, result.detail = "hang", f"no exit within {case.timeout_s * LOAD_SCALE:g} s"
    elif held:
        result.outcome, result.detail = "orphan", "the command ended but a process it " \
            f"started held its output open {case.timeout_s * LOAD_SCALE:g} s"
    elif orphans:
        result.outcome, result.detail = "orphan", f"{len(orphans)} process(es) alive " \
                                                  f"{ORPHAN_GRACE_S:g} s after the end"
    elif "Traceback (most recent call last)" in stdout + stderr:
        lines = (stdout + stderr).strip().splitlines()
        result.outcome, result.detail = "traceback", lines[-1][:200] if lines else ""
    elif any((s < 0 and -s != signalled) or (s >= 128 and s not in case.expected_status
                                             and s - 128 != signalled) for s in statuses):
        result.outcome, result.detail = "crash", f"exit status {statuses}: {last_line(stderr)}"
    else:
        accepted = all(s == 0 for s in statuses)
        try:
            problem = case.check(result, work) if case.check else None
        except subprocess.TimeoutExpired as error:
            problem = f"hang: a command of the case's check: {' '.join(error.cmd)[:120]}"
        except Exception as error:  # the harness's own check broke: report it
            problem = f"traceback: harness check failed: {error!r}"
        if result.status != statuses[0]:  # the check found a refusal further on
            accepted, stderr = False, result.stderr
        if problem:
            result.outcome, result.detail = problem.split(": ", 1)
        elif case.expect == "refuse" and accepted and signalled is None:
            result.outcome = "accepted but wrong"
            result.detail = "exit 0 on an invalid input: " + last_line(stdout)
        elif case.expect == "accept" and not accepted and signalled is None:
            result.outcome, result.detail = "wrong refusal", last_line(stderr)
        elif not accepted and signalled is None and not last_line(stderr + stdout):
            result.outcome, result.detail = "crash", f"exit {statuses} without a message"
        else:
            result.outcome = "accepted" if accepted else "refused"
            result.detail = last_line(stderr if not accepted else stdout)
    if result.outcome not in BAD:
        shutil.rmtree(work, ignore_errors=True)
    else:  # kept for a look: the command's output beside its files
        (work / "ADV_OUTPUT.txt").write_text(f"argv: {argv}\nstatus: {statuses}\n"
                                             f"--- stdout\n{stdout}\n--- stderr\n{stderr}")
    return result


# -- the cases -----------------------------------------------------------------------------
CASES: list[Case] = []


def case(group: str, label: str, expect: str = "refuse", **options: Any
         ) -> Callable[[Callable[[Path], list[str]]], Callable[[Path], list[str]]]:
    def register(setup: Callable[[Path], list[str]]) -> Callable[[Path], list[str]]:
        CASES.append(Case(group, label, setup, expect, **options))
        return setup
    return register


def scene_check(label: str, writer: Callable[[Path], Path], expect: str = "refuse",
                solve: bool | None = None, extra: tuple[str, ...] = ()) -> None:
    """``orientflow-scenes check`` on a written file; with ``solve`` (default: when
    acceptance is allowed) an accepted file is also run by the app and must complete."""
    def setup(work: Path) -> list[str]:
        path = writer(work)
        return [cli("orientflow-scenes"), "check", str(path), *extra]

    def check(result: Result, work: Path) -> str | None:
        if result.status != 0 or not (solve if solve is not None else expect != "refuse"):
            return None
        path = next(p for p in work.iterdir() if p.suffix in (".h5", ".npz", ".mat"))
        names = f"scene.names=['{path}']"
        done = subprocess.run([cli("orientflow"), "scene=file", names,
                               f"hydra.run.dir={work / 'run'}", "output=minimal",
                               *[f"+scene.mapping.{k}={v}" for k, v in ()]],
                              capture_output=True, text=True, timeout=2 * TIMEOUT_S, cwd=work)
        if "Traceback" in done.stdout + done.stderr:
            return "traceback: the app on the accepted file: " + last_line(done.stderr)
        if done.returncode != 0 and expect == "either":
            result.status = done.returncode  # a clear refusal by the app is a refusal
            result.stderr += done.stderr
            return None
        if done.returncode != 0:
            return ("wrong refusal: check said ok but the app refused: "
                    + last_line(done.stderr))
        return run_completed()(result, work)

    fmt = "h5" if label.startswith("h5") else label.split()[0]
    CASES.append(Case(f"scene {fmt}", label, setup, expect, check=check))


def h5(label: str, edit: Callable[[Any], None], expect: str = "refuse", **options: Any) -> None:
    scene_check(f"h5 {label}", lambda w: write_h5(w / "s.h5", edit), expect, **options)


def npz(label: str, expect: str = "refuse", drop: tuple[str, ...] = (), extra=(),
        **changes: Any) -> None:
    scene_check(f"npz {label}", lambda w: write_npz(w / "s.npz", drop, **changes), expect,
                extra=tuple(extra))


def mat(label: str, expect: str = "refuse", drop: tuple[str, ...] = (), extra=(),
        **changes: Any) -> None:
    scene_check(f"mat {label}", lambda w: write_mat(w / "s.mat", drop, **changes), expect,
                extra=tuple(extra))


def _set(key: str, index: Any, value: Any) -> Callable[[Any], None]:
    def change(array: np.ndarray) -> np.ndarray:
        array = array.astype(float)
        array[index] = value
        return array
    return transform(key, change)


def _register_scene_cases() -> None:
    a = base_arrays()
    # .h5: dtypes, shapes, NaN/inf patterns, empty arrays, grids
    h5("u float16", transform("u", lambda d: d.astype(np.float16)), "either")
    h5("x int64 coordinates", transform("x", lambda d: np.arange(d.size) * 3), "either")
    h5("u big-endian", transform("u", lambda d: d.astype(">f8")), "accept")
    h5("u shape (ny, nx, 1)", transform("u", lambda d: d[..., None]))
    h5("x empty", replace("x", np.zeros(0)))
    h5("u and v empty", chain(replace("u", np.zeros((0, 0))), replace("v", np.zeros((0, 0)))))
    h5("x scalar dataset", replace("x", 3.0))
    h5("y decreasing", transform("y", lambda d: d[::-1].copy()))
    h5("x duplicated node", _set("x", 3, a["x"][2]))
    h5("y NaN", _set("y", 4, np.nan))
    h5("x inf last", _set("x", -1, np.inf))
    h5("v NaN whole last row", _set("v", -1, np.nan))
    h5("v -inf one node", _set("v", (5, 4), -np.inf))
    h5("u 1e200", _set("u", (5, 4), 1e200))
    h5("measurement all NaN", transform("measurement", lambda d: np.full(d.shape, np.nan)))
    h5("measurement_valid all False", replace("measurement_valid", np.zeros((NY, NX), bool)),
       "either")
    h5("measurement_valid float 0/1", replace("measurement_valid", np.ones((NY, NX))), "either")
    h5("A_inlet float16", transform("A_inlet", lambda d: d.astype(np.float16)), "either")
    h5("A_inlet isotropic", transform("A_inlet", lambda d: np.broadcast_to(
        np.eye(3) / 3, d.shape).copy()), "accept")
    h5("grad_exact NaN", replace("grad_exact", np.full((NY, NX, 3, 3), np.nan)))
    h5("spacing 1e7 mm", transform("x", lambda d: np.arange(d.size) * 1e7))
    h5("x offset 1e15 mm (still uniform)", transform("x", lambda d: d + 1e15), "either")
    h5("x offset 1e17 mm (spacing below ulp)", transform("x", lambda d: d + 1e17))
    h5("u datetime64", replace("u", np.zeros((NY, NX), "datetime64[s]").astype("i8")
                               .view("<M8[s]").astype("S32")))
    h5("u enum dtype", lambda f: (f.__delitem__("u"), f.create_dataset(
        "u", data=np.zeros((NY, NX), "i1"), dtype=__import__("h5py").enum_dtype(
            {"A": 0, "B": 1}, basetype="i1"))))
    h5("u fill value NaN never written", lambda f: (f.__delitem__("u"), f.create_dataset(
        "u", shape=(NY, NX), dtype="f8", fillvalue=np.nan, chunks=(3, 3))))
    h5("u fletcher32 + shuffle + gzip", lambda f: (lambda d: (f.__delitem__("u"), f.create_dataset(
        "u", data=d, shuffle=True, fletcher32=True, compression="gzip", chunks=(4, 3))))(
        f["u"][()]), "accept")
    h5("u lzf + scaleoffset", lambda f: (lambda d: (f.__delitem__("u"), f.create_dataset(
        "u", data=d, compression="lzf", scaleoffset=6, chunks=(4, 3))))(f["u"][()]), "either")
    h5("junk dataset 1e9 values gzip", lambda f: f.create_dataset(
        "junk", shape=(1_000_000_000,), dtype="u1", chunks=(1 << 20,), compression="gzip"),
        "either")
    h5("provenance 20 MB string", attr("provenance", json.dumps({"x": "a" * 20_000_000})),
       "either", solve=False)
    h5("grain 1000 nested lists", attr("grain", json.dumps({"g": [[[[]]]] * 100000})),
       "either", solve=False)
    h5("name unicode emoji", attr("name", "名前🌀"), "accept")
    h5("name right-to-left override", attr("name", "evil\u202eh5.exe"), "either")
    h5("name zero-width joiner only", attr("name", "\u200d"), "either")
    h5("name 300 characters", attr("name", "n" * 300), "either")
    h5("name with slash dots", attr("name", "../../etc/passwd"), "either")
    h5("name HTML tag", attr("name", "<img src=x onerror=alert(1)>"), "either")
    h5("r_g numpy bool", attr("r_g", np.bool_(True)))
    h5("r_g one-element array", attr("r_g", np.array([0.6])), "either")
    h5("r_g 1e-320 subnormal", attr("r_g", 1e-320), "either")
    h5("window booleans", replace("window", np.array([True, True, False, True])))
    h5("window negative", replace("window", np.array([-5, 10, 1, 8])))
    h5("window reversed", replace("window", np.array([10, 1, 8, 1])))
    h5("window int64 max", replace("window", np.array([0, 2**62, 0, 2**62])))
    h5("geometry unknown", attr("geometry", "spherical"))
    h5("geometry axisymmetric with negative x", chain(attr("geometry", "axisymmetric"),
                                                     transform("x", lambda d: d - 12.0)))
    h5("geometry axisymmetric x >= 0", chain(attr("geometry", "axisymmetric"),
                                            transform("x", lambda d: d - d.min())), "either")
    h5("format_version bool True", attr("format_version", np.bool_(True)))
    h5("format_version 1e300", attr("format_version", 1e300))
    h5("measurement Q11 = 0.5, Q12 = 0.5 everywhere", transform("measurement", lambda d: (
        np.broadcast_to(np.array([[0.5, 0.5], [0.5, -0.5]]), d.shape).copy())), "either")
    h5("validation complex", replace("validation/A", np.zeros((NY, NX), complex)))
    h5("validation strings", replace("validation/A", np.full((NY, NX), b"ab")))
    h5("validation scalar", replace("validation/A", 1.0))

    def one_row(work: Path) -> Path:
        def cut(f: Any) -> None:
            for key in ("y", "u", "v", "measurement"):
                data = f[key][()][:1]
                del f[key]
                f[key] = data
            del f["window"]
        return write_h5(work / "s.h5", cut)

    def grid_file(nx: int, ny: int, suffix: str) -> Callable[[Path], Path]:
        def write(work: Path) -> Path:
            g = grid_scene_arrays(nx, ny)
            g.update({"r_g": 0.5, "convention": "long_axis", "name": f"grid_{nx}x{ny}"})
            if suffix == ".npz":
                np.savez(work / "s.npz", **g)
            else:
                import scipy.io

                scipy.io.savemat(work / "s.mat", g)
            return work / f"s{suffix}"
        return write

    scene_check("h5 one-row grid", lambda w: one_row(w), "either")
    scene_check("npz one-column grid", grid_file(1, 12, ".npz"), "either")
    scene_check("npz one-row grid", grid_file(9, 1, ".npz"), "either")
    scene_check("mat one-column grid", grid_file(1, 12, ".mat"), "either")
    scene_check("mat two-by-two grid", grid_file(2, 2, ".mat"), "either")

    # .npz
    npz("x 0-d", x=np.array(3.0))
    npz("u datetime64", u=np.zeros((NY, NX), "datetime64[s]"))
    npz("u unicode strings", u=np.full((NY, NX), "abc"))
    npz("u structured dtype", u=np.zeros((NY, NX), [("a", "f8"), ("b", "f8")]))
    npz("u float16", "either", u=a["u"].astype(np.float16))
    npz("x decreasing", "either", x=a["x"][::-1].copy(), u=a["u"][:, ::-1].copy())
    npz("v NaN whole last row", v=np.where(np.arange(NY)[:, None] == NY - 1, np.nan, a["v"]))
    npz("Q12 inf", Q12=np.where(np.arange(NX)[None, :] == 3, np.inf, a["Q12"]))
    npz("Q11 NaN with --missing mask", "either", extra=("--missing", "mask"),
        Q11=np.where((np.arange(NY)[:, None] == 6) & (np.arange(NX) == 4), np.nan, a["Q11"]))
    npz("measurement_valid int 0/1", "either", measurement_valid=np.ones((NY, NX), int))
    npz("r_g shape (1, 1)", "either", r_g=np.array([[0.6]]))
    npz("r_g bool", r_g=np.array(True))
    npz("name an int array", "either", name=np.arange(3))
    npz("x and y swapped meshgrids", x=np.meshgrid(a["x"], a["y"])[1],
        y=np.meshgrid(a["x"], a["y"])[0])
    npz("convention empty string", convention="")

    def npz_special(label: str, build: Callable[[Path], Path], expect: str = "refuse") -> None:
        scene_check(f"npz {label}", build, expect)

    def empty_archive(work: Path) -> Path:
        np.savez(work / "s.npz")
        return work / "s.npz"

    def duplicate_member(work: Path) -> Path:
        import zipfile

        path = write_npz(work / "s.npz")
        with zipfile.ZipFile(path, "a") as z, __import__("warnings").catch_warnings():
            __import__("warnings").simplefilter("ignore")
            buffer = __import__("io").BytesIO()
            np.save(buffer, -base_arrays()["v"])  # a second, upward 'v'
            z.writestr("v.npy", buffer.getvalue())
        return path

    def bomb_member(work: Path) -> Path:
        path = work / "s.npz"
        arrays = {k: v for k, v in base_arrays().items()}
        arrays.update({"r_g": 0.6, "convention": "long_axis", "name": "bomb"})
        np.savez_compressed(path, junk=np.zeros(400_000_000, np.uint8), **arrays)
        return path

    def truncated_member(work: Path) -> Path:
        import zipfile

        path = write_npz(work / "s.npz")
        with zipfile.ZipFile(path, "a") as z:
            z.writestr("u2.npy", b"\x93NUMPY\x01\x00v\x00{'descr': '<f8', 'fortran_order': "
                                 b"False, 'shape': (12, 9), }" + b" " * 40 + b"\n" + b"\0" * 8)
        return path

    def header_lies(work: Path) -> Path:
        import io as _io
        import zipfile

        path = write_npz(work / "s.npz", drop=("u",))
        buffer = _io.BytesIO()
        np.save(buffer, base_arrays()["u"])
        raw = buffer.getvalue()[:-400]  # the header says (12, 9); the data is short
        with zipfile.ZipFile(path, "a") as z:
            z.writestr("u.npy", raw)
        return path

    npz_special("empty archive", empty_archive)
    npz_special("duplicated member v.npy", duplicate_member)
    npz_special("unused member 400 MB compressed", bomb_member, "either")
    npz_special("unused truncated member", truncated_member, "either")
    npz_special("u header longer than its data", header_lies)

    # .mat
    def mat73(work: Path) -> Path:
        import h5py

        path = work / "s.mat"
        with h5py.File(path, "w", userblock_size=512) as f:
            for key, value in base_arrays().items():
                f[key] = value
        with open(path, "r+b") as handle:
            handle.write(b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Wed Dec 23 "
                         b"10:00:00 2026 HDF5 schema 1.00 .".ljust(116) + b"\0" * 8
                         + b"\x00\x02IM")
        return path

    def mat_struct(work: Path) -> Path:
        return write_mat(work / "s.mat", u={"a": np.ones(3)})

    def mat_sparse(work: Path) -> Path:
        import scipy.sparse

        return write_mat(work / "s.mat", u=scipy.sparse.csr_matrix(base_arrays()["u"]))

    scene_check("mat v7.3 (HDF5 inside)", mat73)
    scene_check("mat u a struct", mat_struct)
    scene_check("mat u sparse", mat_sparse)
    mat("x a char array", x="abcdefghi")
    mat("int16 coordinates", "either", x=(np.arange(NX) * 3).astype(np.int16),
        y=(np.arange(NY) * 3).astype(np.int16))
    mat("u uint64 max", u=np.full((NY, NX), np.iinfo(np.uint64).max))
    mat("u empty matrix", u=np.zeros((0, 0)))
    mat("Q11 3-D", Q11=np.zeros((NY, NX, 2)))
    mat("upper-case names U V", drop=("u", "v"), U=a["u"], V=a["v"])
    mat("--window-matlab 0 10 0 5", extra=("--window-matlab", "0", "10", "0", "5"))
    mat("--r-g nan", extra=("--r-g", "nan"))
    mat("--lift-fraction 2", extra=("--lift-fraction", "2"))


# -- convert -------------------------------------------------------------------------------
def _register_convert_cases() -> None:
    def convert(label: str, destination: str, expect: str = "refuse", extra: tuple = (),
                pre: Callable[[Path], None] | None = None, check: Check | None = None,
                **options: Any) -> None:
        def setup(work: Path) -> list[str]:
            write_npz(work / "in.npz")
            if pre:
                pre(work)
            return [cli("orientflow-scenes"), "convert", str(work / "in.npz"),
                    destination.format(work=work), *extra]
        CASES.append(Case("convert", f"convert {label}", setup, expect, check=check,
                          **options))

    def readable(name: str) -> Check:
        def check(result: Result, work: Path) -> str | None:
            if result.status != 0:
                return None if not (work / name).exists() or _loads(work / name) else \
                    f"lost file: refused but left a damaged {name}"
            return None if _loads(work / name) else f"accepted but wrong: {name} unreadable"
        return check

    convert("into a missing directory", "{work}/nope/out.h5", "either",
            check=readable("nope/out.h5"))
    convert("onto an existing directory", "{work}/d", pre=lambda w: (w / "d.h5").mkdir()
            or (w / "d").mkdir())
    convert("onto a directory named out.h5", "{work}/out.h5", pre=lambda w: (w / "out.h5")
            .mkdir(), check=lambda r, w: None if (w / "out.h5").is_dir() else
            "lost file: the directory out.h5 was replaced")
    convert("suffix .H5", "{work}/out.H5", "either", check=readable("out.H5"))
    convert("destination '-'", "-", "either")
    convert("onto another scene file", "{work}/other.h5", "either",
            pre=lambda w: write_h5(w / "other.h5"), check=readable("other.h5"))
    convert("--r-g inf", "{work}/out.h5", extra=("--r-g", "inf"))
    convert("--r-g 5", "{work}/out.h5", extra=("--r-g", "5"))
    convert("--window reversed", "{work}/out.h5", extra=("--window", "5", "3", "0", "4"))
    convert("--map nonsense=foo", "{work}/out.h5", extra=("--map", "nonsense=foo"))
    convert("--map u=", "{work}/out.h5", extra=("--map", "u="))
    convert("--mapping missing file", "{work}/out.h5", extra=("--mapping", "nope.yaml"))
    convert("--mapping a YAML list", "{work}/out.h5", extra=("--mapping", "m.yaml"),
            pre=lambda w: (w / "m.yaml").write_text("- u\n- v\n"))
    convert("--mapping bad YAML", "{work}/out.h5", extra=("--mapping", "m.yaml"),
            pre=lambda w: (w / "m.yaml").write_text("u: [unclosed\n"))
    convert("--mapping binary file", "{work}/out.h5", extra=("--mapping", "m.yaml"),
            pre=lambda w: (w / "m.yaml").write_bytes(os.urandom(256)))
    convert("full disk (ulimit -f 4)", "{work}/out.h5", ulimit_f=4,
            check=lambda r, w: "lost file: a partial out.h5 was left" if (
                w / "out.h5").exists() and not _loads(w / "out.h5") else None)
    convert("two at once into one file", "{work}/out.h5", "either", concurrent=3,
            check=readable("out.h5"))
    convert("Ctrl-C at start", "{work}/out.h5", "either",
            kill=(signal.SIGINT, 1.0), expected_status=(130,),
            check=lambda r, w: "lost file: a damaged out.h5 was left" if (
                w / "out.h5").exists() and not _loads(w / "out.h5") else None)


def _loads(path: Path) -> bool:
    from orientflow.errors import OrientflowError
    from orientflow.scenes.io import load_scene

    try:
        load_scene(path)
    except OrientflowError:
        return False
    return True


# -- the app: overrides of every group, interpolations -------------------------------------
def app(label: str, *overrides: str, expect: str = "refuse", check: Check | None = None,
        pre: Callable[[Path], None] | None = None, run_dir: str | None = "run",
        **options: Any) -> None:
    def setup(work: Path) -> list[str]:
        if pre:
            pre(work)
        directory = [f"hydra.run.dir={work / run_dir}"] if run_dir else []
        return [cli("orientflow"), *directory, *overrides]
    if check is None and expect != "refuse":
        check = run_completed(run_dir or "run")
    CASES.append(Case("app", f"app {label}", setup, expect, check=check, **options))


QUICK = ("scene=synthetic_hopper", "scene.generator.nx=12", "scene.generator.ny=16",
         "output=minimal")


def small_file(work: Path) -> Path:
    return write_h5(work / "small.h5")


SMALL = ("scene=file", "scene.names=[small.h5]", "output=minimal", "inlet.fraction=keep")


def _register_app_cases() -> None:
    for override in ("solve.v_min=-1", "solve.v_min=1e300", "solve.divergence_bound=0",
                     "solve.max_courant=-1", "solve.space=banana", "solve.on_failure=ignore",
                     "solve.stagnant_noise=inf", "solve.velocity_noise=-0.5",
                     "solve.exact_gradient=maybe", "scheme=implicit scheme.tol=-1",
                     "scheme=implicit scheme.max_iterations=0",
                     "scheme=implicit scheme.max_iterations=1000000000000",
                     "law=linear_zeta law.lam_a=nan", "law=linear_zeta law.lam_a=1e308",
                     "law=spline law.shape=wiggly", "law=spline law.smoothness=-1",
                     "gradient=smoothing_spline gradient.divergence_free=2",
                     "gradient=gaussian gradient.twicing=[1]",
                     "optimizer=nelder_mead optimizer.budget=0",
                     "optimizer=nelder_mead optimizer.budget=-5",
                     "optimizer=nelder_mead optimizer.time_limit_s=-1",
                     "optimizer=nelder_mead optimizer.tol=nan",
                     "optimizer=nelder_mead optimizer.initial_step=0",
                     "optimizer=cma optimizer.budget=1e30", "fit.num_workers=0",
                     "fit.num_workers=100000", "optimizer=nelder_mead law=linear_zeta "
                     "fit.free=[nope]", "optimizer=nelder_mead law=linear_zeta "
                     "fit.bounds={lam_a:[nan,1]}", "checks.bootstrap=-1",
                     "checks.profile_points=1", "checks.executor=mpi", "checks.num_workers=0",
                     "checks.profile_width=-3", "checks.seed=-1", "inlet.rounds=-1",
                     "score.representation=t", "workflow=nonexistent",
                     "workflow=../../etc/passwd", "output=nonexistent",
                     "output.plots=sometimes", "scene=file scene.names=[]",
                     "scene=file scene.names=notalist", "scene=file scene.mapping.u=123",
                     "solve.v_min=${now:%H-%M}", "law=linear_zeta law.lam_a=${oc.decode:'[1,2]'}",
                     "solve.substeps=${oc.env:HOME}", "+solve.extra=${hydra:runtime.cwd}",
                     "scene.generator.B=²", "scene=synthetic_hopper scene.generator.r_g=1.0",
                     "scene=synthetic_hopper scene.generator.spacing=0",
                     "scene=synthetic_hopper scene.generator._target_=os.system"):
        parts = override.split(" ")
        scene = () if any(p.startswith("scene=") for p in parts) else QUICK[:3]
        output = () if any(p.startswith("output") for p in parts) else ("output=minimal",)
        app(override, *scene, *parts, *output)
    app("scene=synthetic_hopper scene.generator.outlet_width=1e9", "scene=synthetic_hopper",
        "scene.generator.outlet_width=1e9", "output=minimal", expect="either")
    app("inlet.fraction=-0.0", *SMALL[:3], "inlet.fraction=-0.0", expect="accept",
        pre=small_file)
    app("inlet.fraction=1e-320", *SMALL[:3], "inlet.fraction=1e-320", expect="accept",
        pre=small_file)
    app("solve.substeps=${oc.select:nope,2}", *QUICK, "solve.substeps=${oc.select:nope,2}",
        expect="accept")
    app("scene.names with one file twice", "scene=file", "scene.names=[small.h5,small.h5]",
        "output=minimal", "inlet.fraction=keep", expect="either", pre=small_file)
    app("--cfg job with a bad value", *QUICK, "solve.substeps=abc", "--cfg", "job")
    app("override value of 400 digits (run-directory name)", *QUICK,
        "solve.v_min=0." + "1" * 400, run_dir=None, expect="either",
        check=lambda r, w: None if r.status != 0 or any(
            (p / "result.h5").exists() for p in w.rglob("*") if p.is_dir())
        else "lost file: exit 0 but no result.h5")
    app("scene file named with spaces and unicode", "scene=file",
        "scene.names=['ünï cödé.h5']", "output=minimal", "inlet.fraction=keep", expect="accept",
        pre=lambda w: write_h5(w / "ünï cödé.h5"))
    app("scene name HTML then compare --html", *SMALL, expect="either",
        pre=lambda w: write_h5(w / "small.h5", attr("name", "<b>x</b><script>1</script>")),
        check=both(run_completed(), _html_escaped))
    app("sweep with one bad job", "-m", *QUICK, "solve.substeps=1,0", "hydra.sweep.dir=sweep",
        run_dir=None, check=_sweep_keeps("sweep", 1))
    app("sweep joblib with one bad job", "-m", *QUICK, "hydra/launcher=joblib",
        "hydra.launcher.n_jobs=2", "solve.substeps=1,0", "hydra.sweep.dir=sweep",
        run_dir=None, check=_sweep_keeps("sweep", 1))


def _html_escaped(result: Result, work: Path) -> str | None:
    done = subprocess.run([cli("orientflow-compare"), str(work / "run"), "--html",
                           str(work / "r.html")], capture_output=True, text=True,
                          timeout=2 * TIMEOUT_S)
    if done.returncode != 0:
        return f"wrong refusal: compare --html: {last_line(done.stderr)}"
    if "<script>1</script>" in (work / "r.html").read_text(errors="replace"):
        return "accepted but wrong: the scene name's <script> reaches the HTML unescaped"
    return None


def _sweep_keeps(sweep: str, completed: int) -> Check:
    def check(result: Result, work: Path) -> str | None:
        found = list((work / sweep).glob("*/result.h5"))
        done = [p for p in found if result_of(p.parent)["status"] in ("completed", b"completed")]
        if len(done) < completed:
            return f"lost file: {len(done)} completed job(s) of the sweep, expected {completed}"
        return None
    return check


# -- plugin laws ---------------------------------------------------------------------------
PLUGIN = textwrap.dedent('''
    import os, sys, time
    import numpy as np
    from orientflow.laws import Nadler
    from orientflow.laws.base import Law, Parameter

    class NaNLaw(Nadler):
        def compute(self, x):
            lam, psi = super().compute(x)
            return np.full_like(lam, np.nan), psi

    class ShapeLaw(Nadler):
        inputs = ("r_g", "A")
        def compute(self, x):
            return np.zeros(7), np.zeros(3)

    class RaisingLaw(Nadler):
        def compute(self, x):
            raise ValueError("my law broke")

    class BigLamLaw(Nadler):
        def compute(self, x):
            lam, psi = super().compute(x)
            return lam * 0 + 5.0, psi

    class NegativePsiLaw(Nadler):
        def compute(self, x):
            lam, psi = super().compute(x)
            return lam, psi * 0 - 1.0

    class InfLaw(Nadler):
        def compute(self, x):
            lam, psi = super().compute(x)
            return lam, psi * 0 + np.inf

    class NoneLaw(Nadler):
        def compute(self, x):
            return None

    class TextLaw(Nadler):
        def compute(self, x):
            return "lam", "psi"

    class ComplexLaw(Nadler):
        def compute(self, x):
            lam, psi = super().compute(x)
            return lam + 1j, psi

    class SlowLaw(Nadler):
        def compute(self, x):
            time.sleep(30)
            return super().compute(x)

    class ExitLaw(Nadler):
        def compute(self, x):
            sys.exit(3)

    class InterruptLaw(Nadler):
        def compute(self, x):
            raise KeyboardInterrupt

    class InitLaw(Nadler):
        def __init__(self, **values):
            raise RuntimeError("cannot build")

    class NotALaw:
        pass
''')


def plugin_law(module: str, source: str, label: str, target: str, expect: str,
               extra: tuple = (), **options: Any) -> None:
    """An app case whose law is ``module.target``, a plugin written from ``source`` into the
    case's directory beside the small scene."""
    def pre(work: Path) -> None:
        (work / f"{module}.py").write_text(source)
        small_file(work)
    app(f"plugin law {label}", *SMALL, f"law._target_={module}.{target}", *extra,
        expect=expect, pre=pre, **options)


def _register_plugin_cases() -> None:
    def plugin(label: str, target: str, expect: str = "refuse", extra: tuple = (),
               **options: Any) -> None:
        plugin_law("advlaws", PLUGIN, label, target, expect, extra, **options)

    plugin("returns NaN lam", "NaNLaw")
    plugin("returns the wrong shape", "ShapeLaw")
    plugin("raises ValueError", "RaisingLaw")
    plugin("returns lam = 5", "BigLamLaw", "either")
    plugin("returns psi = -1", "NegativePsiLaw", "either")
    plugin("returns psi = inf", "InfLaw")
    plugin("returns None", "NoneLaw")
    plugin("returns strings", "TextLaw")
    plugin("returns complex lam", "ComplexLaw")
    plugin("sleeps (limit 2 s)", "SlowLaw", env={"ORIENTFLOW_LAW_TIME_LIMIT_S": "2"})
    plugin("sleeps in a fit with 2 workers (limit 2 s)", "SlowLaw",
           extra=("optimizer=nelder_mead", "optimizer.budget=4", "fit.num_workers=2"),
           env={"ORIENTFLOW_LAW_TIME_LIMIT_S": "2"})
    plugin("calls sys.exit(3)", "ExitLaw")
    plugin("raises KeyboardInterrupt", "InterruptLaw", expected_status=(130,))
    plugin("__init__ raises", "InitLaw")
    plugin("not a Law subclass", "NotALaw")
    plugin("module does not exist", "nomodule.Law".replace("advlaws.", ""))


# -- file-system faults --------------------------------------------------------------------
def _register_filesystem_cases() -> None:
    app("run dir below a file", *QUICK, run_dir="afile/sub", pre=lambda w: (w / "afile")
        .write_text("keep me"), check=file_intact("afile"))
    app("run dir is a file", *QUICK, run_dir="afile", pre=lambda w: (w / "afile")
        .write_text("keep me"), check=lambda r, w: None if (w / "afile").read_text() ==
        "keep me" else "lost file: afile overwritten")
    app("run dir /proc/self", *QUICK, "hydra.run.dir=/proc/self", run_dir=None)
    app("run dir empty string", *QUICK, "hydra.run.dir=''", run_dir=None)
    app("TMPDIR missing", *QUICK, expect="accept", env={"TMPDIR": "/nonexistent/tmp"})
    app("MPLCONFIGDIR a file", *QUICK[:3], "output=standard", expect="accept",
        env={"MPLCONFIGDIR": "/etc/hostname"})
    app("HOME missing", *QUICK, expect="accept", env={"HOME": "/nonexistent"})
    app("full disk in figures (ulimit -f 40, output=standard)", *QUICK[:3], "output=standard",
        ulimit_f=40, expect="either",
        check=compare_status("run", ("completed", "failed")))
    app("full disk in a fit (ulimit -f 20)", *SMALL, "optimizer=nelder_mead",
        "law=linear_zeta", "optimizer.budget=4", "fit.uncertainty=false", pre=small_file,
        ulimit_f=20, expect="either", check=compare_status("run", ("completed", "failed")))

    def compare_into(label: str, *extra: str, expect: str = "refuse", ulimit: int | None = None,
                     pre: Callable[[Path], None] | None = None, check: Check | None = None
                     ) -> None:
        def setup(work: Path) -> list[str]:
            _make_runs(work)
            if pre:
                pre(work)
            return [cli("orientflow-compare"), str(work / "runs"), *extra]
        CASES.append(Case("compare", f"compare {label}", setup, expect, ulimit_f=ulimit,
                          check=check))

    compare_into("--csv into a missing directory", "--csv", "nope/t.csv")
    compare_into("--csv onto a directory", "--csv", "d", pre=lambda w: (w / "d").mkdir())
    compare_into("--csv full disk (ulimit -f 0)", "--csv", "t.csv", ulimit=0)
    compare_into("--html full disk (ulimit -f 1)", "--html", "t.html", ulimit=1)
    compare_into("--figure .txt suffix", "--figure", "t.txt", expect="either")
    compare_into("--figure full disk (ulimit -f 2)", "--figure", "t.png", ulimit=2)
    compare_into("--markdown onto /proc/version", "--markdown", "/proc/version")
    compare_into("--sort unknown column", "--sort", "nope")
    compare_into("--filter without =", "--filter", "law")
    compare_into("--filter unknown column", "--filter", "nope=1", expect="either")
    compare_into("--plot bad metric", "--plot", "nope:law.lam_a")
    compare_into("--plot non-numeric key", "--plot", "e_a:scene", expect="either")
    compare_into("--models without fits", "--models", expect="either")
    compare_into("--csv onto the run's result.h5", "--csv", "runs/r1/result.h5",
                 check=lambda r, w: None if _result_ok(w / "runs/r1") else
                 "lost file: runs/r1/result.h5 overwritten by the table")
    compare_into("--html onto its own input tree", "--html", "runs", expect="refuse")


_CACHE_LOCK = threading.Lock()


def _make_runs(work: Path) -> None:
    """Two small completed runs under work/runs (made once, copied)."""
    cache = Path(os.environ.get("ADV_CACHE", "/tmp")) / "adv_runs_cache"
    with _CACHE_LOCK:
        _make_cache(cache)
    shutil.copytree(cache, work / "runs")


def _make_cache(cache: Path) -> None:
    if not (cache / "r2" / "result.h5").exists():
        shutil.rmtree(cache, ignore_errors=True)
        cache.mkdir(parents=True)
        for name, fraction in (("r1", "keep"), ("r2", "0.3")):
            write_h5(cache / "small.h5")
            subprocess.run([cli("orientflow"), f"hydra.run.dir={cache / name}", "scene=file",
                            f"scene.names=[{cache / 'small.h5'}]", "output=minimal",
                            f"inlet.fraction={fraction}"], check=True, capture_output=True,
                           timeout=10 * TIMEOUT_S)


def _result_ok(run: Path) -> bool:
    try:
        return result_of(run)["status"] in ("completed", b"completed")
    except Exception:
        return False


# -- compare on damaged runs ---------------------------------------------------------------
_NOT_COMPLETED = ("unreadable", "failed", "incomplete", "interrupted")


def _compare_damaged(label: str, damage: Callable[[Path], None], expect: str = "either",
                     allowed: tuple[str, ...] = ("completed", *_NOT_COMPLETED),
                     wrong: str = "the damaged run shows as completed") -> None:
    """A compare case: two runs r1 and r2, ``damage(runs folder)`` breaks r1; compare must
    keep r2 in its table and show r1 completed only where ``allowed`` says so."""
    def setup(work: Path) -> list[str]:
        _make_runs(work)
        damage(work / "runs")
        return [cli("orientflow-compare"), str(work / "runs"), "--format", "csv"]

    def check(result: Result, work: Path) -> str | None:
        if result.status != 0:
            return None
        if "r2" not in result.stdout:
            return "lost file: the healthy run r2 is missing from the table"
        rows = list(csv.DictReader(result.stdout.splitlines()))
        r1 = [r.get("status", "") for r in rows if r.get("run", "").rstrip("/").endswith("r1")]
        if "completed" in r1 and "completed" not in allowed:  # the status column only
            return f"accepted but wrong: {wrong}"
        return None
    CASES.append(Case("compare", f"compare {label}", setup, expect, check=check))


def _register_compare_cases() -> None:
    def damaged(label: str, damage: Callable[[Path], None], expect: str = "either",
                allowed: tuple[str, ...] = ("completed", *_NOT_COMPLETED)) -> None:
        _compare_damaged(label, lambda runs: damage(runs / "r1"), expect, allowed)

    def fifo(run: Path) -> None:
        (run / "result.h5").unlink()
        os.mkfifo(run / "result.h5")

    def symlink_to(target: str) -> Callable[[Path], None]:
        def damage(run: Path) -> None:
            (run / "result.h5").unlink()
            (run / "result.h5").symlink_to(target)
        return damage

    not_done = _NOT_COMPLETED
    damaged("result.h5 zero bytes", lambda r: (r / "result.h5").write_bytes(b""),
            allowed=not_done)
    damaged("result.h5 a FIFO", fifo, allowed=not_done)
    damaged("result.h5 a symlink to /dev/zero", symlink_to("/dev/zero"), allowed=not_done)
    damaged("result.h5 a symlink to /dev/urandom", symlink_to("/dev/urandom"),
            allowed=not_done)
    damaged("result.h5 a directory", lambda r: ((r / "result.h5").unlink(),
                                                (r / "result.h5").mkdir()), allowed=not_done)
    damaged("result.h5 a dangling symlink", symlink_to("/nonexistent/x.h5"), allowed=not_done)
    damaged("result.h5 symlink to the other run's", symlink_to("../r2/result.h5"),
            allowed=not_done)
    damaged(".hydra/overrides.yaml garbage", lambda r: ((r / ".hydra").mkdir(exist_ok=True),
                                                        (r / ".hydra/overrides.yaml")
                                                        .write_bytes(os.urandom(200))))
    damaged(".hydra/config.yaml a list", lambda r: ((r / ".hydra").mkdir(exist_ok=True),
                                                    (r / ".hydra/config.yaml")
                                                    .write_text("- 1\n- 2\n")))
    damaged(".hydra/overrides.yaml a mapping of ints",
            lambda r: ((r / ".hydra").mkdir(exist_ok=True),
                       (r / ".hydra/overrides.yaml").write_text("1: 2\n")))
    damaged("failure.json garbage with no result", lambda r: ((r / "result.h5").unlink(),
                                                              (r / "failure.json")
                                                              .write_bytes(b"\xff{{")),
            allowed=not_done)
    damaged("failure.json a JSON list", lambda r: ((r / "result.h5").unlink(),
                                                   (r / "failure.json").write_text("[1, 2]")),
            allowed=not_done)
    damaged("claim file binary", lambda r: ((r / "result.h5").unlink(),
                                            (r / ".orientflow-claim")
                                            .write_bytes(b"\0\xff" * 100)), allowed=not_done)
    damaged("directory symlink loop", lambda r: (r / "loop").symlink_to(".."))
    damaged("result.h5 10 MB of zeros", lambda r: (r / "result.h5")
            .write_bytes(b"\0" * 10_000_000), allowed=not_done)
    damaged("result.h5 status attribute 'completed\\n'",
            lambda r: _edit_result(r, lambda f: f.attrs.__setitem__("status", "completed\n")),
            allowed=not_done)
    damaged("result.h5 scores e_a inf", lambda r: _edit_result(
        r, lambda f: [g["scores"].attrs.__setitem__("e_a", np.inf)
                      for g in f["scenes"].values() if "scores" in g]))
    damaged("result.h5 scene name with escape codes", lambda r: _edit_result(
        r, lambda f: f.attrs.__setitem__("name", "\x1b]0;pwned\x07\x1b[2J")))
    CASES.append(Case("compare", "compare a path that does not exist",
                      lambda w: [cli("orientflow-compare"), str(w / "nope")]))
    CASES.append(Case("compare", "compare an empty directory",
                      lambda w: [cli("orientflow-compare"), str(w)], "either"))


def _edit_result(run: Path, edit: Callable[[Any], None]) -> None:
    import h5py

    with h5py.File(run / "result.h5", "a") as f:
        edit(f)


# -- signals and concurrency ---------------------------------------------------------------
def _exists(relative: str) -> Callable[[Path], bool]:
    return lambda work: (work / relative).exists()


FIT = (*SMALL, "optimizer=nelder_mead", "law=linear_zeta", "optimizer.budget=100000",
       "optimizer.tol=0", "optimizer.xtol=0", "fit.uncertainty=false",
       "fit.progress_interval_s=0.5")


def _fitting(work: Path) -> bool:
    """The fit has started: the log names its first evaluations."""
    log = work / "run" / "orientflow.log"
    return log.exists() and "fit" in log.read_text(errors="replace")


def _sweep_started(work: Path) -> bool:
    return any((work / "sweep").glob("*/orientflow.log"))


def _register_signal_cases() -> None:
    not_completed = compare_status("run", ("interrupted", "failed", "incomplete"))
    started = _exists("run/orientflow.log")
    for name, signum in (("SIGINT", signal.SIGINT), ("SIGTERM", signal.SIGTERM),
                         ("SIGHUP", signal.SIGHUP), ("SIGKILL", signal.SIGKILL)):
        app(f"{name} in a fit with 2 workers", *FIT, "fit.num_workers=2", pre=small_file,
            kill=(signum, _fitting), delay=2.0, expect="either", expected_status=(130, 143, 129),
            check=not_completed)
        app(f"{name} at start-up", *QUICK, kill=(signum, 0.3), expect="either",
            expected_status=(130, 143, 129), check=compare_status(
                "run", ("interrupted", "failed", "incomplete", "completed", "none")))
    app("SIGINT twice in a fit with 2 workers", *FIT, "fit.num_workers=2", pre=small_file,
        kill=(signal.SIGINT, _fitting), delay=2.0, expect="either", expected_status=(130,),
        env={"ADV_DOUBLE_SIGNAL": "1"}, check=not_completed)
    app("SIGTERM in bootstrap checks (processes, 2 workers)", *SMALL,
        "optimizer=nelder_mead", "law=linear_zeta", "optimizer.budget=6",
        "fit.uncertainty=false", "checks.bootstrap=50", "checks.num_workers=2",
        "checks.bootstrap_standard_errors=false", pre=small_file,
        kill=(signal.SIGTERM, _exists("run/orientflow.log")), expect="either",
        expected_status=(143,), check=compare_status(
            "run", ("interrupted", "failed", "incomplete", "checkpoint")))
    app("SIGKILL while writing result.h5 (output=full)", *QUICK[:3], "output=full",
        kill=(signal.SIGKILL, started), expect="either",
        check=compare_status("run", ("incomplete", "failed", "completed", "none")))
    app("SIGKILL in a joblib sweep", "-m", *FIT, "fit.num_workers=1", "hydra/launcher=joblib",
        "hydra.launcher.n_jobs=2", "law.lam_a=0.1,0.2", "hydra.sweep.dir=sweep", run_dir=None,
        pre=small_file, kill=(signal.SIGKILL, _sweep_started), delay=3.0, expect="either",
        check=lambda r, w: None)
    app("SIGTERM in a joblib sweep", "-m", *FIT, "fit.num_workers=1", "hydra/launcher=joblib",
        "hydra.launcher.n_jobs=2", "law.lam_a=0.1,0.2", "hydra.sweep.dir=sweep", run_dir=None,
        pre=small_file, kill=(signal.SIGTERM, _sweep_started), delay=3.0, expect="either",
        expected_status=(143,), check=lambda r, w: None)
    app("two runs into one directory at once", *QUICK, expect="either", concurrent=2,
        check=run_completed())
    app("three runs into one directory, one existing result", *QUICK, expect="either",
        concurrent=3, pre=lambda w: _make_runs(w),
        run_dir="runs/r1", check=lambda r, w: None if _result_ok(w / "runs/r1") else
        "lost file: the existing result was damaged")
    CASES.append(Case("compare", "compare SIGINT on a big tree", lambda w: (
        [_make_runs(w), [shutil.copytree(w / "runs", w / "runs" / f"c{k}") for k in range(8)],
         [cli("orientflow-compare"), str(w / "runs")]][-1]), "either",
        kill=(signal.SIGINT, 1.2), expected_status=(130,)))
    CASES.append(Case("scenes", "scenes check SIGTERM", lambda w: [
        cli("orientflow-scenes"), "check", str(write_h5(w / "s.h5"))], "either",
        kill=(signal.SIGTERM, 0.8), expected_status=(143,)))


# -- orientflow-measure --------------------------------------------------------------------
def _register_measure_cases() -> None:
    def measure(label: str, stack: Callable[[Path], Path], *extra: str, expect: str = "refuse",
                base: tuple[str, ...] = ("--pixel-size", "0.1", "--fps", "100", "--grain",
                                         "rice")) -> None:
        def setup(work: Path) -> list[str]:
            path = stack(work)
            return [cli("orientflow-measure"), str(path), *base, "-o", str(work / "o.h5"),
                    *extra]

        def check(result: Result, work: Path) -> str | None:
            if result.status == 0 and not _loads(work / "o.h5"):
                return "accepted but wrong: exit 0 but o.h5 is not a readable scene"
            return None
        CASES.append(Case("measure", f"measure {label}", setup, expect, check=check))

    def npy(array: Any, name: str = "s.npy") -> Callable[[Path], Path]:
        def write(work: Path) -> Path:
            np.save(work / name, array, allow_pickle=True)
            return work / name
        return write

    def huge_header(work: Path) -> Path:
        path = work / "s.npy"
        header = "{'descr': '<f4', 'fortran_order': False, 'shape': (100000, 100000, 100000), }"
        header = header.ljust(118) + "\n"
        path.write_bytes(b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little")
                         + header.encode() + b"\0" * 64)
        return path

    rng = np.random.default_rng(0)
    frames = rng.random((4, 96, 96)).astype(np.float32)
    measure("1-D stack", npy(np.zeros(10)))
    measure("one frame", npy(frames[:1]))
    measure("NaN frames", npy(np.full((4, 96, 96), np.nan, np.float32)))
    measure("empty stack", npy(np.zeros((0, 0, 0))))
    measure("object stack (pickle)", npy(np.array([None, 1], dtype=object)))
    measure("header of 1e15 values", huge_header)
    measure("garbage .tif", lambda w: (w / "s.tif").write_bytes(os.urandom(4000))
            or w / "s.tif")
    measure("--pixel-size 0", npy(frames), base=("--pixel-size", "0", "--fps", "100",
                                                  "--grain", "rice"))
    measure("--fps nan", npy(frames), base=("--pixel-size", "0.1", "--fps", "nan",
                                            "--grain", "rice"))
    measure("--roi reversed", npy(frames), "--roi", "50", "10", "0", "96")
    measure("--roi beyond the image", npy(frames), "--roi", "0", "500", "0", "96")
    measure("--patch 0", npy(frames), "--patch", "0")
    measure("--step -4", npy(frames), "--step", "-4")
    measure("--calibration bad JSON", npy(frames), "--calibration", "c.json")
    measure("output into a missing directory", npy(frames), "-o", "/nonexistent/o.h5")
    measure("constant frames", npy(np.ones((4, 96, 96), np.float32)), expect="either")


# == the third session's fresh pass (issue 24): new cases of the same kinds ================
PLUGIN3 = textwrap.dedent('''
    import numpy as np
    from orientflow.laws import Nadler

    class Float32Law(Nadler):
        def compute(self, x):
            lam, psi = super().compute(x)
            return lam.astype(np.float32), psi.astype(np.float32)

    class ListLaw(Nadler):
        def compute(self, x):
            lam, psi = super().compute(x)
            return list(lam), psi

    class ScalarPsiLaw(Nadler):
        def compute(self, x):
            lam, psi = super().compute(x)
            return lam, np.float64(1.0)

    class MutatingLaw(Nadler):
        inputs = ("r_g", "A")

        def compute(self, x):
            lam, psi = super().compute(x)
            if x.A.flags.writeable:
                x.A[...] = np.nan  # the march's own tensors, if it handed them out
            return lam, psi

    class MaskedLaw(Nadler):
        def compute(self, x):
            lam, psi = super().compute(x)
            return np.ma.masked_all(lam.shape), psi

    class MemoryLaw(Nadler):
        def compute(self, x):
            raise MemoryError

    class RecursionLaw(Nadler):
        def compute(self, x):
            return self.compute(x)

    class ChattyLaw(Nadler):
        def compute(self, x):
            print("x" * 100_000)
            return super().compute(x)

    class GeneratorLaw(Nadler):
        def compute(self, x):
            lam, psi = super().compute(x)
            return (v for v in (lam, psi))
''')


def _chmod(relative: str, mode: int) -> Callable[[Path], None]:
    return lambda work: os.chmod(work / relative, mode)


def _read_only_run_dir(work: Path) -> None:
    """Make the run directory read-only while the run is in its fit."""
    for path in [work / "run", *(work / "run").rglob("*")]:
        if path.is_dir():
            os.chmod(path, 0o555)


def _all_completed(count: int, pattern: str) -> Check:
    def check(result: Result, work: Path) -> str | None:
        found = [p.parent for p in work.glob(pattern)]
        done = [p for p in found if _result_ok(p)]
        statuses = [s for s in (result.status,) if s is not None]
        if statuses and statuses[0] == 0 and len(done) < count:
            return f"lost file: {len(done)} completed result(s), {count} expected"
        return None
    return check


def _unchanged(relative: str, content: bytes) -> Check:
    def check(result: Result, work: Path) -> str | None:
        path = work / relative
        if not path.exists() or path.read_bytes() != content:
            return f"lost file: {relative} was changed or removed"
        return None
    return check


def _rows_hold(*needles: str) -> Check:
    """compare's output names every needle (a run the table must not drop silently)."""
    def check(result: Result, work: Path) -> str | None:
        if result.status != 0:
            return None
        missing = [n for n in needles if n not in result.stdout]
        return f"lost file: the table does not list {missing}" if missing else None
    return check


def _register_fresh_scene_cases() -> None:
    a = base_arrays()
    h5("u longdouble", transform("u", lambda d: d.astype(np.longdouble)), "either")
    h5("x int8 coordinates", transform("x", lambda d: (np.arange(d.size) * 3).astype("i1")),
       "either")
    h5("y float32 with one node off by its ulp", transform("y", lambda d: np.nextafter(
        d.astype(np.float32), np.float32(1e9), where=np.arange(d.size) == 5,
        out=d.astype(np.float32).copy())), "either")
    h5("measurement shape (ny, nx, 3)", transform("measurement", lambda d: np.zeros(
        (*d.shape[:2], 3))))
    h5("measurement int64 zeros", transform("measurement", lambda d: np.zeros(d.shape, "i8")),
       "either")
    h5("r_g a string '0.6'", attr("r_g", "0.6"))
    h5("r_g negative -0.6", attr("r_g", -0.6), "either")
    h5("r_g exactly 1", attr("r_g", 1.0))
    h5("r_g NaN", attr("r_g", np.nan))
    h5("measurement_convention 'sideways'", attr("measurement_convention", "sideways"))
    h5("A_inlet shape (nx, 2, 2)", transform("A_inlet", lambda d: d[:, :2, :2].copy()))
    h5("A_inlet NaN at one node", _set("A_inlet", (2, 0, 0), np.nan))
    h5("name bytes not UTF-8", attr("name", np.bytes_(b"\xff\xfe")), "either")
    h5("name an array of strings", attr("name", np.array([b"a", b"b"])), "either")
    h5("v a hard link to u", lambda f: (f.__delitem__("v"), f.__setitem__("v", f["u"])),
       "either")
    h5("u an internal soft link to v", lambda f: (f.__delitem__("u"), f.__setitem__(
        "u", __import__("h5py").SoftLink("/v"))), "either")
    h5("10000 extra root attributes", lambda f: [f.attrs.__setitem__(f"junk{k}", k)
                                                  for k in range(10000)], "either", solve=False)
    h5("window floats", replace("window", np.array([1.5, 10.0, 1.0, 8.0])))
    h5("x shape (1, nx)", transform("x", lambda d: d[None, :]), "either")
    h5("format 'orientflow-scene-v2'", attr("format", "orientflow-scene-v2"))
    h5("geometry as bytes b'planar'", attr("geometry", np.bytes_(b"planar")), "either")
    h5("validation with a wrong leading shape", replace("validation/A", np.zeros((3, 3))))

    def userblock(work: Path) -> Path:
        import h5py

        from orientflow.scenes import save_scene

        plain = save_scene(base_scene(), work / "plain.h5")
        with h5py.File(plain, "r") as source, h5py.File(work / "s.h5", "w",
                                                        userblock_size=512) as f:
            for key in source:
                source.copy(key, f)
            for key, value in source.attrs.items():
                f.attrs[key] = value
        (work / "plain.h5").unlink()
        return work / "s.h5"

    scene_check("h5 a 512-byte user block before the HDF5 data", userblock, "either")
    npz("u an object array (pickle)", u=np.array([object()] * (NY * NX)).reshape(NY, NX))
    npz("u longdouble", "either", u=a["u"].astype(np.longdouble))
    npz("Fortran-ordered arrays", "either", u=np.asfortranarray(a["u"]),
        v=np.asfortranarray(a["v"]))
    npz("r_g a string '0.6'", "either", r_g="0.6")
    npz("name bytes not UTF-8", "either", name=np.bytes_(b"\xff\xfe"))
    npz("no A_inlet (lifted)", "either", drop=("A_inlet",))
    npz("Q all zero (isotropic measurement)", "either", Q11=np.zeros((NY, NX)),
        Q12=np.zeros((NY, NX)))

    def trailing_garbage(work: Path) -> Path:
        path = write_npz(work / "s.npz")
        with open(path, "ab") as handle:
            handle.write(os.urandom(3000))
        return path

    def member_path(work: Path) -> Path:
        import zipfile

        path = write_npz(work / "s.npz")
        with zipfile.ZipFile(path, "a") as z:
            z.writestr("../../escape.npy", b"not an array")
        return path

    scene_check("npz 3 kB of garbage after the archive", trailing_garbage, "either")
    scene_check("npz a member named ../../escape.npy", member_path, "either")

    def mat_v4(work: Path) -> Path:
        import scipy.io

        arrays = {k: v for k, v in base_arrays().items() if k != "A_inlet"}
        arrays.update({"r_g": 0.6})
        scipy.io.savemat(work / "s.mat", arrays, format="4")
        return work / "s.mat"

    def mat_compressed(work: Path) -> Path:
        import scipy.io

        arrays = dict(base_arrays(), r_g=0.6, convention="long_axis", name="z")
        scipy.io.savemat(work / "s.mat", arrays, do_compression=True)
        return work / "s.mat"

    scene_check("mat version 4 file", mat_v4, "either")
    scene_check("mat compressed", mat_compressed, "accept")
    mat("x a column vector", "either", x=a["x"][:, None])
    mat("name a cell array", "either", name=np.array(["a", "b"], dtype=object))
    mat("u logical", u=np.ones((NY, NX), bool))
    mat("u complex", u=a["u"] + 1j)

    def unreadable(suffix: str) -> Callable[[Path], list[str]]:
        def setup(work: Path) -> list[str]:
            writer = {".h5": lambda p: write_h5(p), ".npz": lambda p: write_npz(p),
                      ".mat": lambda p: write_mat(p)}[suffix]
            path = writer(work / f"s{suffix}")
            os.chmod(path, 0)
            return [cli("orientflow-scenes"), "check", str(path)]
        return setup

    for suffix in (".h5", ".npz", ".mat"):
        CASES.append(Case(f"scene {suffix[1:]}", f"{suffix[1:]} unreadable file (mode 000)",
                          unreadable(suffix), unprivileged=True))

    def unsearchable(work: Path) -> list[str]:
        path = write_h5(work / "d" / "s.h5") if (work / "d").mkdir() is None else work
        os.chmod(work / "d", 0o600)
        return [cli("orientflow-scenes"), "check", str(path)]

    CASES.append(Case("scene h5", "h5 in a directory that cannot be searched (mode 600)",
                      unsearchable, unprivileged=True))
    CASES.append(Case("scenes", "scenes check a directory", lambda w: [
        cli("orientflow-scenes"), "check", str(w)]))
    CASES.append(Case("scenes", "scenes check /dev/zero", lambda w: [
        cli("orientflow-scenes"), "check", "/dev/zero"]))


def _register_fresh_convert_cases() -> None:
    def conv(label: str, source: Callable[[Path], Path], destination: str,
             expect: str = "refuse", *extra: str, **options: Any) -> None:
        def setup(work: Path) -> list[str]:
            return [cli("orientflow-scenes"), "convert", str(source(work)),
                    destination.format(work=work), *extra]
        CASES.append(Case("convert", f"convert {label}", setup, expect, **options))

    def victim_link(work: Path) -> Path:
        (work / "victim.h5").write_bytes(b"keep me")
        (work / "out.h5").symlink_to("victim.h5")
        return write_npz(work / "in.npz")

    npz_in = lambda w: write_npz(w / "in.npz")  # noqa: E731
    conv("mat with --r-g -0.5", lambda w: write_mat(w / "in.mat"), "{work}/out.h5", "either",
         "--r-g", "-0.5", check=lambda r, w: None if r.status != 0 or _loads(w / "out.h5")
         else "accepted but wrong: out.h5 unreadable")
    conv("onto a symlink to another file", victim_link, "{work}/out.h5", "either",
         check=_unchanged("victim.h5", b"keep me"))
    conv("destination with a trailing slash", npz_in, "{work}/out.h5/")
    conv("source a directory", lambda w: (w / "d.npz").mkdir() or w / "d.npz", "{work}/o.h5")
    conv("source an empty .npz file", lambda w: (w / "e.npz").write_bytes(b"") or w / "e.npz",
         "{work}/o.h5")
    conv("--window negative start", npz_in, "{work}/o.h5", "refuse", "--window", "-3", "5",
         "0", "4")
    conv("--name with escape codes", npz_in, "{work}/o.h5", "either", "--name",
         "\x1b[31mred\x1b[0m", check=lambda r, w: None if r.status != 0 or "\x1b" not in
         str(__import__("orientflow").load_scene(w / "o.h5").name)
         else "accepted but wrong: escape codes kept in the scene name")
    conv("source unreadable (mode 000)", lambda w: (lambda p: (os.chmod(p, 0), p)[1])(
        write_npz(w / "in.npz")), "{work}/o.h5", unprivileged=True)
    conv("into a read-only directory", lambda w: (lambda p: (
        (w / "ro").mkdir(), os.chmod(w / "ro", 0o555), p)[2])(write_npz(w / "in.npz")),
        "{work}/ro/o.h5", unprivileged=True)
    conv("onto a read-only existing file", lambda w: (lambda p: (
        (w / "o.h5").write_bytes(b"old"), os.chmod(w / "o.h5", 0o444), p)[2])(
        write_npz(w / "in.npz")), "{work}/o.h5", "either", unprivileged=True,
        check=lambda r, w: None if r.status == 0 or (w / "o.h5").read_bytes() == b"old"
        else "lost file: the refused convert changed o.h5")


def _register_fresh_app_cases() -> None:
    for override in ("solve.substeps=1025", "solve.substeps=0.5", "solve.v_min=[1,2]",
                     "scheme=nonexistent", "law._target_=math.sqrt", "law._target_=''",
                     "optimizer._target_=orientflow.optimizers.base.Optimizer",
                     "gradient._target_=os.getcwd", "output.plots=[nope]", "+foo=bar",
                     "experiment=nonexistent", "scene=synthetic_hopper scene.generator.nx=3",
                     "optimizer=nelder_mead law=linear_zeta fit.bounds={lam_a:[1,0]}",
                     "scene=synthetic_hopper scene.generator.spacing=nan",
                     "scene=synthetic_hopper scene.generator.B=-1"):
        parts = override.split(" ")
        scene = () if any(p.startswith("scene=") for p in parts) else QUICK[:3]
        output = () if any(p.startswith("output") for p in parts) else ("output=minimal",)
        app(override, *scene, *parts, *output, expect="either" if "nx=3" in override
            else "refuse")
    app("fit.free=[lam_a,lam_a]", *SMALL, "optimizer=nelder_mead", "law=linear_zeta",
        "fit.free=[lam_a,lam_a]", "optimizer.budget=4", "fit.uncertainty=false",
        pre=small_file)
    app("law=nadler law._target_ of linear_zeta", *QUICK, "law=nadler",
        "law._target_=orientflow.laws.linear_zeta.LinearZeta", expect="either")
    app("optimizer.budget=1", *SMALL, "optimizer=nelder_mead", "law=linear_zeta",
        "optimizer.budget=1", "fit.uncertainty=false", pre=small_file, expect="either")
    app("hydra.job.chdir=true", *QUICK, "hydra.job.chdir=true", expect="accept")
    app("score.representation=Q inlet.fraction=0", *SMALL[:3], "score.representation=Q",
        "inlet.fraction=0", pre=small_file, expect="accept")
    app("hydra.run.dir=/dev/null", *QUICK, "hydra.run.dir=/dev/null", run_dir=None)
    app("hydra.run.dir=/tmp", *QUICK, "hydra.run.dir=/tmp", run_dir=None)
    app("hydra.verbose=true", *QUICK, "hydra.verbose=true", expect="accept")
    app("three runs at once, default run directories", *QUICK, run_dir=None, concurrent=3,
        expect="either", check=_all_completed(3, "outputs/**/result.h5"))

    def plugin3(label: str, target: str, expect: str = "either", **options: Any) -> None:
        plugin_law("advlaws3", PLUGIN3, label, target, expect, **options)

    plugin3("returns float32", "Float32Law")
    plugin3("returns lam as a list", "ListLaw")
    plugin3("returns a scalar psi", "ScalarPsiLaw")
    plugin3("writes NaN into its inputs", "MutatingLaw")
    plugin3("returns a fully masked lam", "MaskedLaw", "refuse")
    plugin3("raises MemoryError", "MemoryLaw", "refuse")
    plugin3("recurses for ever", "RecursionLaw", "refuse")
    plugin3("prints 100 kB per call", "ChattyLaw")
    plugin3("returns a generator", "GeneratorLaw", "refuse")

    # run directories and the process's limits
    app("run dir a symlink to a non-empty directory", *QUICK, run_dir="link",
        pre=lambda w: ((w / "full").mkdir(), (w / "full" / "keep.txt").write_text("keep"),
                       (w / "link").symlink_to("full")),
        check=_unchanged("full/keep.txt", b"keep"))
    app("run dir a dangling symlink", *QUICK, run_dir="dangling", expect="either",
        pre=lambda w: (w / "dangling").symlink_to("nowhere/at/all"))
    app("run dir name with a newline", *QUICK, run_dir="a\nb", expect="either")
    app("run dir path of 5000 characters", *QUICK, run_dir="/".join(["d" * 200] * 25))
    app("run dir holding result.h5 as a directory", *QUICK,
        pre=lambda w: (w / "run" / "result.h5").mkdir(parents=True))
    app("ulimit -n 24 (few file descriptors)", *QUICK, expect="either",
        env={"ADV_ULIMIT_N": "24"})
    # permissions (root without its override capabilities)
    app("run dir's parent read-only", *QUICK, run_dir="ro/run", unprivileged=True,
        pre=lambda w: ((w / "ro").mkdir(), os.chmod(w / "ro", 0o555)))
    app("run dir exists, empty, read-only", *QUICK, unprivileged=True,
        pre=lambda w: ((w / "run").mkdir(), os.chmod(w / "run", 0o555)))
    app("scene file unreadable (mode 000)", *SMALL, unprivileged=True,
        pre=lambda w: os.chmod(small_file(w), 0))
    app("working directory read-only, default run dir", *QUICK, run_dir=None,
        unprivileged=True, pre=lambda w: os.chmod(w, 0o555))
    app("HOME and MPLCONFIGDIR read-only", *QUICK[:3], "output=standard", expect="accept",
        unprivileged=True, env={"HOME": "/proc", "MPLCONFIGDIR": "/proc/mpl"})
    app("NUMBA_CACHE_DIR read-only", *QUICK, expect="accept", unprivileged=True,
        env={"NUMBA_CACHE_DIR": "/proc/numba"})
    app("run dir made read-only during a fit", *SMALL, "optimizer=nelder_mead",
        "law=linear_zeta", "optimizer.budget=30", "fit.uncertainty=false",
        "fit.progress_interval_s=0.5", pre=small_file, unprivileged=True,
        kill=(_read_only_run_dir, _fitting), delay=0.5, expect="either",
        check=compare_status("run", ("failed", "interrupted", "incomplete", "checkpoint",
                                     "none")))
    app("sweep dir's parent read-only", "-m", *QUICK, "solve.substeps=1,2",
        "hydra.sweep.dir=ro/sweep", run_dir=None, unprivileged=True,
        pre=lambda w: ((w / "ro").mkdir(), os.chmod(w / "ro", 0o555)))


def _register_fresh_signal_cases() -> None:
    app("SIGINT while the inlet fraction is estimated", "scene=file", "scene.names=[small.h5]",
        "output=minimal", pre=small_file, kill=(signal.SIGINT, _exists("run/orientflow.log")),
        delay=0.5, expect="either", expected_status=(130,), check=compare_status(
            "run", ("interrupted", "failed", "incomplete", "completed", "none")))
    app("SIGTERM while figures are drawn (output=full)", *QUICK[:3], "output=full",
        kill=(signal.SIGTERM, _exists("run/orientflow.log")), delay=1.5, expect="either",
        expected_status=(143,), check=compare_status(
            "run", ("interrupted", "failed", "incomplete", "completed", "none")))
    app("SIGQUIT in a fit with 2 workers", *FIT, "fit.num_workers=2", pre=small_file,
        kill=(signal.SIGQUIT, _fitting), delay=1.0, expect="either",
        expected_status=(131,), check=lambda r, w: None)
    app("SIGUSR1 at start-up", *QUICK, kill=(signal.SIGUSR1, 0.5), expect="either",
        expected_status=(138,), check=lambda r, w: None)
    app("SIGTERM in Dask bootstrap checks", *SMALL, "optimizer=nelder_mead",
        "law=linear_zeta", "optimizer.budget=6", "fit.uncertainty=false",
        "checks.bootstrap=50", "checks.executor=dask", "checks.num_workers=1",
        "checks.bootstrap_standard_errors=false", pre=small_file,
        kill=(signal.SIGTERM, _exists("run/orientflow.log")), delay=2.0, expect="either",
        expected_status=(143,), check=lambda r, w: None)
    app("SIGKILL in a fit's local uncertainty", *SMALL, "optimizer=nelder_mead",
        "law=linear_zeta", "optimizer.budget=8", "fit.num_workers=2", pre=small_file,
        kill=(signal.SIGKILL, _fitting), delay=2.0, expect="either",
        check=compare_status("run", ("incomplete", "failed", "completed", "checkpoint")))
    app("SIGINT in a basic-launcher sweep", "-m", *FIT, "fit.num_workers=1",
        "law.lam_a=0.1,0.2", "hydra.sweep.dir=sweep", run_dir=None, pre=small_file,
        kill=(signal.SIGINT, _sweep_started), delay=1.0, expect="either",
        expected_status=(130,), check=lambda r, w: None)
    app("SIGTERM in a joblib sweep as its first job starts", "-m", *FIT, "fit.num_workers=1",
        "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", "law.lam_a=0.1,0.2",
        "hydra.sweep.dir=sweep", run_dir=None, pre=small_file,
        kill=(signal.SIGTERM, _sweep_started), expect="either",
        expected_status=(143,), check=lambda r, w: None)
    app("SIGTERM in a joblib sweep before its jobs start", "-m", *FIT, "fit.num_workers=1",
        "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", "law.lam_a=0.1,0.2",
        "hydra.sweep.dir=sweep", run_dir=None, pre=small_file,
        kill=(signal.SIGTERM, _exists("sweep")), expect="either",
        expected_status=(143,), check=lambda r, w: None)
    app("two joblib sweeps into one sweep dir at once", "-m", *QUICK,
        "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", "solve.substeps=1,2",
        "hydra.sweep.dir=sweep", run_dir=None, concurrent=2, expect="either",
        check=_all_completed(2, "sweep/*/result.h5"))
    CASES.append(Case("compare", "compare --html SIGINT", lambda w: (
        [_make_runs(w), [shutil.copytree(w / "runs", w / "runs" / f"c{k}") for k in range(6)],
         [cli("orientflow-compare"), str(w / "runs"), "--html", str(w / "r.html")]][-1]),
        "either", kill=(signal.SIGINT, 1.5), expected_status=(130,)))
    CASES.append(Case("measure", "measure SIGINT", lambda w: [
        cli("orientflow-measure"), str(_noise_stack(w)), "--pixel-size", "0.1", "--fps", "100",
        "--grain", "rice", "-o", str(w / "o.h5")], "either", kill=(signal.SIGINT, 2.0),
        expected_status=(130,)))


def _noise_stack(work: Path, frames: Any = None) -> Path:
    frames = np.random.default_rng(3).random((6, 160, 160)).astype(np.float32) \
        if frames is None else frames
    np.save(work / "s.npy", frames)
    return work / "s.npy"


def _register_fresh_compare_cases() -> None:
    def broken(label: str, damage: Callable[[Path], None], expect: str = "either",
               check: Check | None = None, **options: Any) -> None:
        def setup(work: Path) -> list[str]:
            _make_runs(work)
            damage(work / "runs")
            return [cli("orientflow-compare"), str(work / "runs"), "--format", "csv"]
        CASES.append(Case("compare", f"compare {label}", setup, expect,
                          check=check or _rows_hold("r2"), **options))

    def scenes_dataset(runs: Path) -> None:
        _edit_result(runs / "r1", lambda f: (f.__delitem__("scenes"),
                                             f.create_dataset("scenes", data=[1, 2])))

    def many_scenes(runs: Path) -> None:
        _edit_result(runs / "r1", lambda f: [f["scenes"].create_group(f"s{k:05d}")
                                             for k in range(3000)])

    broken("/scenes a dataset", scenes_dataset)
    broken("3000 empty scene groups", many_scenes)
    says_unreadable = both(_rows_hold("r2"), lambda res, w: None if res.status != 0 or
                           "unreadable" in res.stdout else
                           "lost file: no row says the run r1 is unreadable")
    broken("result.h5 unreadable (mode 000)", lambda r: os.chmod(r / "r1" / "result.h5", 0),
           unprivileged=True, check=says_unreadable)
    broken("a run directory unreadable (mode 000)", lambda r: os.chmod(r / "r1", 0),
           unprivileged=True, check=says_unreadable)
    broken(".hydra unreadable", lambda r: ((r / "r1" / ".hydra").mkdir(exist_ok=True),
                                          os.chmod(r / "r1" / ".hydra", 0)),
           unprivileged=True)
    broken("failure.json unreadable, no result", lambda r: (
        (r / "r1" / "result.h5").unlink(), (r / "r1" / "failure.json").write_text("{}"),
        os.chmod(r / "r1" / "failure.json", 0)), unprivileged=True)
    broken("2000 empty directories", lambda r: [(r / "empty" / f"d{k}").mkdir(parents=True)
                                                for k in range(2000)])
    broken("a run directory named with escape codes", lambda r: (r / "r1").rename(
        r / "\x1b[2Jr1"), check=both(_rows_hold("r2"), output_lacks("\x1b[2J")))
    broken("result.h5 a hard link to the other run's", lambda r: (
        (r / "r1" / "result.h5").unlink(), os.link(r / "r2" / "result.h5",
                                                   r / "r1" / "result.h5")))

    def compare_args(label: str, *extra: str, expect: str = "refuse",
                     check: Check | None = None, **options: Any) -> None:
        def setup(work: Path) -> list[str]:
            _make_runs(work)
            return [cli("orientflow-compare"), str(work / "runs"), *extra]
        CASES.append(Case("compare", f"compare {label}", setup, expect, check=check,
                          **options))

    compare_args("--filter with glob specials", "--filter", "law=[!", expect="either")
    compare_args("--sort a text column", "--sort", "scene", expect="either")
    compare_args("--format json", "--format", "json")

    def read_only(work: Path, name: str, directory: bool) -> str:
        target = work / name
        if directory:
            target.mkdir()
        else:
            target.write_text("old")
        os.chmod(target, 0o555 if directory else 0o444)
        return str(target / "t.csv" if directory else target)

    CASES.append(Case("compare", "compare one run given twice", lambda w: (
        _make_runs(w), [cli("orientflow-compare"), str(w / "runs" / "r1"),
                        str(w / "runs" / "r1")])[1], "either"))
    CASES.append(Case("compare", "compare --csv into a read-only directory", lambda w: (
        _make_runs(w), [cli("orientflow-compare"), str(w / "runs"), "--csv",
                        read_only(w, "ro", True)])[1], unprivileged=True))
    CASES.append(Case("compare", "compare --html onto a read-only file", lambda w: (
        _make_runs(w), [cli("orientflow-compare"), str(w / "runs"), "--html",
                        read_only(w, "t.html", False)])[1], "either", unprivileged=True,
        check=lambda r, w: None if r.status == 0 or (w / "t.html").read_text() == "old"
        else "lost file: the refused compare changed t.html"))


def _register_fresh_measure_cases() -> None:
    def meas(label: str, stack: Callable[[Path], Path], *extra: str, expect: str = "refuse",
             grain: str = "rice") -> None:
        def setup(work: Path) -> list[str]:
            return [cli("orientflow-measure"), str(stack(work)), "--pixel-size", "0.1",
                    "--fps", "100", "--grain", grain, "-o", str(work / "o.h5"), *extra]

        def check(result: Result, work: Path) -> str | None:
            if result.status == 0 and not _loads(work / "o.h5"):
                return "accepted but wrong: exit 0 but o.h5 is not a readable scene"
            return None
        CASES.append(Case("measure", f"measure {label}", setup, expect, check=check))

    frames = np.random.default_rng(4).random((4, 96, 96))
    meas("frames with inf", lambda w: _noise_stack(w, np.where(frames > 0.99, np.inf, frames)))
    meas("uint16 saturated frames", lambda w: _noise_stack(
        w, np.full((4, 96, 96), 65535, np.uint16)))
    meas("two frames", lambda w: _noise_stack(w, frames[:2]), expect="either")
    meas("RGB frames (4, 96, 96, 3)", lambda w: _noise_stack(w, np.repeat(
        frames[..., None], 3, axis=-1)))
    meas("a .npy symlink to /dev/zero", lambda w: (w / "s.npy").symlink_to("/dev/zero")
         or w / "s.npy")
    meas("negative intensities", lambda w: _noise_stack(w, frames - 2.0))
    meas("--neighbours 0", lambda w: _noise_stack(w), "--neighbours", "0")
    meas("--depth -1", lambda w: _noise_stack(w), "--depth", "-1")
    meas("--name with escape codes", lambda w: _noise_stack(w), "--name", "\x1b]0;x\x07",
         expect="either")


def _register_pass(session: int, *registers: Callable[[], None]) -> None:
    """Register the cases of ``registers`` as pass ``session``'s (later ones are the
    second's again)."""
    global _SESSION
    _SESSION = session
    try:
        for register in registers:
            register()
    finally:
        _SESSION = 2


def _register_fresh_cases() -> None:
    _register_pass(3, _register_fresh_scene_cases, _register_fresh_convert_cases,
                   _register_fresh_app_cases, _register_fresh_signal_cases,
                   _register_fresh_compare_cases, _register_fresh_measure_cases)


# == the fourth session's fresh pass (issue 24): new cases of the same kinds ===============
PLUGIN4 = textwrap.dedent('''
    import signal, time
    import numpy as np
    from orientflow.laws import Nadler

    class SwallowingLaw(Nadler):
        def compute(self, x):
            while True:  # swallows whatever interrupts it, the time limit's alarm too
                try:
                    time.sleep(3600)
                except BaseException:
                    pass

    class AlarmIgnoringLaw(Nadler):
        def compute(self, x):
            signal.signal(signal.SIGALRM, signal.SIG_IGN)
            time.sleep(3600)
            return super().compute(x)

    class ReadOnlyLaw(Nadler):
        def compute(self, x):
            lam, psi = super().compute(x)
            lam, psi = np.array(lam), np.array(psi)
            lam.flags.writeable = psi.flags.writeable = False
            return lam, psi

    class TupleOfThreeLaw(Nadler):
        def compute(self, x):
            lam, psi = super().compute(x)
            return lam, psi, psi

    class SubnormalLaw(Nadler):
        def compute(self, x):
            lam, psi = super().compute(x)
            return lam * 0 + 1e-310, psi * 0 + 1e-310
''')

_FIFO_OPEN_S = 30.0  # a reader blocked on a FIFO never returns: this is a hang


def _fifo(name: str) -> Callable[[Path], Path]:
    def make(work: Path) -> Path:
        os.mkfifo(work / name)
        return work / name
    return make


def _good_stack(work: Path, name: str = "s.npy") -> Path:
    """Frames a user could measure: an anisotropic texture moving down 2 px per frame."""
    from scipy.ndimage import gaussian_filter

    big = gaussian_filter(np.random.default_rng(5).random((400, 160)), (1.0, 3.0))
    frames = np.stack([big[200 - 2 * k:328 - 2 * k, 16:144] for k in range(10)])
    frames = 0.5 + 2.0 * (frames - frames.mean())
    np.save(work / name, frames.astype(np.float32))
    return work / name


MEASURE_FAST = ("--patch", "32", "--step", "16", "--windows", "32,16")


def _fill(mount: Path) -> None:
    """Fill a tmpfs while a command writes into it (the disk becomes full mid-run)."""
    try:
        with open(mount / "filler", "wb") as handle:
            while True:
                handle.write(b"\0" * 4096)
                handle.flush()
    except OSError:
        pass


def _no_partial(name: str) -> Check:
    """A refused command left no damaged file under ``name``."""
    def check(result: Result, work: Path) -> str | None:
        path = work / name
        if result.status != 0 and path.exists() and path.is_file() and path.stat().st_size \
                and not _loads(path):
            return f"lost file: a partial {name} was left"
        if result.status == 0 and not _loads(path):
            return f"accepted but wrong: exit 0 but {name} is not a readable scene"
        return None
    return check


def _register_session4_writing_cases() -> None:
    not_done = ("failed", "interrupted", "incomplete", "none")
    for size, output in (("16k", "minimal"), ("96k", "standard"), ("400k", "full")):
        app(f"run dir on a {size} tmpfs (output={output})", *QUICK[:3], f"output={output}",
            run_dir="mnt/run", tmpfs=f"size={size}", expect="either",
            check=compare_status("mnt/run", ("completed", *not_done)))
    app("fit's run dir on a 48k tmpfs", *SMALL, "optimizer=nelder_mead", "law=linear_zeta",
        "optimizer.budget=4", "fit.uncertainty=false", pre=small_file, run_dir="mnt/run",
        tmpfs="size=48k", expect="either",
        check=compare_status("mnt/run", ("completed", *not_done)))
    app("sweep dir on a 32k tmpfs", "-m", *QUICK, "solve.substeps=1,2",
        "hydra.sweep.dir=mnt/sweep", run_dir=None, tmpfs="size=32k", expect="either",
        check=compare_status("mnt/sweep", ("completed", *not_done)))
    app("joblib sweep dir on a 32k tmpfs", "-m", *QUICK, "hydra/launcher=joblib",
        "hydra.launcher.n_jobs=2", "solve.substeps=1,2", "hydra.sweep.dir=mnt/sweep",
        run_dir=None, tmpfs="size=32k", expect="either",
        check=compare_status("mnt/sweep", ("completed", *not_done)))
    app("run dir on a tmpfs of 3 inodes", *QUICK, run_dir="mnt/run",
        tmpfs="size=1m,nr_inodes=3", expect="either",
        check=compare_status("mnt/run", ("completed", *not_done)))
    app("run dir on a read-only file system", *QUICK, run_dir="mnt/run", tmpfs="ro,size=64k")
    app("run dir exists on a read-only file system", *QUICK, run_dir="mnt/run",
        tmpfs="ro,size=64k", pre=lambda w: (w / "mnt" / "run").mkdir())
    # A fault is no signal: the fit must end by itself (FIT's budget would run for ever).  It
    # runs for its time limit (no tolerance stops it), so that the disk fills during the fit
    # at any load: a fit of 30 evaluations ended in 0.7 s, before the fill, at load 2.
    short_fit = (*SMALL, "optimizer=nelder_mead", "law=linear_zeta", "optimizer.budget=100000",
                 "optimizer.time_limit_s=8", "optimizer.tol=1e-300", "optimizer.xtol=1e-300",
                 "fit.uncertainty=false", "fit.progress_interval_s=0.5")
    app("file system filled during a fit", *short_fit, pre=small_file, run_dir="mnt/run",
        tmpfs="size=1m", kill=(lambda w: _fill(w / "mnt"), _exists("mnt/run/orientflow.log")),
        delay=2.0, expect="either", timeout_s=90.0,
        check=compare_status("mnt/run", not_done))
    app("TMPDIR on a full 4k tmpfs", *QUICK[:3], "output=standard", tmpfs="size=4k",
        env={"TMPDIR": "mnt"}, pre=lambda w: _fill(w / "mnt"), expect="either")
    app("ulimit -f 200 with output=full", *QUICK[:3], "output=full", ulimit_f=200,
        expect="either", check=compare_status("run", ("completed", *not_done)))

    def conv(label: str, destination: str, expect: str = "refuse", check: Check | None = None,
             **options: Any) -> None:
        def setup(work: Path) -> list[str]:
            return [cli("orientflow-scenes"), "convert", str(write_npz(work / "in.npz")),
                    destination.format(work=work)]
        CASES.append(Case("convert", f"convert {label}", setup, expect,
                          check=check or _no_partial(destination.replace("{work}/", "")),
                          **options))

    conv("onto an 8k tmpfs", "{work}/mnt/o.h5", tmpfs="size=8k")
    conv("onto a read-only file system", "{work}/mnt/o.h5", tmpfs="ro,size=64k")

    def compare_out(label: str, *extra: str, expect: str = "refuse", **options: Any) -> None:
        def setup(work: Path) -> list[str]:
            _make_runs(work)
            return [cli("orientflow-compare"), str(work / "runs"), *extra]
        CASES.append(Case("compare", f"compare {label}", setup, expect, **options))

    compare_out("--html onto an 8k tmpfs", "--html", "mnt/r.html", tmpfs="size=8k")
    compare_out("--csv onto a read-only file system", "--csv", "mnt/t.csv",
                tmpfs="ro,size=64k")
    compare_out("--figure into a read-only directory", "--figure", "ro/f.png",
                unprivileged=True, pre=None) if False else None
    CASES.append(Case("compare", "compare --figure into a read-only directory", lambda w: (
        _make_runs(w), (w / "ro").mkdir(), os.chmod(w / "ro", 0o555),
        [cli("orientflow-compare"), str(w / "runs"), "--figure", str(w / "ro" / "f.png")])[-1],
        unprivileged=True))
    CASES.append(Case("compare", "compare --plot with its default name in a read-only cwd",
                      lambda w: (_make_runs(w), os.chmod(w, 0o555),
                                 [cli("orientflow-compare"), str(w / "runs"), "--plot",
                                  "e_a:inlet.fraction"])[-1], unprivileged=True))

    def measure_out(label: str, output: str, expect: str = "refuse", **options: Any) -> None:
        def setup(work: Path) -> list[str]:
            pre = options.pop("pre_setup", None)
            if pre:
                pre(work)
            return [cli("orientflow-measure"), str(_good_stack(work)), "--pixel-size", "0.1",
                    "--fps", "100", "--grain", "rice", "-o", output.format(work=work),
                    *MEASURE_FAST]
        CASES.append(Case("measure", f"measure {label}", setup, expect,
                          check=_no_partial(output.replace("{work}/", "")), **options))

    measure_out("-o onto an 8k tmpfs", "{work}/mnt/o.h5", tmpfs="size=8k")
    measure_out("-o onto a read-only file system", "{work}/mnt/o.h5", tmpfs="ro,size=64k")
    measure_out("-o with ulimit -f 1", "{work}/o.h5", ulimit_f=1)
    CASES.append(Case("measure", "measure -o into a read-only directory", lambda w: (
        (w / "ro").mkdir(), os.chmod(w / "ro", 0o555),
        [cli("orientflow-measure"), str(_good_stack(w)), "--pixel-size", "0.1", "--fps", "100",
         "--grain", "rice", "-o", str(w / "ro" / "o.h5"), *MEASURE_FAST])[-1],
        unprivileged=True))
    CASES.append(Case("measure", "measure -o onto a read-only existing file", lambda w: (
        (w / "o.h5").write_bytes(b"old"), os.chmod(w / "o.h5", 0o444),
        [cli("orientflow-measure"), str(_good_stack(w)), "--pixel-size", "0.1", "--fps", "100",
         "--grain", "rice", "-o", str(w / "o.h5"), *MEASURE_FAST])[-1], "either",
        unprivileged=True, check=lambda r, w: None if r.status == 0 or
        (w / "o.h5").read_bytes() == b"old" else "lost file: the refused measure changed o.h5"))

    def law_new(label: str, name: str, directory: str, expect: str = "refuse",
                pre: Callable[[Path], None] | None = None, **options: Any) -> None:
        def setup(work: Path) -> list[str]:
            if pre:
                pre(work)
            return [cli("orientflow-law"), "new", name, directory.format(work=work)]

        def check(result: Result, work: Path) -> str | None:
            root = Path(directory.format(work=work))
            if result.status == 0 and not (root / "pyproject.toml").is_file():
                return "lost file: exit 0 but no pyproject.toml"
            return None
        CASES.append(Case("law", f"law new {label}", setup, expect, check=check, **options))

    law_new("onto a 4k tmpfs", "mylaw", "{work}/mnt/pkg", tmpfs="size=4k")
    law_new("onto a read-only file system", "mylaw", "{work}/mnt/pkg", tmpfs="ro,size=64k")
    law_new("with ulimit -f 0", "mylaw", "{work}/pkg", ulimit_f=0)
    law_new("into a read-only directory", "mylaw", "{work}/ro/pkg", unprivileged=True,
            pre=lambda w: ((w / "ro").mkdir(), os.chmod(w / "ro", 0o555)))
    law_new("DIR an existing file", "mylaw", "{work}/afile",
            pre=lambda w: (w / "afile").write_text("keep"))
    law_new("DIR a dangling symlink", "mylaw", "{work}/dangling", "either",
            pre=lambda w: (w / "dangling").symlink_to("nowhere/at/all"))
    law_new("DIR of 5000 characters", "mylaw", "{work}/" + "/".join(["d" * 200] * 25))
    law_new("NAME starting with a digit", "1law", "{work}/pkg")
    law_new("NAME with escape codes", "\x1b[2Jlaw", "{work}/pkg")
    law_new("NAME os (a standard module's name)", "os", "{work}/pkg", "either")
    law_new("NAME of 300 letters", "a" * 300, "{work}/pkg", "either")
    law_new("two at once into one directory", "mylaw", "{work}/pkg", "either", concurrent=2)

    def bad_meta(label: str, expect: str = "either", **changes: Any) -> None:
        npz(label, expect, **changes)

    bad_meta("name a lone surrogate", name=np.str_("a\ud800b"))
    mat("name with a bell and a backspace", "either", name="a\x07b\x08c")
    h5("name with an embedded NUL (fixed-length bytes)", attr("name", np.bytes_(b"a\0b")),
       "either")
    h5("name empty", attr("name", ""), "either")
    h5("provenance a float array", attr("provenance", np.arange(3.0)), "either")
    h5("grain an integer", attr("grain", 7), "either")
    h5("grain JSON of a 10^30 integer", attr("grain", '{"n": ' + "1" + "0" * 30 + "}"),
       "either")

    def odd_name(work: Path) -> None:
        write_h5(work / os.fsdecode(b"\xff.h5"))
    app("scene file named with a non-UTF-8 byte", "scene=file",
        "scene.names=[" + os.fsdecode(b"\xff.h5") + "]", "output=minimal",
        "inlet.fraction=keep", pre=odd_name, expect="either")
    app("run dir named with a non-UTF-8 byte", *QUICK, run_dir=os.fsdecode(b"r\xffun"),
        expect="either", check=compare_status(os.fsdecode(b"r\xffun"),
                                              ("completed", *not_done)))
    app("hydra.job.name with a non-UTF-8 byte", *QUICK,
        "hydra.job.name=" + os.fsdecode(b"j\xffob"), expect="either")
    CASES.append(Case("convert", "convert --name with a non-UTF-8 byte", lambda w: [
        cli("orientflow-scenes"), "convert", str(write_npz(w / "in.npz")), str(w / "o.h5"),
        "--name", os.fsdecode(b"n\xffame")], "either", check=_no_partial("o.h5")))
    CASES.append(Case("convert", "convert --name of 100 kB", lambda w: [
        cli("orientflow-scenes"), "convert", str(write_npz(w / "in.npz")), str(w / "o.h5"),
        "--name", "n" * 100_000], "either", check=_no_partial("o.h5")))
    CASES.append(Case("measure", "measure --name with a non-UTF-8 byte", lambda w: [
        cli("orientflow-measure"), str(_good_stack(w)), "--pixel-size", "0.1", "--fps", "100",
        "--grain", "rice", "-o", str(w / "o.h5"), "--name", os.fsdecode(b"n\xffame"),
        *MEASURE_FAST], "either", check=_no_partial("o.h5")))
    for value, expect in (("0.000001", "either"), ("-5", "refuse"), ("nan", "refuse"),
                          ("1e400", "refuse")):
        def pre(work: Path) -> None:
            (work / "advlaws4.py").write_text(PLUGIN4)
            small_file(work)
        app(f"ORIENTFLOW_LAW_TIME_LIMIT_S={value} with a plugin law", *SMALL,
            "law._target_=advlaws4.ReadOnlyLaw", pre=pre, expect=expect,
            env={"ORIENTFLOW_LAW_TIME_LIMIT_S": value})
    app("ORIENTFLOW_MAIN_PID=1 in the environment", *QUICK, expect="accept",
        env={"ORIENTFLOW_MAIN_PID": "1"})
    app("ORIENTFLOW_NUMBA=banana", *QUICK, expect="either", env={"ORIENTFLOW_NUMBA": "banana"})


def _external(key: str, target_file: str = "other.h5", target: str = "/u"
              ) -> Callable[[Any], None]:
    """Make ``key`` an external link into a copy of the scene (``target_file``)."""
    def edit(f: Any) -> None:
        import h5py

        other = Path(f.filename).parent / target_file
        if not other.exists():
            save = __import__("orientflow.scenes", fromlist=["save_scene"]).save_scene
            save(base_scene(), other)
            with h5py.File(other, "a") as g:
                g.require_group("validation")
                g["validation"]["A"] = np.zeros((NY, NX, 3, 3))
        if key in f:
            del f[key]
        f[key] = h5py.ExternalLink(target_file, target)
    return edit


def _register_session4_link_cases() -> None:
    import h5py

    def group_link(f: Any) -> None:
        f.require_group("validation")["A"] = h5py.ExternalLink("other.h5", "/validation/A")
    h5("/validation/A an external link (depth 2)", lambda f: (_external("junk")(f),
                                                              group_link(f)))

    def deep(f: Any) -> None:
        _external("junk")(f)
        del f["junk"]
        f.require_group("validation/sub/deep")["A"] = h5py.ExternalLink("other.h5", "/u")
    h5("/validation/sub/deep/A an external link (depth 4)", deep, "either")
    h5("/validation a soft link to / (a cycle)",
       lambda f: f.__setitem__("validation", h5py.SoftLink("/")), "either")
    h5("/validation/loop a hard link to /validation (a cycle)", lambda f: (
        f.require_group("validation"), f["validation"].__setitem__("loop", f["validation"])),
       "either")

    def chain_to_external(f: Any) -> None:
        _external("ext_v", target="/v")(f)
        f["mid"] = h5py.SoftLink("/ext_v")
        del f["u"]
        f["u"] = h5py.SoftLink("/mid")
    h5("u a soft link to a soft link to an external link", chain_to_external)

    def soft_cycle(f: Any) -> None:
        del f["measurement"]
        f["a"] = h5py.SoftLink("/b")
        f["b"] = h5py.SoftLink("/a")
        f["measurement"] = h5py.SoftLink("/a")
    h5("measurement a soft-link cycle", soft_cycle)

    def virtual(same_file: bool) -> Callable[[Any], None]:
        def edit(f: Any) -> None:
            shape = f["u"].shape
            source = "." if same_file else "other.h5"
            if not same_file:
                _external("junk")(f)
                del f["junk"]
            layout = h5py.VirtualLayout(shape=shape, dtype="f8")
            layout[...] = h5py.VirtualSource(source, "v", shape=shape)
            del f["u"]
            f.create_virtual_dataset("u", layout, fillvalue=0.0)
        return edit
    h5("u a virtual dataset over another file", virtual(False))
    h5("u a virtual dataset over the file's own v", virtual(True))

    def external_storage(f: Any) -> None:
        data = f["u"][()]
        raw = Path(f.filename).parent / "u.raw"
        raw.write_bytes(data.astype("<f8").tobytes())
        del f["u"]
        f.create_dataset("u", shape=data.shape, dtype="<f8",
                         external=[(str(raw), 0, data.nbytes)])
    h5("u stored in an external raw file", external_storage)

    def reference(f: Any) -> None:
        refs = np.full(f["u"].shape, f["v"].ref, dtype=h5py.ref_dtype)
        del f["u"]
        f.create_dataset("u", data=refs, dtype=h5py.ref_dtype)
    h5("u a dataset of object references", reference)
    h5("u a committed datatype", lambda f: (f.__delitem__("u"), f.__setitem__(
        "u", np.dtype("f8"))))
    h5("A_inlet an external link to the file itself", lambda f: (
        f.__setitem__("A_copy", f["A_inlet"]), f.__delitem__("A_inlet"),
        f.__setitem__("A_inlet", h5py.ExternalLink(Path(f.filename).name, "/A_copy"))))
    h5("an unused external link at the root", _external("junk"), "either")
    app("scene file a symlink to the scene", "scene=file", "scene.names=[link.h5]",
        "output=minimal", "inlet.fraction=keep", expect="either",
        pre=lambda w: (small_file(w), (w / "link.h5").symlink_to("small.h5")))

    def compare_damaged(label: str, damage: Callable[[Path], None]) -> None:
        _compare_damaged(label, damage, allowed=_NOT_COMPLETED,
                         wrong="r1's linked values shown as a completed run")

    def linked_scenes(runs: Path) -> None:
        _edit_result(runs / "r1", lambda f: (f.__delitem__("scenes"), f.__setitem__(
            "scenes", h5py.ExternalLink("../r2/result.h5", "/scenes"))))

    def linked_scores(runs: Path) -> None:
        def edit(f: Any) -> None:
            with h5py.File(runs / "r2" / "result.h5", "r") as g:
                name = next(iter(g["scenes"]))
            group = f["scenes"][next(iter(f["scenes"]))]
            del group["scores"]
            group["scores"] = h5py.ExternalLink("../r2/result.h5", f"/scenes/{name}/scores")
        _edit_result(runs / "r1", edit)

    def soft_scene(runs: Path) -> None:
        def edit(f: Any) -> None:
            name = next(iter(f["scenes"]))
            f["scenes"]["copy"] = h5py.SoftLink(f"/scenes/{name}")
        _edit_result(runs / "r1", edit)
    compare_damaged("result.h5 /scenes an external link to the other run", linked_scenes)
    compare_damaged("result.h5 scores an external link", linked_scores)
    CASES.append(Case("compare", "compare result.h5 a scene group soft-linked twice",
                      lambda w: (_make_runs(w), soft_scene(w / "runs"),
                                 [cli("orientflow-compare"), str(w / "runs"), "--format",
                                  "csv"])[-1], "either", check=_rows_hold("r2")))


def _register_session4_orphan_cases() -> None:
    checks = (*SMALL, "optimizer=nelder_mead", "law=linear_zeta", "optimizer.budget=6",
              "fit.uncertainty=false")
    started = _exists("run/orientflow.log")

    def ended_by(signum: int, label: str, *overrides: str, when: Any = started,
                 delay: float = 3.0, **options: Any) -> None:
        app(label, *overrides, pre=small_file, kill=(signum, when), delay=delay,
            expect="either", expected_status=(128 + signum,), check=lambda r, w: None,
            run_dir=options.pop("run_dir", "run"), **options)

    ended_by(signal.SIGKILL, "SIGKILL in profile checks (processes, 2 workers)", *checks,
             "checks.profile=[lam_a]", "checks.profile_points=40", "checks.num_workers=2")
    ended_by(signal.SIGTERM, "SIGTERM in Dask profile checks (local cluster, 2 workers)",
             *checks, "checks.profile=[lam_a]", "checks.profile_points=40",
             "checks.executor=dask", "checks.num_workers=2", delay=5.0)
    ended_by(signal.SIGKILL, "SIGKILL in Dask bootstrap checks", *checks,
             "checks.bootstrap=50", "checks.executor=dask", "checks.num_workers=2",
             "checks.bootstrap_standard_errors=false", delay=5.0)
    ended_by(signal.SIGHUP, "SIGHUP in bootstrap checks (processes, 2 workers)", *checks,
             "checks.bootstrap=50", "checks.num_workers=2",
             "checks.bootstrap_standard_errors=false")
    ended_by(signal.SIGKILL, "SIGKILL in a basic-launcher sweep of 2-worker fits", "-m", *FIT,
             "fit.num_workers=2", "law.lam_a=0.1,0.2", "hydra.sweep.dir=sweep",
             when=_sweep_started, run_dir=None)
    ended_by(signal.SIGTERM, "SIGTERM in a joblib sweep of 2-worker fits", "-m", *FIT,
             "fit.num_workers=2", "hydra/launcher=joblib", "hydra.launcher.n_jobs=2",
             "law.lam_a=0.1,0.2", "hydra.sweep.dir=sweep", when=_sweep_started, run_dir=None)
    ended_by(signal.SIGINT, "SIGINT in a joblib sweep", "-m", *FIT, "fit.num_workers=1",
             "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", "law.lam_a=0.1,0.2",
             "hydra.sweep.dir=sweep", when=_sweep_started, run_dir=None)
    ended_by(signal.SIGHUP, "SIGHUP in a joblib sweep", "-m", *FIT, "fit.num_workers=1",
             "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", "law.lam_a=0.1,0.2",
             "hydra.sweep.dir=sweep", when=_sweep_started, run_dir=None)
    ended_by(signal.SIGKILL, "SIGKILL in a 2-worker fit profiling the inlet fraction", *FIT,
             "fit.num_workers=2", "fit.inlet_fraction=profile", "inlet.fraction=fit",
             when=_fitting)
    ended_by(signal.SIGTERM, "SIGTERM in a fit whose checks use 2 processes", *checks,
             "checks.bootstrap=50", "checks.num_workers=2", "fit.num_workers=2",
             "checks.bootstrap_standard_errors=false", delay=1.0)


def _register_session4_convert_cases() -> None:
    def conv(label: str, source: Callable[[Path], Path], destination: str,
             expect: str = "refuse", *extra: str, check: Check | None = None,
             **options: Any) -> None:
        def setup(work: Path) -> list[str]:
            return [cli("orientflow-scenes"), "convert", str(source(work)),
                    destination.format(work=work), *extra]
        out = destination.replace("{work}/", "")
        CASES.append(Case("convert", f"convert {label}", setup, expect,
                          check=check or _no_partial(out), **options))

    npz_in = lambda w: write_npz(w / "in.npz")  # noqa: E731
    h5_in = lambda w: write_h5(w / "in.h5")  # noqa: E731

    def same(name: str) -> Check:
        def check(result: Result, work: Path) -> str | None:
            return None if _loads(work / name) or name.endswith(".npz") and np.load(
                work / name).files else f"lost file: the source {name} was damaged"
        return check

    conv("onto its source through d/..", lambda w: ((w / "d").mkdir(), npz_in(w))[1],
         "{work}/d/../in.npz", check=same("in.npz"))
    conv("an .h5 source onto itself through a symlinked directory", lambda w: (
        (w / "here").symlink_to("."), h5_in(w))[1], "{work}/here/in.h5", "either",
         check=same("in.h5"))
    conv("an .h5 source onto a hard link of it", lambda w: (
        h5_in(w), os.link(w / "in.h5", w / "link.h5"))[0], "{work}/link.h5", "either",
         check=same("in.h5"))
    conv("an .h5 source to another .h5", h5_in, "{work}/o.h5", "either")
    conv("--map u=v --map v=u (swapped)", npz_in, "{work}/o.h5", "either", "--map", "u=v",
         "--map", "v=u")
    conv("--map u=Q11 (one variable twice)", npz_in, "{work}/o.h5", "either", "--map", "u=Q11")
    conv("--window beyond the grid", npz_in, "{work}/o.h5", "refuse", "--window", "0", "100",
         "0", "100")
    conv("--window-matlab 1 1 1 1 (one node)", npz_in, "{work}/o.h5", "either",
         "--window-matlab", "1", "1", "1", "1")
    conv("--lift-fraction nan", npz_in, "{work}/o.h5", "refuse", "--lift-fraction", "nan")
    conv("--out-of-plane -1", npz_in, "{work}/o.h5", "refuse", "--out-of-plane", "-1")
    conv("--out-of-plane nan", npz_in, "{work}/o.h5", "refuse", "--out-of-plane", "nan")
    conv("--layout xy on a (ny, nx) file", npz_in, "{work}/o.h5", "refuse", "--layout", "xy")
    conv("--y-axis up", npz_in, "{work}/o.h5", "either", "--y-axis", "up")
    conv("--convention spectral", npz_in, "{work}/o.h5", "either", "--convention", "spectral")
    conv("--geometry axisymmetric", npz_in, "{work}/o.h5", "either", "--geometry",
         "axisymmetric")
    conv("--missing mask without a missing value", npz_in, "{work}/o.h5", "accept",
         "--missing", "mask")
    conv("destination a FIFO named o.h5", lambda w: (npz_in(w), _fifo("o.h5")(w))[0],
         "{work}/o.h5", "either", check=lambda r, w: None, timeout_s=_FIFO_OPEN_S)
    conv("source a FIFO named in.mat", _fifo("in.mat"), "{work}/o.h5", "refuse",
         timeout_s=_FIFO_OPEN_S)
    conv("--mapping a FIFO", lambda w: (_fifo("m.yaml")(w), npz_in(w))[1], "{work}/o.h5",
         "refuse", "--mapping", "m.yaml", timeout_s=_FIFO_OPEN_S)


def _scale_measurement(factor: float, index: Any = ...) -> Callable[[Any], None]:
    def change(d: np.ndarray) -> np.ndarray:
        d = d.astype(float)
        d[index] = d[index] * factor
        return d
    return transform("measurement", change)


def _tensor_inlet(change: Callable[[np.ndarray], np.ndarray]) -> Callable[[Any], None]:
    return transform("A_inlet", lambda d: change(d.astype(float)))


def _big_compressed(key: str, shape: tuple[int, ...], dtype: str = "f8"
                    ) -> Callable[[Any], None]:
    def edit(f: Any) -> None:
        if key in f:
            del f[key]
        f.create_dataset(key, shape=shape, dtype=dtype, chunks=True, compression="gzip",
                         fillvalue=1)
    return edit


def _register_session4_range_cases() -> None:
    a = base_arrays()
    # /measurement holds the traceless Q; |Q|_F of diag(q, -q) is q sqrt(2)
    h5("measurement |Q| 1.05 at one node", lambda f: f["measurement"].__setitem__(
        (3, 3), 1.05 / np.sqrt(2) * np.diag([1.0, -1.0])), "either")
    h5("measurement Q scaled by 3 everywhere", lambda f: f["measurement"].__setitem__(
        ..., 3 * f["measurement"][()] / np.abs(f["measurement"][()]).max()))
    npz("Q in percent", Q11=100 * a["Q11"], Q12=100 * a["Q12"])
    mat("Q12 1e300 at one node", Q12=np.where(np.arange(NX)[None, :] * np.ones((NY, 1)) == 4,
                                              1e300, a["Q12"]))
    h5("A_inlet trace 2", _tensor_inlet(lambda d: 2 * d))
    h5("A_inlet not symmetric", _tensor_inlet(lambda d: d + np.array(
        [[0, 0.2, 0], [0, 0, 0], [0, 0, 0]])))
    h5("A_inlet a negative eigenvalue", _tensor_inlet(lambda d: d * 0 + np.diag(
        [1.2, 0.1, -0.3])))
    h5("A_inlet all zero", _tensor_inlet(lambda d: d * 0))
    h5("v 1e300 everywhere", transform("v", lambda d: d * 0 + 1e300))
    h5("u 1e154 at one node (its square overflows)", _set("u", (5, 4), 1e154))
    h5("v 1e-300 everywhere (speeds below any noise)", transform("v", lambda d: d * 1e-300),
       "either")
    h5("spacing 1e-200 mm", chain(transform("x", lambda d: d * 1e-200),
                                  transform("y", lambda d: d * 1e-200)))
    h5("x offset 1e300 mm", transform("x", lambda d: d + 1e300))
    h5("grid 2001 x 2001 compressed (over 4 M nodes)", chain(
        _big_compressed("u", (2001, 2001)), _big_compressed("v", (2001, 2001)),
        replace("x", np.arange(2001) * 3.0), replace("y", np.arange(2001) * 3.0)))
    h5("measurement_valid 50000 x 50000 compressed", _big_compressed(
        "measurement_valid", (50000, 50000), "u1"))
    h5("window a dataset of 10 M values", _big_compressed("window", (10_000_000,), "i8"))
    h5("r_g 0.9999999", attr("r_g", 0.9999999), "either")
    h5("y spacing 10 x the x spacing", transform("y", lambda d: d * 10), "either")
    h5("v upward everywhere", transform("v", lambda d: -np.abs(d)), "either")
    h5("validation/A with trace 5", replace("validation/A", np.broadcast_to(
        np.eye(3) * 5 / 3, (NY, NX, 3, 3)).copy()), "either")

    def npz_compressed_big(work: Path) -> Path:
        big = np.zeros((2001, 2001))
        arrays = dict(base_arrays(), r_g=0.6, convention="long_axis", name="big",
                      x=np.arange(2001) * 3.0, y=np.arange(2001) * 3.0, u=big, v=big + 1,
                      Q11=big, Q12=big)
        np.savez_compressed(work / "s.npz", **arrays)
        return work / "s.npz"
    scene_check("npz grid 2001 x 2001 compressed", npz_compressed_big)

    def mat_compressed_big(work: Path) -> Path:
        import scipy.io

        big = np.zeros((2001, 2001))
        scipy.io.savemat(work / "s.mat", dict(
            base_arrays(), r_g=0.6, convention="long_axis", x=np.arange(2001) * 3.0,
            y=np.arange(2001) * 3.0, u=big,
            v=big + 1, Q11=big, Q12=big), do_compression=True)
        return work / "s.mat"
    scene_check("mat grid 2001 x 2001 compressed", mat_compressed_big)
    npz("float32 everywhere", "either", **{k: np.asarray(v, np.float32)
                                           for k, v in a.items()})
    mat("single precision everywhere", "either", **{k: np.asarray(v, np.float32)
                                                    for k, v in a.items()})


def _register_session4_override_cases() -> None:
    fit = (*SMALL, "optimizer=nelder_mead", "law=linear_zeta", "optimizer.budget=2",
           "fit.uncertainty=false")
    for override in ("solve.substeps=true", "law=linear_zeta law.lam_a=true",
                     "inlet.fraction=true", "optimizer=nelder_mead optimizer.budget=true",
                     "fit.num_workers=3.5", "closure=nope", "solve.closure=nope",
                     "solve.compiled=maybe", "output.level=nope", "output.dpi=0",
                     "solve.v_min=${oc.env:PATH}", "solve.v_min=${oc.create:{a:1}}",
                     "hydra.run.dir=${oc.env:ADV_UNSET_VARIABLE}", "++foo=1", "~solve",
                     "law=null", "law=linear_zeta law.lam_a=choice(0.1,0.2)",
                     "gradient=savitzky_golay gradient.window=1000001",
                     "gradient=savitzky_golay gradient.order=50",
                     "scene=synthetic_hopper scene.generator.nx=2001 scene.generator.ny=2001",
                     "experiment=quick experiment=thesis", "--config-name nope"):
        parts = override.split(" ")
        scene = () if any(p.startswith("scene=") for p in parts) else QUICK[:3]
        output = () if any(p.startswith("output") for p in parts) else ("output=minimal",)
        app(override, *scene, *parts, *output)
    for override in ("fit.free=[]", "fit.bounds={nope:[0,1]}", "fit.bounds={lam_a:[0,1,2]}",
                     "fit.constraints=maybe", "fit.objective=nope", "fit.reduce=median",
                     "fit.constraint_weight=-1", "fit.failure_penalty=nan",
                     "fit.inlet_fraction=sometimes", "checks.profile=[nope]",
                     "checks.budget=-1", "checks.bootstrap=1000000000",
                     "checks.profile=[lam_a] checks.profile_points=100000000"):
        app(override, *fit, *override.split(" "), pre=small_file, timeout_s=90.0)
    app("fit.bounds={lam_a:[-100,100]} (wider than the law's)", *fit,
        "fit.bounds={lam_a:[-100,100]}", pre=small_file, expect="either")
    app("checks.address of a port nobody listens on", *fit, "checks.bootstrap=2",
        "checks.executor=dask", "checks.address=tcp://127.0.0.1:9",
        "checks.bootstrap_standard_errors=false", pre=small_file, timeout_s=90.0,
        expect="either")  # by design the fit is kept, the checks' failure a warning
    app("output=standard output.dpi=100000", *QUICK[:3], "output=standard", "output.dpi=100000",
        timeout_s=90.0)
    app("hydra.run.dir=. (the working directory, holding a scene)", *SMALL, "hydra.run.dir=.",
        pre=small_file, run_dir=None, check=_unchanged("small.h5", b"") if False else None)
    app("hydra.run.dir=..", *QUICK, "hydra.run.dir=..", run_dir=None)
    app("hydra.sweep.dir=/ in a sweep", "-m", *QUICK, "solve.substeps=1,2",
        "hydra.sweep.dir=/", run_dir=None)
    app("hydra.sweep.subdir=/etc in a sweep", "-m", *QUICK, "solve.substeps=1,2",
        "hydra.sweep.dir=sweep", "hydra.sweep.subdir=/etc", run_dir=None)
    app("hydra.output_subdir=null", *QUICK, "hydra.output_subdir=null", expect="either",
        check=compare_status("run", ("completed",)))
    app("-m solve.substeps=1,1 (the same job twice)", "-m", *QUICK, "solve.substeps=1,1",
        "hydra.sweep.dir=sweep", run_dir=None, expect="either",
        check=_all_completed(2, "sweep/*/result.h5"))
    app("-m law.lam_a=interval(0,1)", "-m", *QUICK, "law=linear_zeta",
        "law.lam_a=interval(0,1)", "hydra.sweep.dir=sweep", run_dir=None)
    app("solve.substeps given twice", *QUICK, "solve.substeps=2", "solve.substeps=3",
        expect="either")
    app("solve.v_min=${solve.substeps} (an interpolation to another key)", *QUICK,
        "solve.v_min=${solve.substeps}", expect="either")
    app("--cfg job --resolve with an unset variable", *QUICK,
        "solve.v_min=${oc.env:ADV_UNSET_VARIABLE}", "--cfg", "job", "--resolve")
    app("--info", *QUICK, "--info", run_dir=None, expect="either", check=lambda r, w: None)
    app("--config-dir /nonexistent", *QUICK, "--config-dir", "/nonexistent", expect="either")


def _register_session4_hang_cases() -> None:
    for suffix in (".h5", ".npz"):
        CASES.append(Case("scenes", f"scenes check a FIFO named s{suffix}", lambda w, s=suffix: [
            cli("orientflow-scenes"), "check", str(_fifo(f"s{s}")(w))],
            timeout_s=_FIFO_OPEN_S))
    app("scene file a FIFO", "scene=file", "scene.names=[fifo.h5]", "output=minimal",
        "inlet.fraction=keep", pre=lambda w: _fifo("fifo.h5")(w), timeout_s=_FIFO_OPEN_S)

    def meas(label: str, *extra: str, stack: Callable[[Path], Path] = _good_stack,
             pre: Callable[[Path], None] | None = None, expect: str = "refuse",
             **options: Any) -> None:
        def setup(work: Path) -> list[str]:
            if pre:
                pre(work)
            return [cli("orientflow-measure"), str(stack(work)), "--pixel-size", "0.1",
                    "--fps", "100", "--grain", "rice", "-o", str(work / "o.h5"),
                    *MEASURE_FAST, *extra]
        CASES.append(Case("measure", f"measure {label}", setup, expect,
                          check=_no_partial("o.h5"), **options))

    meas("stack a FIFO named s.npy", stack=_fifo("s.npy"), timeout_s=_FIFO_OPEN_S)
    meas("--calibration a FIFO", "--calibration", "c.json", pre=lambda w: _fifo("c.json")(w),
         timeout_s=_FIFO_OPEN_S)
    meas("--flat a FIFO", "--flat", "f.npy", pre=lambda w: _fifo("f.npy")(w),
         timeout_s=_FIFO_OPEN_S)

    def fifo_in_run(label: str, relative: str, drop_result: bool = False) -> None:
        def setup(work: Path) -> list[str]:
            _make_runs(work)
            run = work / "runs" / "r1"
            if drop_result:
                (run / "result.h5").unlink()
            target = run / relative
            target.parent.mkdir(exist_ok=True)
            if target.exists():
                target.unlink()
            os.mkfifo(target)
            return [cli("orientflow-compare"), str(work / "runs"), "--format", "csv"]
        CASES.append(Case("compare", f"compare {label}", setup, "either",
                          check=_rows_hold("r2"), timeout_s=_FIFO_OPEN_S))

    fifo_in_run(".hydra/overrides.yaml a FIFO", ".hydra/overrides.yaml")
    fifo_in_run(".hydra/config.yaml a FIFO", ".hydra/config.yaml")
    fifo_in_run("failure.json a FIFO, no result", "failure.json", drop_result=True)
    fifo_in_run("claim file a FIFO, no result", ".orientflow-claim", drop_result=True)

    def plugin4(label: str, target: str, expect: str = "refuse", **options: Any) -> None:
        plugin_law("advlaws4", PLUGIN4, label, target, expect, **options)

    plugin4("swallows the time limit's alarm (limit 2 s)", "SwallowingLaw",
            env={"ORIENTFLOW_LAW_TIME_LIMIT_S": "2"})
    plugin4("ignores SIGALRM (limit 2 s)", "AlarmIgnoringLaw",
            env={"ORIENTFLOW_LAW_TIME_LIMIT_S": "2"})
    plugin4("returns read-only arrays", "ReadOnlyLaw", "either")
    plugin4("returns three values", "TupleOfThreeLaw")
    plugin4("returns subnormal lam and psi", "SubnormalLaw", "either")


def _register_session4_signal_cases() -> None:
    def signalled(group: str, label: str, argv: Callable[[Path], list[str]], signum: int,
                  when: Any, **options: Any) -> None:
        CASES.append(Case(group, label, argv, "either", kill=(signum, when),
                          expected_status=(128 + signum,), **options))

    signalled("law", "law new SIGINT", lambda w: [cli("orientflow-law"), "new", "mylaw",
                                                   str(w / "pkg")], signal.SIGINT, 0.3)
    signalled("scenes", "scenes list SIGINT", lambda w: [cli("orientflow-scenes"), "list"],
              signal.SIGINT, 0.6)
    signalled("convert", "convert SIGTERM", lambda w: [
        cli("orientflow-scenes"), "convert", str(write_npz(w / "in.npz")), str(w / "o.h5")],
        signal.SIGTERM, 0.8, check=_no_partial("o.h5"))
    signalled("scenes", "scenes check SIGINT (.npz)", lambda w: [
        cli("orientflow-scenes"), "check", str(write_npz(w / "s.npz"))], signal.SIGINT, 0.8)
    measure = lambda w: [cli("orientflow-measure"), str(_good_stack(w)),  # noqa: E731
                         "--pixel-size", "0.1", "--fps", "100", "--grain", "rice", "-o",
                         str(w / "o.h5"), *MEASURE_FAST]
    for name, signum in (("SIGTERM", signal.SIGTERM), ("SIGHUP", signal.SIGHUP),
                         ("SIGKILL", signal.SIGKILL), ("SIGINT", signal.SIGINT)):
        signalled("measure", f"measure {name} while measuring", measure, signum, 3.0,
                  check=_no_partial("o.h5"))
    runs = lambda *extra: lambda w: (_make_runs(w), [  # noqa: E731
        cli("orientflow-compare"), str(w / "runs"), *extra])[-1]
    signalled("compare", "compare --figure SIGTERM", runs("--figure", "f.png"),
              signal.SIGTERM, 1.5)
    signalled("compare", "compare --models SIGINT", runs("--models"), signal.SIGINT, 1.0)
    signalled("app", "app --cfg job SIGINT", lambda w: [cli("orientflow"), *QUICK, "--cfg",
                                                        "job"], signal.SIGINT, 0.8)
    signalled("app", "app --help SIGINT", lambda w: [cli("orientflow"), "--help"],
              signal.SIGINT, 0.6)
    app("SIGINT while figures are drawn (output=full)", *QUICK[:3], "output=full",
        kill=(signal.SIGINT, _exists("run/orientflow.log")), delay=1.5, expect="either",
        expected_status=(130,), check=compare_status(
            "run", ("interrupted", "failed", "incomplete", "completed", "none")))

    # stdout a full device or closed, and a reader that stops
    for where in ("full", "closed"):
        CASES.append(Case("compare", f"compare stdout {where}", runs(), "either",
                          stdout_to=where))
        CASES.append(Case("scenes", f"scenes list stdout {where}", lambda w: [
            cli("orientflow-scenes"), "list"], "either", stdout_to=where))
        CASES.append(Case("scenes", f"scenes check stdout {where}", lambda w: [
            cli("orientflow-scenes"), "check", str(write_h5(w / "s.h5"))], "either",
            stdout_to=where))
        CASES.append(Case("law", f"law new stdout {where}", lambda w: [
            cli("orientflow-law"), "new", "mylaw", str(w / "pkg")], "either",
            stdout_to=where))
        CASES.append(Case("measure", f"measure stdout {where}", measure, "either",
                          stdout_to=where, check=_no_partial("o.h5")))
        app(f"stdout {where}", *QUICK, expect="either", stdout_to=where,
            check=compare_status("run", ("completed", "failed")))
        app(f"--cfg job stdout {where}", *QUICK, "--cfg", "job", run_dir=None,
            expect="either", stdout_to=where, check=lambda r, w: None)
    CASES.append(Case("compare", "compare into a pipe closed after 1 byte", lambda w: (
        _make_runs(w), ["bash", "-c", f"'{cli('orientflow-compare')}' '{w / 'runs'}' "
                        "| head -c 1 >/dev/null; exit ${PIPESTATUS[0]}"])[-1], "either"))


def _register_session4_entry_cases() -> None:
    def scenes(label: str, *argv: str, expect: str = "refuse",
               pre: Callable[[Path], None] | None = None) -> None:
        def setup(work: Path) -> list[str]:
            if pre:
                pre(work)
            return [cli("orientflow-scenes"), *[a.format(work=work) for a in argv]]
        CASES.append(Case("scenes", f"scenes {label}", setup, expect))

    scenes("with no subcommand", expect="either")  # the listing is its default
    scenes("list --bogus", "list", "--bogus")
    scenes("check with two paths", "check", "{work}/s.h5", "{work}/s.h5",
           pre=lambda w: write_h5(w / "s.h5"))
    scenes("check --r-g 0.5 on an .h5 file", "check", "{work}/s.h5", "--r-g", "0.5",
           expect="either", pre=lambda w: write_h5(w / "s.h5"))
    scenes("check a path with a newline", "check", "{work}/a\nb.h5", expect="either",
           pre=lambda w: write_h5(w / "a\nb.h5"))
    scenes("check /proc/self/environ", "check", "/proc/self/environ")

    def meas(label: str, *extra: str, expect: str = "refuse",
             pre: Callable[[Path], None] | None = None,
             base: tuple[str, ...] = ("--pixel-size", "0.1", "--fps", "100")) -> None:
        def setup(work: Path) -> list[str]:
            if pre:
                pre(work)
            return [cli("orientflow-measure"), str(_good_stack(work)), *base, "--grain",
                    "rice", "-o", str(work / "o.h5"), *MEASURE_FAST, *extra]
        CASES.append(Case("measure", f"measure {label}", setup, expect,
                          check=_no_partial("o.h5")))

    meas("a good stack (the baseline)", expect="accept")
    for label, extra in (("--windows 1,1", ("--windows", "1,1")),
                         ("--windows 0", ("--windows", "0")),
                         ("--windows a,b", ("--windows", "a,b")),
                         ("--windows 100000", ("--windows", "100000")),
                         ("--neighbours 2 (even)", ("--neighbours", "2")),
                         ("--neighbours 1000001", ("--neighbours", "1000001")),
                         ("--inlet-row 10000", ("--inlet-row", "10000")),
                         ("--inlet-row -1", ("--inlet-row", "-1")),
                         ("--frame-gap 100000", ("--frame-gap", "100000")),
                         ("--pairs 0", ("--pairs", "0")), ("--max-gap 0", ("--max-gap", "0")),
                         ("--roi 0 0 0 0", ("--roi", "0", "0", "0", "0")),
                         ("--calibration auto --depth nan", ("--calibration", "auto",
                                                             "--depth", "nan"))):
        meas(label, *extra)
    meas("--pixel-size 1e300", base=("--pixel-size", "1e300", "--fps", "100"))
    meas("--pixel-size -1", base=("--pixel-size", "-1", "--fps", "100"))
    meas("--fps 1e-300", base=("--pixel-size", "0.1", "--fps", "1e-300"))
    meas("--flat all zeros", "--flat", "f.npy",
         pre=lambda w: np.save(w / "f.npy", np.zeros((128, 128), np.float32)))
    meas("--dark brighter than the frames", "--dark", "d.npy",
         pre=lambda w: np.save(w / "d.npy", np.full((128, 128), 5.0, np.float32)))
    meas("--wall-mask all walls", "--wall-mask", "m.npy",
         pre=lambda w: np.save(w / "m.npy", np.ones((128, 128), np.uint8)))
    meas("--wall-mask of another shape", "--wall-mask", "m.npy",
         pre=lambda w: np.save(w / "m.npy", np.zeros((50, 70), np.uint8)))
    meas("--piv-stack of another shape", "--piv-stack", "p.npy",
         pre=lambda w: np.save(w / "p.npy", np.zeros((10, 64, 64), np.float32)))
    meas("--calibration JSON with NaN values", "--calibration", "c.json",
         pre=lambda w: (w / "c.json").write_text('{"scale": NaN, "a": NaN}'))
    meas("--calibration JSON a list", "--calibration", "c.json",
         pre=lambda w: (w / "c.json").write_text("[1, 2, 3]"))
    CASES.append(Case("measure", "measure a .seq without its .log", lambda w: (
        (w / "s.seq").write_bytes(os.urandom(8192)),
        [cli("orientflow-measure"), str(w / "s.seq"), "--pixel-size", "0.1", "--fps", "100",
         "--grain", "rice", "-o", str(w / "o.h5")])[-1]))


def _register_session4_cases() -> None:
    _register_pass(4, _register_session4_writing_cases, _register_session4_link_cases,
                   _register_session4_orphan_cases, _register_session4_convert_cases,
                   _register_session4_range_cases, _register_session4_override_cases,
                   _register_session4_hang_cases, _register_session4_signal_cases,
                   _register_session4_entry_cases)


# == the fifth session's fresh pass (issue 24): new classes, as a hostile user and a broken
# machine would bring them =====================================================================
def _island(key: str, rows: slice = slice(4, 7), cols: slice = slice(3, 6)
            ) -> Callable[[Any], None]:
    """NaN in a block of ``key`` inside the window (an island a PIV or radiograph left)."""
    def change(d: np.ndarray) -> np.ndarray:
        d = d.astype(float)
        d[rows, cols] = np.nan
        return d
    return transform(key, change)


def _as_dtype(key: str, dtype: str) -> Callable[[Any], None]:
    return transform(key, lambda d: d.astype(dtype))


def _scores_finite_or_refused(run_dir: str = "run") -> Check:
    return run_completed(run_dir)


def _register_session5_scene_cases() -> None:
    h5("NaN island in the measurement", _island("measurement"), "either")
    h5("NaN island in u", _island("u"), "either")
    h5("NaN island in v", _island("v"), "either")
    h5("measurement NaN in a whole column", _island("measurement", slice(None), slice(4, 5)),
       "either")
    h5("measurement NaN everywhere", _island("measurement", slice(None), slice(None)), "either")
    h5("measurement NaN on the inlet row only", _island("measurement", slice(0, 2),
                                                        slice(None)), "either")
    for key, dtype in (("u", "float16"), ("v", "int32"), ("x", "int64"), ("y", "float32"),
                       ("measurement", "float16"), ("A_inlet", "float16"), ("u", "uint8"),
                       ("measurement", "int8"), ("u", ">f8"), ("v", "float32"),
                       ("A_inlet", "float32")):
        h5(f"{key} as {dtype} (mixed dtypes)", _as_dtype(key, dtype), "either")
    h5("window as floats", replace("window", np.array([1.5, 10.0, 1.0, 8.0])))
    h5("window rows reversed (10, 1)", replace("window", np.array([10, 1, 8, 1])))
    h5("window starting at -5", replace("window", np.array([-5, 10, 1, 8])))
    h5("window of two values", replace("window", np.array([1, 10])))
    h5("window of 2**62", replace("window", np.array([1, 2**62, 1, 8])))
    h5("r_g -0.5", attr("r_g", -0.5), "either")  # an oblate grain: r_g lies in (-1, 1)
    h5("r_g 1e308", attr("r_g", 1e308), "either")
    h5("r_g as the text '0.6'", attr("r_g", "0.6"), "either")
    h5("r_g as an array", attr("r_g", np.array([0.6, 0.7])))
    h5("format_version 2**62", attr("format_version", 2**62))
    h5("format_version -1", attr("format_version", -1))
    h5("format_version 2.5", attr("format_version", 2.5))
    h5("name of 100 kB", attr("name", "n" * 100_000), "either")
    h5("name with a right-to-left override", attr("name", "abc\u202edcba"), "either")
    h5("name '/'", attr("name", "/"), "either")
    h5("name '..'", attr("name", ".."), "either")
    h5("geometry in capitals", attr("geometry", "AXISYMMETRIC"), "either")
    h5("measurement_convention in capitals", attr("measurement_convention", "LONG_AXIS"),
       "either")
    h5("grain JSON of 1 MB", attr("grain", json.dumps({"note": "g" * 1_000_000})), "either")
    h5("provenance a JSON list", attr("provenance", "[1, 2, 3]"), "either")
    h5("x with a NaN", _set("x", 3, np.nan))
    h5("x with +inf", _set("x", 8, np.inf))
    h5("an unknown dataset of a million values", replace("junk", np.zeros(1_000_000)),
       "either")
    npz("NaN island in Q11", "either", Q11=np.where(
        np.add.outer(np.arange(NY), np.arange(NX)) % 7 == 3, np.nan, 0.1))
    npz("Q12 a masked (NaN) column", "either",
        Q12=np.where(np.arange(NX)[None, :] == 4, np.nan, np.zeros((NY, NX))))
    npz("u as int16", "either", u=np.zeros((NY, NX), np.int16))
    npz("x as float16", "either", x=np.linspace(0, 24, NX).astype(np.float16))
    npz("r_g as the text '0.6'", "either", r_g="0.6")
    npz("r_g negative", "either", r_g=-0.6)
    npz("name as bytes", "either", name=np.bytes_(b"bytes\xffname"))
    npz("a pickled object member", "either", junk=np.array([{"a": 1}], dtype=object))
    mat("NaN island in Q11", "either", Q11=np.where(
        np.add.outer(np.arange(NY), np.arange(NX)) % 5 == 1, np.nan, 0.1))
    mat("u as int8", "either", u=np.zeros((NY, NX), np.int8))
    mat("r_g a 2 x 2 matrix", r_g=np.full((2, 2), 0.6))
    mat("x stored as a column (9 x 1)", "either", x=np.linspace(0, 24, NX)[:, None])


def _register_session5_app_cases() -> None:
    # -- Hydra multirun edge cases ----------------------------------------------------
    def sweep(label: str, *overrides: str, expect: str = "either", count: int = 0,
              **options: Any) -> None:
        app(label, "-m", *QUICK, "hydra.sweep.dir=sweep", *overrides, run_dir=None,
            expect=expect, check=options.pop("check", _all_completed(count, "sweep/*/result.h5")),
            **options)

    sweep("-m the same value twice", "scene.generator.B=2,2", count=2)
    sweep("-m every job into one subdir", "scene.generator.B=2,3", "hydra.sweep.subdir=same",
          check=_all_completed(1, "sweep/same/result.h5"))
    sweep("-m range(2,4)", "scene.generator.B=range(2,4)", count=2)
    sweep("-m range with a zero step", "scene.generator.B=range(2,3,0)", expect="refuse")
    sweep("-m an empty choice()", "scene.generator.B=choice()", expect="refuse")
    sweep("-m glob(*) on a number", "scene.generator.B=glob(*)", expect="refuse")
    sweep("-m joblib n_jobs=0", "hydra/launcher=joblib", "hydra.launcher.n_jobs=0",
          "scene.generator.B=2,3", count=2)
    sweep("-m joblib n_jobs=-1", "hydra/launcher=joblib", "hydra.launcher.n_jobs=-1",
          "scene.generator.B=2,3", count=2)
    sweep("-m nothing to sweep", count=1)
    sweep("-m hydra.sweep.dir a regular file", "scene.generator.B=2,3", expect="refuse",
          pre=lambda w: (w / "sweep").write_text("not a directory"))
    app("hydra.mode=MULTIRUN without -m", *QUICK, "hydra.mode=MULTIRUN",
        "hydra.sweep.dir=sweep", "scene.generator.B=2,3", run_dir=None, expect="either",
        check=_all_completed(2, "sweep/*/result.h5"))
    app("hydra.job.chdir=true with a relative scene file", *SMALL, "hydra.job.chdir=true",
        pre=small_file, expect="either", check=lambda r, w: "wrong refusal: the scene file " \
        "exists" if "does not exist" in r.stderr else run_completed()(r, w))
    app("hydra/job_logging=disabled", *QUICK, "hydra/job_logging=disabled", expect="either")
    app("hydra/hydra_logging=disabled", *QUICK, "hydra/hydra_logging=disabled",
        expect="either")
    app("hydra.output_subdir=.hydra2", *QUICK, "hydra.output_subdir=.hydra2", expect="either")
    app("hydra.run.dir empty", *QUICK, "hydra.run.dir=", run_dir=None)
    app("hydra.job.name=../../x", *QUICK, "hydra.job.name=../../adv5_escaped", expect="either",
        check=lambda r, w: "lost file: the log was written outside the run, two directories " \
        "up" if (w.parent / "adv5_escaped.log").exists() else None)
    app("+hydra.foo=1", *QUICK, "+hydra.foo=1", expect="either")
    app("hydra.run.dir an existing regular file", *QUICK, run_dir="afile",
        pre=lambda w: (w / "afile").write_text("keep me"),
        check=_unchanged("afile", b"keep me"))
    app("hydra.run.dir under a regular file", *QUICK, run_dir="afile/sub",
        pre=lambda w: (w / "afile").write_text("keep me"),
        check=_unchanged("afile", b"keep me"))
    # -- overrides ----------------------------------------------------------------------
    app("solve.substeps=1024 (the limit)", *QUICK, "solve.substeps=1024", expect="either")
    app("output.dpi=1 with figures", *QUICK[:-1], "output=standard", "output.dpi=1",
        expect="either")
    app("output.plots=[nonexistent]", *QUICK, "output.plots=[nonexistent]")
    app("scene.names=[] (a file scene of no files)", "scene=file", "scene.names=[]",
        "output=minimal")
    app("the same scene file twice", "scene=file", "scene.names=[small.h5,small.h5]",
        "output=minimal", "inlet.fraction=keep", pre=small_file, expect="either")
    app("law.lam_a=1e-320 (subnormal)", *QUICK, "law=linear_zeta", "law.lam_a=1e-320",
        expect="either")
    app("optimizer.budget=0", *SMALL, "law=linear_zeta", "optimizer=nelder_mead",
        "optimizer.budget=0", pre=small_file)
    app("optimizer.budget=1 (one evaluation)", *SMALL, "law=linear_zeta", "optimizer=nelder_mead",
        "optimizer.budget=1", "fit.uncertainty=false", pre=small_file, expect="either")
    app("fit.free naming lam_a twice", *SMALL, "law=linear_zeta", "optimizer=nelder_mead",
        "fit.free=[lam_a,lam_a]", pre=small_file)
    app("fit.bounds lower above upper", *SMALL, "law=linear_zeta", "optimizer=nelder_mead",
        "+fit.bounds={lam_a:[1,0]}", pre=small_file)
    app("fit.bounds with NaN", *SMALL, "law=linear_zeta", "optimizer=nelder_mead",
        "+fit.bounds={lam_a:[nan,1]}", pre=small_file)
    app("score.representation=t (lower case)", *QUICK, "score.representation=t",
        expect="either")
    app("solve.v_min=1e-320", *QUICK, "solve.v_min=1e-320", expect="either")
    app("closure=orf on the quick scene", *QUICK, "closure=orf", expect="either")
    # -- the machine's environment ----------------------------------------------------
    unicode_name = "\u00e9t\u00e9_\u65e5\u672c"

    def named(work: Path) -> None:
        write_h5(work / "small.h5", attr("name", unicode_name))

    for label, env in (("LC_ALL=C", {"LC_ALL": "C", "LANG": "C"}),
                       ("PYTHONIOENCODING=ascii", {"PYTHONIOENCODING": "ascii"}),
                       ("LC_ALL=tr_TR.UTF-8", {"LC_ALL": "tr_TR.UTF-8"}),
                       ("PYTHONUTF8=0 LANG=en_US.ISO-8859-1",
                        {"PYTHONUTF8": "0", "LANG": "en_US.ISO-8859-1", "LC_ALL": ""})):
        app(f"{label} with a non-ASCII scene name", *SMALL, pre=named, expect="either",
            env=env)
        CASES.append(Case("compare", f"compare {label} over a non-ASCII scene name",
                          lambda w, e=env: (named(w), subprocess.run(
                              [cli("orientflow"), f"hydra.run.dir={w / 'runs' / 'r1'}", *SMALL],
                              cwd=w, capture_output=True, env={**os.environ, **e}),
                              [cli("orientflow-compare"), str(w / "runs")])[-1], "either",
                          env=env, check=_rows_hold("r1")))
    app("HOME a missing directory", *QUICK, expect="accept", env={"HOME": "/nonexistent/home"})
    app("HOME unset", *QUICK, expect="accept", env={"ADV_UNSET": "HOME"})
    app("HOME a regular file", *QUICK, expect="accept",
        pre=lambda w: (w / "home").write_text("x"), env={"HOME": "home"})
    app("MPLCONFIGDIR a regular file, figures drawn", *QUICK[:-1], "output=standard",
        expect="accept", pre=lambda w: (w / "mpl").write_text("x"), env={"MPLCONFIGDIR": "mpl"})
    app("TMPDIR a missing directory", *QUICK, expect="accept", env={"TMPDIR": "/nonexistent"})
    app("TZ garbage", *QUICK, expect="accept", env={"TZ": "Nowhere/Garbage+99"})
    app("NUMBA_DISABLE_JIT=1 in a fit", *FIT[:-5], "optimizer.budget=4",
        "fit.uncertainty=false", pre=small_file, expect="either",
        env={"NUMBA_DISABLE_JIT": "1"})
    app("NUMBA_NUM_THREADS=1000", *QUICK, expect="either", env={"NUMBA_NUM_THREADS": "1000"})
    app("OMP_NUM_THREADS=0", *QUICK, expect="either", env={"OMP_NUM_THREADS": "0"})
    app("ulimit -v 1 GB (address space)", *QUICK, expect="either",
        env={"ADV_ULIMIT_V": "1000000"})
    app("ulimit -n 14 (very few descriptors)", *QUICK, expect="either",
        env={"ADV_ULIMIT_N": "14"})
    app("cwd deleted before the run", *QUICK, expect="either",
        env={"ADV_CWD_GONE": "1"})


def _register_session5_sweep_cases() -> None:
    started = _sweep_started
    no_running = compare_status("sweep", ("completed", *_NOT_COMPLETED, "none"))

    def interrupted(label: str, signum: int, *overrides: str, **options: Any) -> None:
        app(label, "-m", *QUICK, "hydra.sweep.dir=sweep", "scene.generator.B=2,3,4",
            *overrides, run_dir=None, kill=(signum, started), expect="either",
            expected_status=(128 + signum,), check=no_running, **options)

    interrupted("SIGINT in a basic sweep", signal.SIGINT)
    interrupted("SIGKILL in a basic sweep", signal.SIGKILL)
    interrupted("SIGTERM in a joblib sweep of quick runs", signal.SIGTERM,
                "hydra/launcher=joblib", "hydra.launcher.n_jobs=2")
    interrupted("SIGINT twice in a basic sweep", signal.SIGINT,
                env={"ADV_DOUBLE_SIGNAL": "1"})
    interrupted("SIGHUP in a basic sweep", signal.SIGHUP)

    def resweep(work: Path) -> None:
        subprocess.run([cli("orientflow"), "-m", *QUICK, "hydra.sweep.dir=sweep",
                        "scene.generator.B=2"], cwd=work, capture_output=True)
    app("a sweep into a finished sweep's directory", "-m", *QUICK, "hydra.sweep.dir=sweep",
        "scene.generator.B=5,6", run_dir=None, pre=resweep, expect="either",
        check=_all_completed(1, "sweep/*/result.h5"))
    # -- concurrent runs into one place ---------------------------------------------------
    app("3 runs into one directory at once", *QUICK, concurrent=3, expect="either",
        check=lambda r, w: run_completed()(Result(r.case, "", "", 0), w))
    CASES.append(Case("convert", "convert 2 at once into one destination", lambda w: (
        write_npz(w / "in.npz"), [cli("orientflow-scenes"), "convert", str(w / "in.npz"),
                                  str(w / "o.h5")])[-1], "either", concurrent=2,
                      check=lambda r, w: None if _loads(w / "o.h5") or not (
                          w / "o.h5").exists() else "lost file: o.h5 damaged"))
    CASES.append(Case("law", "law new 2 at once into one directory", lambda w: [
        cli("orientflow-law"), "new", "twin", str(w / "pkg")], "either", concurrent=2,
                      check=_package_compiles("pkg")))
    CASES.append(Case("compare", "compare --html 2 at once into one file", lambda w: (
        _make_runs(w), [cli("orientflow-compare"), str(w / "runs"), "--html",
                        str(w / "t.html")])[-1], "either", concurrent=2,
                      check=lambda r, w: None if not (w / "t.html").exists() or "r2" in (
                          w / "t.html").read_text(errors="replace")
                      else "lost file: t.html lacks r2"))
    CASES.append(Case("measure", "measure 2 at once into one -o", lambda w: [
        cli("orientflow-measure"), str(_good_stack(w)), "--pixel-size", "0.1", "--fps",
        "100", "--grain", "rice", "-o", str(w / "o.h5"), *MEASURE_FAST], "either",
        concurrent=2, check=lambda r, w: None if _loads(w / "o.h5") or not (
            w / "o.h5").exists() else "lost file: o.h5 damaged"))


def _package_compiles(directory: str) -> Check:
    def check(result: Result, work: Path) -> str | None:
        import py_compile

        for path in (work / directory).rglob("*.py"):
            try:
                py_compile.compile(str(path), doraise=True)
            except py_compile.PyCompileError as error:
                return f"accepted but wrong: {path.name} does not compile: {error.msg[:100]}"
        return None
    return check


def _many_runs(count: int, broken: int) -> Callable[[Path], None]:
    """``count`` copies of a completed run under work/runs, ``broken`` of them damaged in
    turn: truncated, empty, a directory named result.h5, garbage, a claim only."""
    def make(work: Path) -> None:
        _make_runs(work)
        runs = work / "runs"
        source = (runs / "r1" / "result.h5").read_bytes()
        for k in range(count):
            (runs / f"c{k:03d}").mkdir()
            target = runs / f"c{k:03d}" / "result.h5"
            kind = k % 5 if k < broken else -1
            if kind == 0:
                target.write_bytes(source[:len(source) // 3])
            elif kind == 1:
                target.write_bytes(b"")
            elif kind == 2:
                target.mkdir()
            elif kind == 3:
                target.write_bytes(os.urandom(len(source)))
            elif kind == 4:
                (target.parent / ".orientflow-claim").write_text("1")
            else:
                target.write_bytes(source)
    return make


def _rows_counted(minimum: int) -> Check:
    def check(result: Result, work: Path) -> str | None:
        if result.status != 0:
            return None
        rows = list(csv.DictReader(result.stdout.splitlines()))
        completed = sum(r.get("status") == "completed" for r in rows)
        if len(rows) < minimum:
            return f"lost file: {len(rows)} rows, at least {minimum} expected"
        if completed > minimum - 18:  # the 20 damaged copies must not show as completed
            return f"accepted but wrong: {completed} completed rows"
        return None
    return check


def _register_session5_compare_cases() -> None:
    def many(label: str, *extra: str, count: int = 300, broken: int = 20,
             check: Check | None = None) -> None:
        CASES.append(Case("compare", f"compare {label}", lambda w: (
            _many_runs(count, broken)(w), [cli("orientflow-compare"), str(w / "runs"),
                                           *extra])[-1], "either", check=check))

    many("over 300 runs, 20 broken (csv)", "--format", "csv", check=_rows_counted(302))
    many("--html over 300 runs, 20 broken", "--html", "t.html")
    many("--figure over 120 runs, 20 broken", "--figure", "f.png", count=120)

    def empty_dirs(runs: Path) -> None:
        for k in range(2000):
            (runs / f"empty{k:04d}").mkdir()

    def deep(runs: Path) -> None:
        path = runs
        for k in range(40):
            path = path / f"d{k}"
        path.mkdir(parents=True)
        shutil.copytree(runs / "r1", path / "deep_run")

    def loop(runs: Path) -> None:
        (runs / "loop").symlink_to("..")

    def partials(runs: Path) -> None:
        for k in range(300):
            (runs / "r1" / f"result.h5.tmp{k}").write_bytes(b"\0" * 64)

    def future(runs: Path) -> None:
        os.utime(runs / "r1" / "result.h5", (4102444800, 4102444800))  # 2100
        os.utime(runs / "r2" / "result.h5", (0, 0))

    def skewed_start(runs: Path) -> None:
        _edit_result(runs / "r1", attr("started_utc", "9999-99-99T99:99:99"))

    for label, damage in (("2000 empty directories beside 2 runs", empty_dirs),
                          ("a run 40 directories deep", deep),
                          ("a symbolic-link loop among the runs", loop),
                          ("300 partial files in a run", partials),
                          ("result mtimes in 2100 and 1970", future),
                          ("a started time that is no time", skewed_start)):
        _compare_damaged(label, damage)
    for columns in ("0", "abc", "100000"):
        CASES.append(Case("compare", f"compare COLUMNS={columns}", lambda w: (
            _make_runs(w), [cli("orientflow-compare"), str(w / "runs")])[-1], "either",
            env={"COLUMNS": columns}, check=_rows_hold("r1", "r2")))


def _register_session5_law_cases() -> None:
    for name in ("class", "None", "\u00fcber", "_", "__init__", "nadler", "a b", "x",
                 "Law", "lambda", "con", "print"):
        CASES.append(Case("law", f"law new named {name!r}", lambda w, n=name: [
            cli("orientflow-law"), "new", n, str(w / "pkg")], "either",
            check=_package_compiles("pkg")))


def _register_session5_measure_cases() -> None:
    def meas(label: str, frames: Callable[[], Any] | None, *extra: str,
             expect: str = "either", pre: Callable[[Path], None] | None = None) -> None:
        def setup(work: Path) -> list[str]:
            stack = _good_stack(work)
            if frames is not None:
                np.save(stack, frames())
            if pre:
                pre(work)
            return [cli("orientflow-measure"), str(stack), "--pixel-size", "0.1", "--fps",
                    "100", "--grain", "rice", "-o", str(work / "o.h5"), *MEASURE_FAST, *extra]
        CASES.append(Case("measure", f"measure {label}", setup, expect,
                          check=_no_partial("o.h5")))

    rng = np.random.default_rng(3)
    good = lambda: np.load(_good_stack(Path(os.environ.get("ADV_CACHE", "/tmp"))))  # noqa: E731

    def edited(change: Callable[[np.ndarray], Any]) -> Callable[[], Any]:
        return lambda: change(good().astype(np.float64))

    def nan_island(f: np.ndarray) -> np.ndarray:
        f[:, 40:60, 40:60] = np.nan
        return f

    def nan_column(f: np.ndarray) -> np.ndarray:
        f[:, :, 70] = np.nan
        return f

    def inf_pixel(f: np.ndarray) -> np.ndarray:
        f[3, 10, 10] = np.inf
        return f

    meas("a 2-D stack (one image)", lambda: rng.random((128, 128)), expect="refuse")
    meas("a 4-D stack", lambda: rng.random((2, 3, 128, 128)), expect="refuse")
    meas("a stack of a single frame", lambda: rng.random((1, 128, 128)), expect="refuse")
    meas("frames of 7 x 7 px", lambda: rng.random((4, 7, 7)), expect="refuse")
    meas("a NaN island in the frames", edited(nan_island))
    meas("a masked (NaN) column in the frames", edited(nan_column))
    meas("an infinite pixel", edited(inf_pixel))
    meas("frames as int64 near 2**62", edited(lambda f: (f * 2**60).astype(np.int64)))
    meas("complex frames", edited(lambda f: f + 1j * f), expect="refuse")
    meas("boolean frames", edited(lambda f: f > 0.5))
    meas("float16 frames", edited(lambda f: f.astype(np.float16)))
    meas("an object (pickled) stack", lambda: np.array([1, "a"], dtype=object),
         expect="refuse")
    meas("--piv-stack with NaN columns", None, "--piv-stack", "p.npy",
         pre=lambda w: np.save(w / "p.npy", nan_column(np.load(w / "s.npy").astype(float))))
    meas("--flat with a NaN column", None, "--flat", "f.npy",
         pre=lambda w: np.save(w / "f.npy", np.where(np.arange(128) == 9, np.nan,
                                                     np.ones((128, 128)))))
    meas("--wall-mask of 0.5 values", None, "--wall-mask", "m.npy",
         pre=lambda w: np.save(w / "m.npy", np.full((128, 128), 0.5)))
    meas("--wall-mask with NaN", None, "--wall-mask", "m.npy",
         pre=lambda w: np.save(w / "m.npy", np.where(np.arange(128) < 20, np.nan,
                                                     np.zeros((128, 128)))))
    meas("--dark complex", None, "--dark", "d.npy", expect="refuse",
         pre=lambda w: np.save(w / "d.npy", np.zeros((128, 128), complex)))
    meas("--roi of 100000 px", None, "--roi", "0", "100000", "0", "100000")
    meas("--roi stop before start (100 10)", None, "--roi", "100", "10", "100", "10",
         expect="refuse")
    meas("--name of 100 kB", None, "--name", "n" * 100_000)


def _register_session5_cases() -> None:
    _register_pass(5, _register_session5_scene_cases, _register_session5_app_cases,
                   _register_session5_sweep_cases, _register_session5_compare_cases,
                   _register_session5_law_cases, _register_session5_measure_cases)


def all_cases() -> list[Case]:
    if not CASES:
        for register in (_register_scene_cases, _register_convert_cases, _register_app_cases,
                         _register_plugin_cases, _register_filesystem_cases,
                         _register_compare_cases, _register_signal_cases,
                         _register_measure_cases, _register_fresh_cases,
                         _register_session4_cases, _register_session5_cases):
            register()
    return CASES


QUICK_LABELS = ("h5 y decreasing", "npz x 0-d", "convert --r-g inf", "app solve.v_min=-1")


def campaign(base: Path, select: str | None = None, quick: bool = False, jobs: int = 2,
             exclude: tuple[str, ...] = (), session: int | None = None,
             done: set[str] = frozenset()) -> list[Result]:  # type: ignore[assignment]
    cases = [c for c in all_cases() if c.label not in done]
    if session is not None:
        cases = [c for c in cases if c.session == session]
    if quick:
        cases = [c for c in cases if c.label in QUICK_LABELS]
    if select:
        cases = [c for c in cases if any(part in c.label for part in select.split("|"))]
    for skip in exclude:
        cases = [c for c in cases if not any(part in c.label for part in skip.split("|"))]
    base.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("ADV_CACHE", str(base))
    if any(c.group == "compare" for c in cases):  # once, before the pool
        _make_cache(Path(os.environ["ADV_CACHE"]) / "adv_runs_cache")
    lock = threading.Lock()

    def one(item: Case) -> Result:
        started = time.monotonic()
        result = run_case(item, base)
        with lock:
            mark = "BAD " if result.outcome in BAD else "    "
            print(f"{mark}{result.outcome:<18} {time.monotonic() - started:5.1f}s "
                  f"{item.label}: {result.detail[:150]}", flush=True)
        return result

    with ThreadPoolExecutor(jobs) as pool:
        return list(pool.map(one, cases))


def logged_results(log: Path) -> list[Result]:
    """The outcomes a log of this script printed (one line per case), as results."""
    import re

    labels = sorted(((c.label, c) for c in all_cases()), key=lambda item: -len(item[0]))
    pattern = re.compile(r"^(?:BAD )?\s*(" + "|".join(OUTCOMES[::-1]) + r")\s+[\d.]+s (.*)$")
    results = []
    for line in log.read_text(errors="replace").splitlines():
        match = pattern.match(line)
        if match:
            for label, item in labels:
                if match.group(2).startswith(label + ":"):
                    results.append(Result(item, match.group(1),
                                          match.group(2)[len(label) + 2:]))
                    break
    return results


def table(results: list[Result]) -> str:
    groups = sorted({r.case.group for r in results})
    lines = ["| group | tried | " + " | ".join(OUTCOMES) + " |",
             "|---|---|" + "---|" * len(OUTCOMES)]
    for group in groups + ["**all**"]:
        chosen = [r for r in results if group == "**all**" or r.case.group == group]
        counts = Counter(r.outcome for r in chosen)
        lines.append(f"| {group} | {len(chosen)} | "
                     + " | ".join(str(counts.get(o, 0)) for o in OUTCOMES) + " |")
    return "\n".join(lines)


def startup_window(delays: list[float], tries: int, command: str = "orientflow-scenes"
                   ) -> str:
    """How a Ctrl-C at ``delays`` s after ``command list`` starts ends, ``tries`` times each
    (interleaved): "signal" (killed before Python's handler exists: no output, status
    130), "one line" (orientflow's sentence), "traceback in site" (Python's, raised while
    the ``site`` module reads the environment's ``.pth`` files), "traceback before
    orientflow" (in the console script's import, before orientflow's first line runs),
    "traceback in orientflow" (in orientflow's code before its handler), "finished" (the
    command ended first).  A table."""
    outcomes: dict[float, Counter] = {delay: Counter() for delay in delays}
    for _ in range(tries):
        for delay in delays:
            process = subprocess.Popen([cli(command), "list"], stdout=subprocess.DEVNULL,
                                       stderr=subprocess.PIPE, text=True,
                                       preexec_fn=_default_signals)
            time.sleep(delay)
            process.send_signal(signal.SIGINT)
            _, stderr = process.communicate(timeout=TIMEOUT_S)
            frames = [line for line in stderr.splitlines() if line.strip().startswith("File")]
            outcomes[delay][
                "traceback in site" if "Traceback" in stderr and "<frozen site>" in stderr else
                "traceback in orientflow" if "Traceback" in stderr and any(
                    f"{os.sep}orientflow{os.sep}" in line for line in frames) else
                "traceback before orientflow" if "Traceback" in stderr else
                "one line" if "interrupted by the user" in stderr else
                "signal" if process.returncode in (-signal.SIGINT, 130) and not stderr.strip()
                else "finished" if process.returncode == 0 else f"exit {process.returncode}"
            ] += 1
    lines = ["| delay after start | " + " | ".join(f"{d:g} s" for d in delays) + " |",
             "|---|" + "---|" * len(delays),
             "| outcomes | " + " | ".join(", ".join(f"{k} {v}" for k, v in
                                                  sorted(outcomes[d].items()))
                                        for d in delays) + " |"]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("-k", dest="select", help="only cases whose label contains this "
                                                  "(several: A|B)")
    parser.add_argument("-x", dest="exclude", action="append", default=[],
                        help="leave out cases whose label contains this (several: A|B; "
                             "repeatable)")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--session", type=int, default=None,
                        help="only the cases of one pass (2: the second session's, 3: the "
                             "third's)")
    parser.add_argument("--load-scale", type=float, default=None,
                        help="multiply the 60 s limits by this (default: the load average "
                             "per core, between 1 and 4)")
    parser.add_argument("--dir", default=None, help="working directory (default: a temp one)")
    parser.add_argument("--list", action="store_true", help="list the cases and exit")
    parser.add_argument("--resume", metavar="LOG", default=None,
                        help="leave out the cases whose outcome a log of this script holds "
                             "(an interrupted pass); --table LOG... prints their counts")
    parser.add_argument("--only", metavar="LOG", default=None,
                        help="only the cases whose outcome a log of this script holds (the "
                             "part of a pass to run again)")
    parser.add_argument("--table", nargs="+", metavar="LOG", default=None,
                        help="print the table of the outcomes in these logs and exit")
    parser.add_argument("--startup-window", type=int, metavar="TRIES", default=None,
                        help="send Ctrl-C to `orientflow-scenes list` at fixed delays after "
                             "it starts, TRIES times each, and print how each ended")
    args = parser.parse_args()
    if args.startup_window:
        print(f"load average {os.getloadavg()[0]:.1f}")
        print(startup_window([0.01, 0.03, 0.05, 0.1, 0.15, 0.2, 0.3, 0.5, 1.0],
                             args.startup_window))
        return
    if args.table:
        logged = [r for log in args.table for r in logged_results(Path(log))]
        print(table(logged))
        print(f"\n{len(logged)} cases, {sum(r.outcome in BAD for r in logged)} bad")
        return
    if args.list:
        for item in all_cases():
            print(f"{item.session} {item.group:<10} {item.label}")
        print(len(all_cases()), "cases")
        return
    import tempfile

    global LOAD_SCALE
    LOAD_SCALE = args.load_scale if args.load_scale else min(4.0, max(
        1.0, os.getloadavg()[0] / (os.cpu_count() or 1)))
    print(f"time limits: {TIMEOUT_S * LOAD_SCALE:g} s per case", flush=True)
    out = os.environ.get("ORIENTFLOW_BENCHMARK_OUT")  # the smoke test's temporary folder
    base = (Path(args.dir) if args.dir else Path(out) / "adversarial" if out
            else Path(tempfile.mkdtemp(prefix="orientflow-adv-")))
    os.environ.setdefault("ADV_CACHE", str(base))
    done = {r.case.label for r in logged_results(Path(args.resume))} if args.resume else set()
    if args.only:
        wanted = {r.case.label for r in logged_results(Path(args.only))}
        done |= {c.label for c in all_cases() if c.label not in wanted}
    results = campaign(base, args.select, args.quick, args.jobs, tuple(args.exclude),
                       args.session, done)
    print()
    print(table(results))
    bad = [r for r in results if r.outcome in BAD]
    print(f"\n{len(results)} cases, {len(bad)} bad")
    for r in bad:
        print(f"  {r.outcome}: {r.case.label}: {r.detail}")
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
