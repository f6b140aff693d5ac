"""Malformed and hostile inputs for orientflow's readers, and how each one ended (issue 15).

A corruption generator over the formats orientflow reads -- the HDF5 scene file, NumPy
``.npz`` and MATLAB ``.mat`` imports, the run's ``result.h5`` (through
``orientflow-compare``'s row reader) and ``orientflow-scenes check`` -- builds structural
mutations (each one makes the input invalid: a missing or misshapen dataset, a non-realisable
inlet, an external link, a non-integer format version, ...) and byte-level corruptions
(truncation, flipped bytes, zeroed blocks, garbage), feeds each to the reader and sorts the
outcome into

* ``refused``: an :class:`~orientflow.errors.OrientflowError` with a one-line message that
  names the file (the clear refusal the user should see; a file on which the reader hangs
  is stopped after ``READER_TIMEOUT_S`` by orientflow's own time limit and refused);
* ``accepted_sane``: the input was accepted and what came out passes independent checks
  (a scene that satisfies every documented invariant and solves; a result row with
  well-typed values);
* bad outcomes: ``traceback`` (any other exception), ``hang`` (no answer within
  ``HARNESS_TIMEOUT_S``), ``accepted_wrong`` (a structurally invalid input accepted, or an accepted
  input that breaks an invariant).

``tests/test_fuzz.py`` runs a fixed-seed campaign of a few hundred inputs (about 30 s) and
requires zero bad outcomes; this script runs bigger ones and prints the table of
docs/reliability.md:

    .venv/bin/python benchmarks/fuzz_inputs.py --seed 0 --byte-cases 40   # ~1 min
    .venv/bin/python benchmarks/fuzz_inputs.py --quick                     # a few seconds
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import io
import json
import os
import signal
import tempfile
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

# The readers' own time limits (a hostile file that hangs HDF5 is stopped after these) and
# the harness's: no answer within HARNESS_TIMEOUT_S is a hang.
READER_TIMEOUT_S = 5.0
HARNESS_TIMEOUT_S = 20.0
OUTCOMES = ("refused", "accepted_sane", "traceback", "hang", "accepted_wrong")
BAD = ("traceback", "hang", "accepted_wrong")


@dataclass
class Case:
    """One malformed input: ``write(path)`` creates it; ``must_refuse`` says whether any
    acceptance is wrong (structural mutations) or acceptance is fine if sane (byte noise)."""

    format: str
    label: str
    write: Callable[[Path], None]
    must_refuse: bool
    suffix: str


@dataclass
class Outcome:
    case: Case
    outcome: str
    detail: str
    cli: bool = False

    @property
    def source(self) -> str:
        return f"{self.case.format} via orientflow-scenes check" if self.cli else self.case.format


class _Timeout(Exception):
    pass


@contextlib.contextmanager
def _deadline(seconds: float) -> Iterator[None]:
    def expire(signum: int, frame: Any) -> None:
        raise _Timeout

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


# -- valid base inputs ---------------------------------------------------------------------
NX, NY = 9, 12


def base_arrays(seed: int = 0) -> dict[str, np.ndarray]:
    """A small analytic hopper (9 x 12 nodes) with a smooth made-up measurement (fresh
    copies of arrays made once per seed: every case starts from them)."""
    return {key: value.copy() for key, value in _base_arrays(seed).items()}


@functools.cache
def _base_arrays(seed: int) -> dict[str, np.ndarray]:
    import orientflow as of

    scene = of.kinematic_hopper(nx=NX, ny=NY, spacing=3.0, outlet_width=6.0)
    rng = np.random.default_rng(seed)
    X = np.linspace(-1.0, 1.0, NX)[None, :] * np.ones((NY, 1))
    q11 = 0.2 * np.exp(-X**2) + 0.01 * rng.normal(size=(NY, NX))
    q12 = 0.05 * X
    return {"x": scene.x, "y": scene.y, "u": scene.u, "v": scene.v, "Q11": q11, "Q12": q12,
            "A_inlet": scene.A_inlet}


def base_scene():
    from orientflow.scenes.importers import from_arrays

    a = base_arrays()
    return from_arrays(a["x"], a["y"], a["u"], a["v"], a["Q11"], a["Q12"], r_g=0.6,
                       convention="long_axis", name="fuzz_base", A_inlet=a["A_inlet"],
                       window=(1, 10, 1, 8))


# -- HDF5 scene files ----------------------------------------------------------------------
def _h5_case(label: str, edit: Callable[[Any, Path], None]) -> Case:
    def write(path: Path) -> None:
        import h5py

        _valid_scene_file(path)
        with h5py.File(path, "a") as f:
            edit(f, path)
    return Case("scene.h5", label, write, True, ".h5")


def _replace(key: str, data: Any, **options: Any) -> Callable[[Any, Path], None]:
    def edit(f: Any, path: Path) -> None:
        if key in f:
            del f[key]
        f.create_dataset(key, data=data, **options)
    return edit


def _transform(key: str, change: Callable[[np.ndarray], Any]) -> Callable[[Any, Path], None]:
    def edit(f: Any, path: Path) -> None:
        data = change(f[key][()].copy())
        del f[key]
        f[key] = data
    return edit


def _attr(key: str, value: Any) -> Callable[[Any, Path], None]:
    def edit(f: Any, path: Path) -> None:
        f.attrs[key] = value
    return edit


def _delete(key: str, attribute: bool = False) -> Callable[[Any, Path], None]:
    def edit(f: Any, path: Path) -> None:
        if attribute:
            del f.attrs[key]
        else:
            del f[key]
    return edit


def _set(index: Any, value: float) -> Callable[[np.ndarray], np.ndarray]:
    def change(array: np.ndarray) -> np.ndarray:
        array = array.astype(float)
        array[index] = value
        return array
    return change


def _external_link(f: Any, path: Path) -> None:
    import h5py

    other = path.with_name(path.stem + "_linked.h5")
    with h5py.File(other, "w") as g:
        g["u"] = f["u"][()]
    del f["u"]
    f["u"] = h5py.ExternalLink(other.name, "/u")


def _external_storage(f: Any, path: Path) -> None:
    raw = path.with_name(path.stem + "_raw.bin")
    data = f["v"][()].astype("<f8")
    raw.write_bytes(data.tobytes())
    del f["v"]
    f.create_dataset("v", shape=data.shape, dtype="<f8", external=[(raw.name, 0, data.nbytes)])


def _virtual(f: Any, path: Path) -> None:
    import h5py

    other = path.with_name(path.stem + "_source.h5")
    data = f["u"][()]
    with h5py.File(other, "w") as g:
        g["u"] = data
    layout = h5py.VirtualLayout(shape=data.shape, dtype=data.dtype)
    layout[...] = h5py.VirtualSource(other.name, "u", shape=data.shape)
    del f["u"]
    f.create_virtual_dataset("u", layout)


def _unknown_filter(f: Any, path: Path) -> None:
    data = f["u"][()]
    del f["u"]
    f.create_dataset("u", data=data, chunks=data.shape, compression=32_123,
                     allow_unknown_filter=True)


def _group_for(key: str) -> Callable[[Any, Path], None]:
    def edit(f: Any, path: Path) -> None:
        del f[key]
        f.create_group(key)
    return edit


def _non_psd(array: np.ndarray) -> np.ndarray:
    array[3] = np.diag([1.5, -0.5, 0.0])  # trace 1, symmetric, eigenvalue -0.5
    return array


def scene_h5_cases() -> list[Case]:
    """Structural mutations of a valid scene file; each makes it invalid."""
    edits: dict[str, Callable[[Any, Path], None]] = {}
    for key in ("x", "y", "u", "v", "A_inlet"):
        edits[f"missing /{key}"] = _delete(key)
    edits.update({
        "u wrong shape": _transform("u", lambda a: a[:, :-1]),
        "v 1-D": _transform("v", lambda a: a.ravel()),
        "A_inlet wrong shape": _transform("A_inlet", lambda a: a[:, :2, :2]),
        "measurement wrong shape": _transform("measurement", lambda a: a[..., 0]),
        "x 2-D": _transform("x", lambda a: np.stack([a, a])),
        "u NaN": _transform("u", _set((2, 3), np.nan)),
        "v inf": _transform("v", _set((5, 1), np.inf)),
        "A_inlet NaN": _transform("A_inlet", _set((1, 0, 0), np.nan)),
        "x NaN": _transform("x", _set(2, np.nan)),
        "measurement NaN": _transform("measurement", _set((4, 4, 0, 1), np.nan)),
        "u strings": _replace("u", np.full((NY, NX), "abc", dtype="S3")),
        "v complex": _transform("v", lambda a: a + 1j),
        "measurement compound": _replace("measurement", np.zeros((NY, NX, 2, 2),
                                                                 dtype=[("a", "f8")])),
        "u group": _group_for("u"),
        "u external link": _external_link,
        "v external storage": _external_storage,
        "u virtual dataset": _virtual,
        "u unknown filter (plugin)": _unknown_filter,
        "A_inlet not positive semi-definite": _transform("A_inlet", _non_psd),
        "A_inlet trace 2": _transform("A_inlet", lambda a: 2 * a),
        "A_inlet asymmetric": _transform("A_inlet", _set((0, 0, 1), 0.4)),
        "A_inlet eigenvalue above 1": _transform(
            "A_inlet", lambda a: np.broadcast_to(np.diag([1.2, -0.1, -0.1]), a.shape).copy()),
        "measurement with trace": _transform("measurement", _set((2, 2, 1, 1), 0.4)),
        "v all upward": _transform("v", lambda a: -np.abs(a) - 1.0),
        "v upward node": _transform("v", _set((6, 4), -50.0)),
        "v zero": _transform("v", lambda a: 0 * a),
        "x decreasing": _transform("x", lambda a: a[::-1].copy()),
        "y non-uniform": _transform("y", lambda a: a**1.3),
        "x two nodes": lambda f, p: (_transform("x", lambda a: a[:2])(f, p),
                                     _transform("A_inlet", lambda a: a[:2])(f, p)),
        "window outside": _replace("window", np.array([0, 99, 0, 9])),
        "window three entries": _replace("window", np.array([0, 5, 1])),
        "window NaN": _replace("window", np.array([0.0, np.nan, 1.0, 5.0])),
        "window fractional": _replace("window", np.array([0.5, 5, 1, 5])),
        "window empty": _replace("window", np.array([5, 5, 1, 5])),
        "r_g missing": _delete("r_g", attribute=True),
        "r_g 1.5": _attr("r_g", 1.5),
        "r_g -1": _attr("r_g", -1.0),
        "r_g NaN": _attr("r_g", np.nan),
        "r_g complex": _attr("r_g", 0.5 + 0.1j),
        "r_g text": _attr("r_g", "rice"),
        "r_g two values": _attr("r_g", np.array([0.1, 0.2])),
        "format other": _attr("format", "something-else"),
        "format_version 'one'": _attr("format_version", "one"),
        "format_version 99": _attr("format_version", 99),
        "format_version 1.5": _attr("format_version", 1.5),
        "format_version -3": _attr("format_version", -3),
        "format_version list": _attr("format_version", np.array([1, 2])),
        "name terminal escape": _attr("name", "\x1b[2Jevil"),
        "name newline": _attr("name", "a\nforged log line"),
        "name 1000 characters": _attr("name", "n" * 1000),
        "name not UTF-8": _attr("name", np.bytes_(b"\xff\xfe")),
        "name a number": _attr("name", 42),
        "name empty": _attr("name", ""),
        "measurement_convention unknown": _attr("measurement_convention", "major"),
        "measurement_convention number": _attr("measurement_convention", 5),
        "provenance invalid JSON": _attr("provenance", "{not json"),
        "provenance JSON list": _attr("provenance", "[1, 2]"),
        "provenance nested 100000 deep": _attr("provenance", "[" * 100_000),
        "grain not UTF-8": _attr("grain", np.bytes_(b"{\xff}")),
        "u wrong units": lambda f, p: f["u"].attrs.__setitem__("units", "m/s"),
        "grid of 10^8 nodes declared": lambda f, p: (
            _replace("x", np.arange(10_000.0), compression="gzip")(f, p),
            _replace("y", np.arange(10_000.0), compression="gzip")(f, p)),
        "measurement_valid values 2": _replace("measurement_valid",
                                               np.full((NY, NX), 2, dtype=np.int8)),
        "measurement_valid wrong shape": _replace("measurement_valid",
                                                  np.ones((NY, NX + 1), dtype=bool)),
        "grad_exact wrong shape": _replace("grad_exact", np.zeros((NY, NX, 2, 2))),
    })
    return [_h5_case(label, edit) for label, edit in edits.items()]


# The valid files the cases of a format start from, written once per process and then
# copied (writing them afresh for every case was a third of a campaign's CPU time).
_VALID_FILES: dict[str, bytes] = {}


def _copy_of_valid(kind: str, path: Path, write: Callable[[Path], None]) -> None:
    if kind not in _VALID_FILES:
        write(path)
        _VALID_FILES[kind] = path.read_bytes()
    else:
        path.write_bytes(_VALID_FILES[kind])


def _valid_scene_file(path: Path) -> None:
    from orientflow.scenes import save_scene

    _copy_of_valid("scene", path, lambda target: save_scene(base_scene(), target))


def byte_cases(fmt: str, suffix: str, write_valid: Callable[[Path], None], rng: np.random.Generator,
               count: int) -> list[Case]:
    """Byte-level corruptions of a valid file: truncations, flipped bytes, zeroed blocks,
    garbage; accepted when what comes out is sane."""
    cases: list[Case] = []

    def corrupt(kind: str, k: int) -> Callable[[Path], None]:
        seed = int(rng.integers(2**31))

        def write(path: Path) -> None:
            write_valid(path)
            data = bytearray(path.read_bytes())
            local = np.random.default_rng(seed)
            if kind == "truncate":
                data = data[: int(local.integers(0, len(data)))]
            elif kind == "flip":
                for index in local.integers(0, len(data), size=int(local.integers(1, 24))):
                    data[index] ^= int(local.integers(1, 256))
            elif kind == "zero":
                start = int(local.integers(0, len(data)))
                end = min(len(data), start + int(local.integers(8, 512)))
                data[start:end] = bytes(end - start)
            elif kind == "garbage":
                data = bytearray(local.bytes(int(local.integers(0, 4096))))
            path.write_bytes(bytes(data))
        return write

    kinds = ["truncate", "flip", "flip", "zero"]
    for k in range(count):
        kind = kinds[k % len(kinds)]
        cases.append(Case(fmt, f"{kind} #{k}", corrupt(kind, k), False, suffix))
    cases.append(Case(fmt, "garbage", corrupt("garbage", count), False, suffix))
    cases.append(Case(fmt, "empty file", lambda p: p.write_bytes(b""), True, suffix))
    return cases


# -- NumPy and MATLAB imports --------------------------------------------------------------
IMPORT_OPTIONS = {"r_g": 0.6, "convention": "long_axis"}


def _import_variables() -> dict[str, Any]:
    a = base_arrays()
    return {"x": a["x"], "y": a["y"], "u": a["u"], "v": a["v"], "Q11": a["Q11"],
            "Q12": a["Q12"]}


def _save_npz(path: Path, variables: dict[str, Any]) -> None:
    with open(path, "wb") as handle:
        np.savez_compressed(handle, **variables)


def _save_mat(path: Path, variables: dict[str, Any]) -> None:
    from scipy.io import savemat

    savemat(path, variables, do_compression=True)


def _import_writer(save: Callable[[Path, dict[str, Any]], None],
                   change: Callable[[dict[str, Any]], dict[str, Any]] | None = None
                   ) -> Callable[[Path], None]:
    """A writer of the import variables (changed by ``change``) in ``save``'s format."""
    def write(path: Path) -> None:
        variables = _import_variables()
        if change is not None:
            variables = change(variables)
        save(path, variables)
    return write


