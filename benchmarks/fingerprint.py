"""Fingerprint the numbers: SHA-256 of every A field and every score, for refactors.

Solves every packaged scene (both shipped laws, numpy and compiled paths, scored in both
representations), the analytic hoppers and silos of ``_common``, the stress matrix's cases
(default scheme, both failure policies), every shipped scheme and law on a coarsened hopper,
every gradient estimator on a noisy hopper, a batched solve and an analytic twin, and writes
one digest per case: the bytes of ``A`` and ``valid`` and the ``repr`` of every score and
diagnostic count.  A refactor that promises "all numbers unchanged" compares two such files:

    .venv/bin/python benchmarks/fingerprint.py --out base.json          # before
    .venv/bin/python benchmarks/fingerprint.py --out new.json           # after
    .venv/bin/python benchmarks/fingerprint.py --compare base.json new.json
    .venv/bin/python benchmarks/fingerprint.py --table base.json new.json   # what moved

``--table`` prints, for every case whose counts differ, the invalid and dependent nodes and
the scores (scored nodes, E_A and Err in the T representation) before and after, as a
markdown table: a change that is meant to move numbers (a new dependence rule) is measured
with it.

``--shard K/N`` runs every N-th case (N processes share the work; ``--merge PART...`` joins
their files into ``--out``).

Bit-identical is the right test here (same machine, same libraries, same code path order);
across machines compare with a tolerance instead.  ``--quick`` runs a handful of cases on
coarse grids (the smoke test).
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import hashlib
import json
import re
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
from _common import GRAINS, LAWS, OUT, SCENES, quick_argument, scene

import orientflow as of
from orientflow.scores import REPRESENTATIONS, score

Case = tuple[str, Callable[[], Any], Any]  # label, solve -> Solution | list, scene to score


def _scheme(name: str, **settings: Any) -> Any:
    from orientflow.schemes import make_scheme

    return make_scheme(name, **settings)


def run_solve(sc: of.Scene, law: of.Law, scheme: str = "semi_lagrangian",
              scheme_settings: dict[str, Any] | None = None, **options: Any) -> Any:
    """One solve through whichever API the checked-out code has (kwargs or SolveOptions)."""
    stepper = _scheme(scheme, **(scheme_settings or {}))
    solve_options = getattr(of, "SolveOptions", None)
    if solve_options is None:
        return of.solve(sc, law, stepper, **options)
    return of.solve(sc, law, stepper, solve_options(**options))


def run_batch(problems: list[tuple[of.Scene, of.Law]], scheme: str, **options: Any) -> Any:
    """Solve ``problems`` together through the batch driver of the checked-out code."""
    try:
        from orientflow.schemes.batch import solve_batch  # before issue 23
    except ImportError:
        from orientflow.schemes.march import solve_batch

    solve_options = getattr(of, "SolveOptions", None)
    if solve_options is None:
        return solve_batch(problems, scheme, **options)
    return solve_batch(problems, _scheme(scheme), solve_options(**options))


def _digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()[:24]


def fingerprint(outcome: Any, sc: Any) -> dict[str, str]:
    """The digests of one solve's outcome (a Solution or the SolverError that stopped it)."""
    if isinstance(outcome, Exception):
        return {"error": f"{type(outcome).__name__}: {_digest(str(outcome).encode())}"}
    d = outcome.diagnostics
    out = {"A": _digest(np.ascontiguousarray(outcome.A).tobytes()),
           "valid": _digest(np.ascontiguousarray(outcome.valid).tobytes()),
           "counts": repr((d.n_invalid, d.n_stagnant, d.failed_rows, d.non_realisable_nodes,
                           d.dependent_nodes, d.diverged_nodes, d.newton_iterations,
                           d.newton_failures, d.max_courant))}
    if sc is not None and getattr(sc, "measurement", None) is not None:
        for representation in REPRESENTATIONS:
            scores = score(outcome, sc, representation)
            if scores is not None:
                out[f"score_{representation}"] = repr(sorted(
                    (k, v) for k, v in scores.scalars().items()
                    if k != "representation_description"))
    return out


