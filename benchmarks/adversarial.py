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
    try:
        argv = case.setup(work)
    except Exception as error:  # the harness's own failure: report it, never hide it
        return Result(case, "traceback", f"harness setup failed: {error!r}")
    token = uuid.uuid4().hex
    env = dict(os.environ, ADV_CASE=token, PYTHONPATH=str(work), HYDRA_FULL_ERROR="0",
               COLUMNS="200", **case.env)
    prefix: list[str] = []  # the harness runs under nice; its children inherit it
    if case.unprivileged:
        prefix = list(WITHOUT_OVERRIDE)
    if case.ulimit_f is not None:
        prefix = ["bash", "-c", f'ulimit -f {case.ulimit_f}; exec "$@"', "bash", *prefix]
    if case.env.get("ADV_ULIMIT_N"):
        prefix = ["bash", "-c", f'ulimit -n {case.env["ADV_ULIMIT_N"]}; exec "$@"', "bash",
                  *prefix]
    processes = [subprocess.Popen(prefix + argv, cwd=work, env=env, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True, start_new_session=True,
                                  preexec_fn=_default_signals)
                 for _ in range(case.concurrent)]
    if case.kill is not None:
        signum, when = case.kill
        deadline = time.monotonic() + TIMEOUT_S * LOAD_SCALE
        if callable(when):
            while not when(work) and time.monotonic() < deadline \
                    and processes[0].poll() is None:
                time.sleep(0.05)
        else:
            time.sleep(when)
        time.sleep(case.delay)
        if callable(signum):  # a fault injected while the command runs, not a signal
            signum(work)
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
            outputs.append(process.communicate(timeout=TIMEOUT_S * LOAD_SCALE))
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
        result.outcome, result.detail = "hang", f"no exit within {TIMEOUT_S * LOAD_SCALE:g} s"
    elif held:
        result.outcome, result.detail = "orphan", "the command ended but a process it " \
            f"started held its output open {TIMEOUT_S * LOAD_SCALE:g} s"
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


def _register_plugin_cases() -> None:
    def plugin(label: str, target: str, expect: str = "refuse", extra: tuple = (),
               **options: Any) -> None:
        def pre(work: Path) -> None:
            (work / "advlaws.py").write_text(PLUGIN)
            small_file(work)
        app(f"plugin law {label}", *SMALL, f"law._target_=advlaws.{target}", *extra,
            expect=expect, pre=pre, **options)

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
def _register_compare_cases() -> None:
    def damaged(label: str, damage: Callable[[Path], None], expect: str = "either",
                allowed: tuple[str, ...] = ("completed", "unreadable", "failed", "incomplete",
                                            "interrupted")) -> None:
        def setup(work: Path) -> list[str]:
            _make_runs(work)
            damage(work / "runs" / "r1")
            return [cli("orientflow-compare"), str(work / "runs"), "--format", "csv"]

        def check(result: Result, work: Path) -> str | None:
            if result.status != 0:
                return None
            if "r2" not in result.stdout:
                return "lost file: the healthy run r2 is missing from the table"
            table = list(csv.DictReader(result.stdout.splitlines()))
            row = [r.get("status", "") for r in table if r.get("run", "").endswith("r1")]
            if "completed" in row and "completed" not in allowed:  # the status column only
                return "accepted but wrong: the damaged run shows as completed"
            return None
        CASES.append(Case("compare", f"compare {label}", setup, expect, check=check))

    def fifo(run: Path) -> None:
        (run / "result.h5").unlink()
        os.mkfifo(run / "result.h5")

    def symlink_to(target: str) -> Callable[[Path], None]:
        def damage(run: Path) -> None:
            (run / "result.h5").unlink()
            (run / "result.h5").symlink_to(target)
        return damage

    not_done = ("unreadable", "failed", "incomplete", "interrupted")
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
        def pre(work: Path) -> None:
            (work / "advlaws3.py").write_text(PLUGIN3)
            small_file(work)
        app(f"plugin law {label}", *SMALL, f"law._target_=advlaws3.{target}", expect=expect,
            pre=pre, **options)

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


def _register_fresh_cases() -> None:
    global _SESSION
    _SESSION = 3
    try:
        for register in (_register_fresh_scene_cases, _register_fresh_convert_cases,
                         _register_fresh_app_cases, _register_fresh_signal_cases,
                         _register_fresh_compare_cases, _register_fresh_measure_cases):
            register()
    finally:
        _SESSION = 2


def all_cases() -> list[Case]:
    if not CASES:
        for register in (_register_scene_cases, _register_convert_cases, _register_app_cases,
                         _register_plugin_cases, _register_filesystem_cases,
                         _register_compare_cases, _register_signal_cases,
                         _register_measure_cases, _register_fresh_cases):
            register()
    return CASES


QUICK_LABELS = ("h5 y decreasing", "npz x 0-d", "convert --r-g inf", "app solve.v_min=-1")


def campaign(base: Path, select: str | None = None, quick: bool = False, jobs: int = 2,
             exclude: tuple[str, ...] = (), session: int | None = None) -> list[Result]:
    cases = all_cases()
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
    args = parser.parse_args()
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
    results = campaign(base, args.select, args.quick, args.jobs, tuple(args.exclude),
                       args.session)
    print()
    print(table(results))
    bad = [r for r in results if r.outcome in BAD]
    print(f"\n{len(results)} cases, {len(bad)} bad")
    for r in bad:
        print(f"  {r.outcome}: {r.case.label}: {r.detail}")
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