def _npz_writer(change: Callable[[dict[str, Any]], dict[str, Any]] | None = None
                ) -> Callable[[Path], None]:
    return _import_writer(_save_npz, change)


def _mat_writer(change: Callable[[dict[str, Any]], dict[str, Any]] | None = None
                ) -> Callable[[Path], None]:
    return _import_writer(_save_mat, change)


def _with(**values: Any) -> Callable[[dict[str, Any]], dict[str, Any]]:
    def change(variables: dict[str, Any]) -> dict[str, Any]:
        out = dict(variables)
        for key, value in values.items():
            if value is None:
                out.pop(key, None)
            else:
                out[key] = value(out) if callable(value) else value
        return out
    return change


def _import_mutations() -> dict[str, Callable[[dict[str, Any]], dict[str, Any]]]:
    return {
        "missing Q12": _with(Q12=None),
        "missing v": _with(v=None),
        "u text": _with(u=lambda d: np.full(d["u"].shape, "a")),
        "Q11 complex": _with(Q11=lambda d: d["Q11"] + 1j),
        "r_g complex": _with(r_g=np.array(0.5 + 0.2j)),
        "r_g text": _with(r_g=np.array("rice")),
        "r_g two values": _with(r_g=np.array([0.1, 0.2])),
        "r_g 3.0": _with(r_g=np.array(3.0)),
        "convention bogus": _with(convention=np.array("bogus")),
        "convention a number": _with(convention=np.array(7.0)),
        "name a matrix": _with(name=np.ones((2, 2))),
        "window 3 entries": _with(window=np.array([1, 2, 3])),
        "window NaN": _with(window=np.array([1.0, np.nan, 2.0, 3.0])),
        "x not a meshgrid": _with(x=lambda d: np.random.default_rng(1).normal(
            size=d["u"].shape)),
        "Q11 NaN": _with(Q11=lambda d: np.where(np.eye(*d["u"].shape, dtype=bool), np.nan,
                                                d["Q11"])),
        "u 1-D": _with(u=lambda d: d["u"].ravel()),
        "v other shape": _with(v=lambda d: d["v"][:-1]),
        "x 3-D": _with(x=lambda d: np.zeros((2, 2, 2))),
        "v upward": _with(v=lambda d: -d["v"]),
        "A_inlet not positive semi-definite": _with(A_inlet=lambda d: np.broadcast_to(
            np.diag([1.5, -0.5, 0.0]), (NX, 3, 3)).copy()),
        "A_inlet wrong shape": _with(A_inlet=np.zeros((3, 3))),
    }