def cases(quick: bool) -> Iterator[Case]:
    from orientflow.scenes.io import PACKAGED_SCENES, load_scene

    coarse = 4.0 if quick else 2.0
    packaged = sorted(PACKAGED_SCENES)[:1] if quick else sorted(PACKAGED_SCENES)
    laws = {"nadler": of.Nadler(), "linear_zeta": of.LinearZeta()}
    for name in packaged:
        sc = load_scene(name)
        for law_name, law in laws.items():
            for compiled in (False, True):
                yield (f"packaged {name} {law_name} compiled={compiled}",
                       lambda sc=sc, law=law, c=compiled: run_solve(
                           sc, law, on_failure="mask", compiled=c), sc)
    if quick:
        return
    for grain, width in SCENES:
        sc = scene(grain, width)
        for law_name, law_class in LAWS.items():
            law = law_class()
            for exact in (False, True):
                yield (f"hopper {grain} {width:g} {law_name} exact={exact}",
                       lambda sc=sc, law=law, e=exact: run_solve(
                           sc, law, on_failure="mask", exact_gradient=e), None)
    for grain, r_g in GRAINS.items():
        for diameter in (10.0, 15.0):
            sc = of.kinematic_silo(orifice_radius=diameter / 2, r_g=r_g)
            for law_name, law_class in LAWS.items():
                yield (f"silo {grain} {diameter:g} {law_name}",
                       lambda sc=sc, law=law_class: run_solve(sc, law(), on_failure="mask"),
                       None)
    sys.path.insert(0, str(Path(__file__).parent))
    import stress_matrix

    for case in stress_matrix.cases():
        sc, _, _ = stress_matrix.build(case)
        law = stress_matrix.law_of(case)
        for policy in ("raise", "mask"):
            for variant, options in (("", {}), ("/raw", {"gradient": None,
                                                         "stagnant_noise": 0.0})):
                yield (f"stress {case.name} {policy}{variant}",
                       lambda sc=sc, law=law, p=policy, o=options: run_solve(
                           sc, law, on_failure=p, **o), None)
    small = scene("rice", 10.0, coarse)
    from orientflow.laws.flow_type import FlowType
    from orientflow.laws.spline import Spline

    shipped_laws = {**laws, "flow_type": FlowType(), "spline": Spline()}
    for scheme_name in of.SCHEMES:
        for law_name, law in shipped_laws.items():
            for compiled in (False, True):
                yield (f"scheme {scheme_name} {law_name} compiled={compiled}",
                       lambda s=scheme_name, law=law, c=compiled: run_solve(
                           small, law, s, on_failure="mask", compiled=c), None)
        yield (f"scheme {scheme_name} substeps=3 max_courant=0.5",
               lambda s=scheme_name: run_solve(small, of.Nadler(), s, on_failure="mask",
                                               substeps=3, max_courant=0.5), None)
    yield ("scheme crank_nicolson_linear x_order=4",
           lambda: run_solve(small, of.Nadler(), "crank_nicolson_linear", {"x_order": 4},
                             on_failure="mask"), None)
    noisy = stress_matrix.noisy(scene("rice", 10.0), 0.0, 0.02)
    from orientflow.gradients import GRADIENT_ESTIMATORS

    for estimator in GRADIENT_ESTIMATORS:
        yield (f"gradient {estimator}",
               lambda g=estimator: run_solve(noisy, of.Nadler(), on_failure="mask", gradient=g),
               None)
    thesis = [scene(grain, width) for grain, width in SCENES]
    for law_name, law in laws.items():
        for compiled in (False, True):
            yield (f"batch thesis {law_name} compiled={compiled}",
                   lambda law=law, c=compiled: run_batch([(sc, law) for sc in thesis],
                                                         "semi_lagrangian", compiled=c,
                                                         on_failure="mask"), None)
    try:
        from orientflow.synthetic import generate
    except ImportError:  # before the generators left orientflow.scenes
        from orientflow.scenes import generate  # type: ignore[no-redef]

    yield ("analytic twin", lambda: _Arrays(generate.analytic_twin(of.Nadler(), refinement=1)),
           None)


@dataclasses.dataclass
class _Arrays:
    """Arrays of a generator (not a Solution): fingerprinted key by key."""

    arrays: dict[str, np.ndarray]


def fingerprint_any(outcome: Any, sc: Any) -> dict[str, str]:
    if isinstance(outcome, _Arrays):
        return {k: _digest(np.ascontiguousarray(v).tobytes())
                for k, v in sorted(outcome.arrays.items())}
    if isinstance(outcome, list):
        out: dict[str, str] = {}
        for k, entry in enumerate(outcome):
            out.update({f"{k}.{key}": v for key, v in fingerprint(entry, sc).items()})
        return out
    return fingerprint(outcome, sc)


def compare(old_path: str, new_path: str) -> int:
    """Print every case and key whose digest differs; returns the number of differences."""
    old, new = (json.loads(Path(p).read_text())["cases"] for p in (old_path, new_path))
    differences = 0
    for label in sorted(set(old) | set(new)):
        if label not in old or label not in new:
            print(f"only in {'new' if label in new else 'old'}: {label}")
            differences += 1
            continue
        for key in sorted(set(old[label]) | set(new[label])):
            if old[label].get(key) != new[label].get(key):
                print(f"{label} [{key}]: {old[label].get(key)} -> {new[label].get(key)}")
                differences += 1
    print(f"{len(set(old) & set(new))} cases compared, {differences} difference(s)")
    return differences