def import_cases(fmt: str) -> list[Case]:
    writer, suffix = (_npz_writer, ".npz") if fmt == "npz" else (_mat_writer, ".mat")
    cases = [Case(fmt, label, writer(change), True, suffix)
             for label, change in _import_mutations().items()]
    if fmt == "npz":
        def single_array(path: Path) -> None:
            with open(path, "wb") as handle:
                np.save(handle, np.zeros(3))

        def pickled(path: Path) -> None:
            with open(path, "wb") as handle:
                np.savez(handle, **{**_import_variables(),
                                    "u": np.array([{"a": 1}], dtype=object)})
        cases += [Case(fmt, "a single .npy array", single_array, True, suffix),
                  Case(fmt, "object (pickled) array", pickled, True, suffix)]
    else:
        def cell(path: Path) -> None:
            from scipy.io import savemat

            savemat(path, {**_import_variables(),
                           "u": np.array([[np.zeros(2), "x"]], dtype=object)})
        cases.append(Case(fmt, "u a cell array", cell, True, suffix))
    return cases


# -- results ---------------------------------------------------------------------------------
def _valid_result(path: Path) -> None:
    _copy_of_valid("result", path, _write_valid_result)


def _write_valid_result(path: Path) -> None:
    import orientflow as of
    from orientflow import artifacts
    from orientflow.experiment.run import SceneRecord

    scene = base_scene()
    solution = of.solve(scene, of.Nadler())  # the default scheme: realisable by construction
    record = artifacts.RunRecord(status="completed", output_level="maps", scenes=[
        SceneRecord(scene=scene, solution=solution, scores=of.score(solution, scene),
                    timings={"solve_s": 0.01})], law=of.Nadler())
    artifacts.write_result(path, record)


def _result_case(label: str, edit: Callable[[Any], None]) -> Case:
    def write(path: Path) -> None:
        import h5py

        _valid_result(path)
        with h5py.File(path, "a") as f:
            edit(f)
    return Case("result.h5", label, write, True, ".h5")


def _scores(f: Any) -> Any:
    return f["scenes"][sorted(f["scenes"])[0]]["scores"]


def result_cases() -> list[Case]:
    """Structural damage to a valid result.h5: each must give an 'unreadable' row (or a
    row whose damaged value is refused), never abort the table."""
    def set_score(value: Any) -> Callable[[Any], None]:
        return lambda f: _scores(f).attrs.__setitem__("err", value)

    edits: dict[str, Callable[[Any], None]] = {
        "score err text": set_score("abc"),
        "score err a list": set_score("[1, 2]"),
        "score e_a text": lambda f: _scores(f).attrs.__setitem__("e_a", "high"),
        "schema other": lambda f: f.attrs.__setitem__("schema", "other"),
        "no timings group": lambda f: f.__delitem__("timings"),
        "scenes a dataset": lambda f: (f.__delitem__("scenes"),
                                       f.create_dataset("scenes", data=[1, 2])),
        "scene timings solve_s text": lambda f: f["scenes"][sorted(f["scenes"])[0]][
            "timings"].attrs.__setitem__("solve_s", "slow"),
        "law parameters missing": lambda f: f["law"].__delitem__("parameters"),
        "provenance json garbage": lambda f: f["scenes"][sorted(f["scenes"])[0]][
            "provenance"].attrs.__setitem__("json", "{broken"),
        "status a number": lambda f: f.attrs.__setitem__("status", 3),
    }
    return [_result_case(label, edit) for label, edit in edits.items()]