def _counts_and_scores(entry: dict[str, str]) -> tuple[tuple, dict[str, float]] | None:
    """``(n_invalid, dependent_nodes)`` and the T scores of a case's entry (None: no counts,
    e.g. a solve that raised)."""
    if "counts" not in entry:
        return None
    counts = ast.literal_eval(entry["counts"])
    scores: dict[str, float] = {}
    if "score_T" in entry:
        # nan and inf are not literals: scores of an unscored case read as NaN.
        text = re.sub(r"\b-?(nan|inf)\b", "None", entry["score_T"])
        scores = {k: float("nan") if v is None else v for k, v in ast.literal_eval(text)
                  if isinstance(v, (int, float)) or v is None}
    return (counts[0], counts[4]), scores


def table(old_path: str, new_path: str) -> str:
    """Markdown table of every case (and batch entry) whose counts differ: invalid and
    dependent nodes, E_A and Err, old -> new."""
    old, new = (json.loads(Path(p).read_text())["cases"] for p in (old_path, new_path))
    rows = []
    for label in sorted(set(old) & set(new)):
        for prefix in sorted({k[:-len("counts")] for k in new[label] if k.endswith("counts")}):
            before, after = (_counts_and_scores({k[len(prefix):]: v for k, v in case.items()
                                                 if k.startswith(prefix)})
                             for case in (old[label], new[label]))
            if before is None or after is None or before[0] == after[0]:
                continue
            cells = [f"{label}{' #' + prefix[:-1] if prefix else ''}",
                     f"{before[0][0]} -> {after[0][0]}", f"{before[0][1]} -> {after[0][1]}"]
            for key, scale in (("n_nodes", 1), ("e_a", 100.0), ("err", 1.0)):
                if key in before[1] and key in after[1]:
                    cells.append(f"{scale * before[1][key]:.4g} -> {scale * after[1][key]:.4g}")
                else:
                    cells.append("")
            rows.append("| " + " | ".join(cells) + " |")
    head = ["| case | invalid nodes | dependent nodes | scored nodes | E_A % (T) | Err (T) |",
            "|---|---|---|---|---|---|"]
    return "\n".join(head + rows + ["", f"{len(rows)} of {len(set(old) & set(new))} cases "
                                        "changed their counts"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default=str(OUT / "fingerprint.json"))
    parser.add_argument("--compare", nargs=2, metavar=("OLD", "NEW"),
                        help="list the differences between two fingerprint files")
    parser.add_argument("--table", nargs=2, metavar=("OLD", "NEW"),
                        help="the counts and scores that moved between two fingerprint files")
    parser.add_argument("--shard", default="1/1", metavar="K/N",
                        help="run only every N-th case, starting with the K-th (1-based), so "
                             "that N processes share the cases; --merge joins their files")
    parser.add_argument("--merge", nargs="+", metavar="PART",
                        help="join the files of the shards into --out")
    quick_argument(parser)
    args = parser.parse_args()
    if args.compare:
        sys.exit(1 if compare(*args.compare) else 0)
    if args.table:
        print(table(*args.table))
        return
    if args.merge:
        merged: dict[str, dict[str, str]] = {}
        for part in args.merge:
            merged.update(json.loads(Path(part).read_text())["cases"])
        Path(args.out).write_text(json.dumps({"cases": merged}, indent=1, sort_keys=True))
        print(f"{len(merged)} cases from {len(args.merge)} file(s) -> {args.out}")
        return
    shard, shards = (int(k) for k in args.shard.split("/"))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    results: dict[str, dict[str, str]] = {}
    for index, (label, run, sc) in enumerate(cases(args.quick)):
        if index % shards != shard - 1:
            continue
        try:
            outcome = run()
        except of.SolverError as error:
            outcome = error
        results[label] = fingerprint_any(outcome, sc)
        _write(out, results)  # after every case: a run stopped early keeps what it did
    _write(out, results)
    print(f"{len(results)} cases in {time.perf_counter() - started:.0f} s -> {out}")


def _write(out: Path, results: dict[str, dict[str, str]]) -> None:
    partial = out.with_name(out.name + ".partial")
    partial.write_text(json.dumps({"cases": results}, indent=1, sort_keys=True))
    partial.replace(out)


if __name__ == "__main__":
    main()