# -- running the readers -------------------------------------------------------------------
def _one_line_naming(message: str, path: Path) -> bool:
    return "\n" not in message.strip() and str(path) in message


def _check_scene(scene: Any) -> str:
    """'' if ``scene`` satisfies the documented invariants and solves; else what is wrong."""
    import orientflow as of
    from orientflow.errors import OrientflowError

    problems = []
    for name in ("x", "y"):
        steps = np.diff(getattr(scene, name))
        if not (np.all(np.isfinite(steps)) and np.all(steps > 0)
                and np.ptp(steps) <= 1e-6 * steps.mean()):
            problems.append(f"{name} not uniform increasing")
    if not all(np.all(np.isfinite(getattr(scene, k))) for k in ("u", "v", "A_inlet")):
        problems.append("non-finite field")
    if not of.check_realisable(scene.A_inlet, tol=1e-6).ok:
        problems.append("A_inlet not realisable")
    if not -1.0 < scene.r_g < 1.0:
        problems.append("r_g outside (-1, 1)")
    if not (isinstance(scene.name, str) and scene.name.isprintable()):
        problems.append("name not printable")
    if scene.measurement is not None:
        Q = scene.measurement
        if not (np.all(np.isfinite(Q)) and np.allclose(Q, np.swapaxes(Q, -1, -2), atol=1e-6)
                and np.allclose(np.trace(Q, axis1=-2, axis2=-1), 0.0, atol=1e-6)):
            problems.append("measurement not symmetric traceless")
    if problems:
        return "; ".join(problems)
    try:
        solution = of.solve(scene, of.Nadler(), "crank_nicolson_linear",
                            x_order=4 if scene.shape[1] >= 5 else 2, on_failure="mask")
    except OrientflowError:
        return ""  # a clear refusal of the solve is sane
    if not np.all(np.isfinite(solution.A)):
        return "solution not finite"
    return ""


def _options(case: Case) -> dict[str, Any]:
    """Import options for ``case``; none that would override the value the mutation put
    into the file (options take precedence over file variables)."""
    if case.suffix not in (".npz", ".mat"):
        return {}
    return {k: v for k, v in IMPORT_OPTIONS.items() if not case.label.startswith(k)}


def _run_reader(case: Case, path: Path) -> tuple[str, str]:
    from orientflow.errors import OrientflowError

    if case.format == "result.h5":
        from orientflow.compare import rows_of_run

        rows = rows_of_run(path.parent)
        bad = [r for r in rows if r["status"] not in ("unreadable", "completed", "failed",
                                                      "interrupted")
               or not all(isinstance(r[k], float) for k in ("err", "e_a_percent", "solve_s"))]
        if bad:
            return "accepted_wrong", f"row {bad[0]}"
        if case.must_refuse and any(r["status"] == "completed" and not r["error"]
                                    and r["scene"] == "fuzz_base" and not np.isnan(r["err"])
                                    and case.label.startswith("score err") for r in rows):
            return "accepted_wrong", "damaged score shown as completed"
        unreadable = [r for r in rows if r["status"] == "unreadable"]
        if unreadable:
            return "refused", unreadable[0]["error"]
        return "accepted_sane", f"{len(rows)} row(s), status {rows[0]['status']}"
    from orientflow.scenes.io import load_scene_isolated

    options = _options(case)
    try:
        scene = load_scene_isolated(path, timeout_s=READER_TIMEOUT_S, **options)
    except OrientflowError as error:
        message = str(error)
        if not _one_line_naming(message, path):
            return "traceback", f"refusal not one line naming the file: {message[:200]!r}"
        return "refused", message
    if case.must_refuse:
        return "accepted_wrong", "a structurally invalid input was accepted"
    wrong = _check_scene(scene)
    return ("accepted_wrong", wrong) if wrong else ("accepted_sane", scene.name)


def _run_cli(case: Case, path: Path) -> tuple[str, str]:
    """``orientflow-scenes check`` in-process: exit 0 with 'ok', or 2 with one error line."""
    from orientflow.scenes import listing

    arguments = ["check", str(path)]
    for key, value in _options(case).items():
        arguments += [f"--{key.replace('_', '-')}", str(value)]
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = listing.main(arguments)
    lines = err.getvalue().strip().splitlines()
    if status == 2 and len(lines) == 1 and lines[0].startswith("orientflow-scenes: error:"):
        return "refused", lines[0]
    if status == 0 and out.getvalue().rstrip().endswith("ok"):
        return ("accepted_wrong", "check said ok") if case.must_refuse else (
            "accepted_sane", "ok")
    return "traceback", f"exit {status}, stderr {err.getvalue()[:200]!r}"


def run_case(case: Case, directory: Path, cli: bool = False) -> Outcome:
    """Create ``case`` in its own directory under ``directory`` and read it."""
    folder = Path(tempfile.mkdtemp(dir=directory))
    path = folder / (("result" if case.format == "result.h5" else "input") + case.suffix)
    case.write(path)
    try:
        with _deadline(HARNESS_TIMEOUT_S), np.errstate(all="ignore"):
            outcome, detail = (_run_cli if cli else _run_reader)(case, path)
    except _Timeout:
        outcome, detail = "hang", f"no answer in {HARNESS_TIMEOUT_S} s"
    except Exception as error:  # a traceback a user would see
        outcome, detail = "traceback", f"{type(error).__name__}: {error}"[:300]
    return Outcome(case, outcome, detail, cli)


def all_cases(seed: int = 0, byte_count: int = 12) -> list[tuple[Case, bool]]:
    """The campaign: ``(case, through_the_cli)`` pairs, deterministic for a seed."""
    rng = np.random.default_rng(seed)
    structural = scene_h5_cases()
    cases: list[tuple[Case, bool]] = [(c, False) for c in structural]
    cases += [(c, False) for c in byte_cases("scene.h5", ".h5", _valid_scene_file, rng,
                                             byte_count)]
    for fmt, writer in (("npz", _npz_writer()), ("mat", _mat_writer())):
        cases += [(c, False) for c in import_cases(fmt)]
        cases += [(c, False) for c in byte_cases(fmt, "." + fmt, writer, rng, byte_count)]
    cases += [(c, False) for c in result_cases()]
    cases += [(c, False) for c in byte_cases("result.h5", ".h5", _valid_result, rng,
                                             byte_count)]
    # The same structural scene files and a few corrupt imports through the command line.
    cases += [(c, True) for c in structural[:: 3]]
    cases += [(c, True) for c in import_cases("npz")[:: 4] + import_cases("mat")[:: 4]]
    return cases


def campaign(seed: int = 0, byte_count: int = 12, directory: Path | None = None
             ) -> list[Outcome]:
    from orientflow.artifacts import read as result_reader
    from orientflow.scenes import io as scene_io

    # The readers' own time limits, where the readers look them up (their modules).
    result_reader.SUMMARY_TIMEOUT_S = scene_io.LOAD_TIMEOUT_S = READER_TIMEOUT_S
    with tempfile.TemporaryDirectory() as scratch:
        root = Path(directory or scratch)
        return [run_case(case, root, cli) for case, cli in all_cases(seed, byte_count)]


def table(outcomes: list[Outcome]) -> str:
    """Markdown table: inputs per format with their outcomes."""
    counts: dict[str, Counter] = {}
    for o in outcomes:
        counts.setdefault(o.source, Counter())[o.outcome] += 1
    lines = ["| input | tried | " + " | ".join(OUTCOMES) + " |",
             "|---" * (len(OUTCOMES) + 2) + "|"]
    total = Counter()
    for fmt, counter in counts.items():
        total.update(counter)
        lines.append(f"| {fmt} | {sum(counter.values())} | "
                     + " | ".join(str(counter[k]) for k in OUTCOMES) + " |")
    lines.append(f"| **all** | {sum(total.values())} | "
                 + " | ".join(str(total[k]) for k in OUTCOMES) + " |")
    return "\n".join(lines)


def main() -> None:
    # Imported here, not at the top: the tests import this module by its path.
    from _common import quick_argument

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--byte-cases", type=int, default=40,
                        help="byte-level corruptions per format (default 40)")
    quick_argument(parser)  # tiny run (2 byte cases)
    parser.add_argument("--json", metavar="FILE", help="also write every outcome as JSON")
    args = parser.parse_args()
    start = time.perf_counter()
    outcomes = campaign(args.seed, 2 if args.quick else args.byte_cases)
    print(table(outcomes))
    stopped = sum("could not be read within" in o.detail for o in outcomes)
    print(f"\n{len(outcomes)} inputs in {time.perf_counter() - start:.1f} s (seed {args.seed}); "
          f"{stopped} refused by the readers' time limit")
    for o in outcomes:
        if o.outcome in BAD:
            print(f"BAD {o.outcome}: {o.source} {o.case.label}: {o.detail}")
    if args.json:
        Path(args.json).write_text(json.dumps([
            {"format": o.case.format, "label": o.case.label, "outcome": o.outcome,
             "detail": o.detail} for o in outcomes], indent=1))
    raise SystemExit(1 if any(o.outcome in BAD for o in outcomes) else 0)


if __name__ == "__main__":
    os.environ.setdefault("MPLBACKEND", "Agg")
    main()
