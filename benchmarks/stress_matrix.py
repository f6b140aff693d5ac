"""Numerical stability stress matrix of every marching scheme (issue 6).

Scenes are varied one factor at a time around a base case (rice, 10 mm outlet, B = 2 mm,
no noise, thesis grid, thesis window, Nadler law), plus a few corners of the matrix:
outlet width 5..40 mm, B 0.5..10 mm, r_g -0.95..0.95, multiplicative noise on u and v
0..20 %, grid coarsening x1, x2, x4, windows on a stagnant corner and on the rows just above
the outlet, the linear-zeta law with its parameters at their bounds, and PIV-like velocity
noise (issue 9): additive Gaussian noise of 0.5, 1, 2 and 5 % of max |v| and multiplicative
noise of 1, 2, 5 and 10 % on u and v, v clipped where a scene would refuse it (below
``-UPWARD_FLOW_TOLERANCE max v``: noise-level upward flow).  Every scheme (and
``crank_nicolson_linear`` with the fourth-order x stencil, ``/x4``, and the default scheme on
the raw velocity, ``semi_lagrangian/raw``: no gradient smoothing, no below-noise stagnation;
``implicit_fsolve`` only
on the x4-coarsened grids, where it takes seconds rather than minutes) runs
with ``on_failure="raise"`` and ``"mask"``; each run reports whether it finished or the error
it raised, non-finite values (must be none), realisability (min eigenvalue, trace error) over
the valid nodes, the nodes the failure policy masked (non-realisable, downstream of a
failure), max Courant number, Newton iterations, and the error against the streamline
reference: of the scene itself where it is analytic, of the clean field where it is noisy.

Usage:

    taskset -c 0 .venv/bin/python benchmarks/stress_matrix.py [--quick] [--schemes NAME ...]

``--quick`` is the smoke mode: two cases on the x4-coarsened grid (``QUICK``).

Writes ``benchmarks/out/stress_matrix/{results.json, summary.md}`` and prints the summary.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np
from _common import OUT, machine, markdown_table, scene, stamp

import orientflow as of
from orientflow.reference import ReferenceError, reference_solution, solution_error
from orientflow.scenes.scene import UPWARD_FLOW_TOLERANCE


@dataclasses.dataclass(frozen=True)
class Case:
    name: str
    grain: str = "rice"
    r_g: float | None = None
    outlet_width: float = 10.0
    B: float = 2.0
    noise: float = 0.0
    additive: float = 0.0  # Gaussian noise on u and v, as a fraction of max |v|
    coarsening: float = 1.0
    window: str = "thesis"
    law: str = "nadler"


LAW_AT_BOUNDS = {
    "lz_lower": {k: p.lower for k, p in of.LinearZeta.parameters.items()},
    "lz_upper": {k: p.upper for k, p in of.LinearZeta.parameters.items()},
    "lz_lam_up_psi_low": {"lam_a": 5.0, "lam_b": 5.0, "psi_a": -5.0, "psi_b": -5.0,
                          "psi_c": -5.0},
    "lz_lam_low_psi_up": {"lam_a": -5.0, "lam_b": -5.0, "psi_a": 5.0, "psi_b": 5.0,
                          "psi_c": 5.0},
}


def cases() -> list[Case]:
    out = [Case("base")]
    out += [Case(f"outlet {w:g} mm", outlet_width=w) for w in (5.0, 20.0, 40.0)]
    out += [Case(f"B {b:g} mm", B=b) for b in (0.5, 5.0, 10.0)]
    out += [Case(f"r_g {r:+g}", r_g=r) for r in (-0.95, -0.475, 0.0, 0.95)]
    out += [Case(f"noise {n:.0%}", noise=n) for n in (0.05, 0.2)]
    out += [Case(f"additive noise {a:.1%}", additive=a) for a in (0.005, 0.01, 0.02, 0.05)]
    out += [Case(f"multiplicative noise {n:.0%}", noise=n) for n in (0.01, 0.02, 0.1)]
    out += [Case("corner: additive 2 %, lentil, lz_upper", grain="lentil", additive=0.02,
                 law="lz_upper"),
            Case("corner: additive 5 %, outlet 5 mm, x2", additive=0.05, outlet_width=5.0,
                 coarsening=2.0)]
    out += [Case(f"coarsen x{c:g}", coarsening=c) for c in (2.0, 4.0)]
    out += [Case("window stagnant corner", window="corner"),
            Case("window outlet rows", window="outlet")]
    out += [Case(f"law {name}", law=name) for name in LAW_AT_BOUNDS]
    out += [Case("corner: 5 mm, B 0.5, r_g +0.95", outlet_width=5.0, B=0.5, r_g=0.95),
            Case("corner: 40 mm, B 10, r_g -0.95", outlet_width=40.0, B=10.0, r_g=-0.95),
            Case("corner: noise 20 %, x4", noise=0.2, coarsening=4.0),
            Case("corner: 5 mm, B 0.5, noise 20 %, lz_upper", outlet_width=5.0, B=0.5,
                 noise=0.2, law="lz_upper")]
    return out


def noisy(sc: of.Scene, multiplicative: float = 0.0, additive: float = 0.0,
          seed: int = 20261212) -> of.Scene:
    """``sc`` with Gaussian velocity noise: ``u (1 + m e)`` (m multiplicative) and ``u + a
    max|v| e`` (a additive), the same for v, then v clipped just above
    ``-UPWARD_FLOW_TOLERANCE max v``, the noise-level upward flow a scene accepts."""
    rng = np.random.default_rng(seed)
    u, v = sc.u.copy(), sc.v.copy()
    if multiplicative:
        u = u * (1.0 + multiplicative * rng.standard_normal(sc.shape))
        v = v * (1.0 + multiplicative * rng.standard_normal(sc.shape))
    if additive:
        scale = additive * np.abs(sc.v).max()
        u = u + scale * rng.standard_normal(sc.shape)
        v = v + scale * rng.standard_normal(sc.shape)
    v = np.maximum(v, -0.999 * UPWARD_FLOW_TOLERANCE * v.max())
    tag = (f"-noise{multiplicative:g}" if multiplicative else "") + (
        f"-additive{additive:g}" if additive else "")
    return dataclasses.replace(sc, u=u, v=v, grad_exact=None, name=sc.name + tag,
                               provenance={**sc.provenance, "noise": multiplicative,
                                           "additive_noise": additive})


def build(case: Case) -> tuple[of.Scene, np.ndarray, of.Scene]:
    """The case's scene, its scoring window mask, and the clean analytic scene."""
    options = {"B": case.B}
    if case.r_g is not None:
        options["r_g"] = case.r_g
    clean = sc = scene(case.grain, case.outlet_width, case.coarsening, **options)
    if case.noise or case.additive:
        sc = noisy(sc, case.noise, case.additive)
    ny, nx = sc.shape
    mask = np.zeros((ny, nx), bool)
    if case.window == "thesis":
        from _common import physical_window

        mask = physical_window(sc)
    elif case.window == "corner":
        mask[-max(ny // 4, 3):, : max(nx // 4, 3)] = True  # bottom-left: slow, near stagnant
    elif case.window == "outlet":
        mask[-6:, :] = True
    return sc, mask, clean


def law_of(case: Case) -> of.Law:
    if case.law == "nadler":
        return of.Nadler()
    return of.LinearZeta(**LAW_AT_BOUNDS[case.law])


def run(sc: of.Scene, law: of.Law, label: str, policy: str, mask, reference,
        closure: str = "quadratic") -> dict:
    """One solve of the scheme ``label`` (a SCHEMES name, or ``name/x4`` for x_order=4)."""
    row = {"scheme": label, "on_failure": policy}
    scheme, _, variant = label.partition("/")
    settings = {"x4": {"x_order": 4}}.get(variant, {})  # the scheme's
    # The raw velocity: no gradient smoothing, no below-noise stagnation.
    options = {"raw": {"gradient": None, "stagnant_noise": 0.0}}.get(variant, {})
    start = time.perf_counter()
    try:
        solution = of.solve(sc, law, of.schemes.make_scheme(scheme, **settings),
                            on_failure=policy, closure=closure, **options)
    except of.SolverError as error:
        row.update(status="SolverError", message=str(error))
        return row
    except Exception as error:  # noqa: BLE001 - an unclear error is what this matrix hunts
        row.update(status=f"UNCLEAR {type(error).__name__}", message=str(error))
        return row
    d = solution.diagnostics
    finite = np.isfinite(solution.A).all(axis=(-2, -1))
    row.update(status="masked" if d.failed_rows else "ok",
               seconds=time.perf_counter() - start, non_finite=int((~finite).sum()),
               min_eigenvalue=d.realisability.min_eigenvalue if d.realisability else None,
               max_trace_error=d.realisability.max_trace_error if d.realisability else None,
               n_non_realisable=d.realisability.n_failing if d.realisability else None,
               max_courant=d.max_courant, newton_iterations=d.newton_iterations,
               newton_iterations_max=d.newton_iterations_max, newton_failures=d.newton_failures,
               failed_rows=len(d.failed_rows), n_invalid=d.n_invalid,
               non_realisable_nodes=d.non_realisable_nodes, dependent_nodes=d.dependent_nodes,
               n_masked=d.n_masked,
               window_valid=float((solution.valid & mask).sum() / max(mask.sum(), 1)))
    if reference is not None:
        try:
            error = solution_error(solution.A, solution.valid, reference, mask)
            row.update(mean_error=error.mean_frobenius, max_error=error.max_frobenius)
        except ReferenceError:
            pass
    return row


# --quick: a noisy field and a law at its bounds (each scheme twice); implicit_fsolve on the
# noisy field only: at the law's bounds its root search took 1121 iterations in one step,
# about 2.7 s of the quick run's 10 s of CPU.
QUICK = ("additive noise 2.0%", "law lz_lower")
QUICK_FSOLVE = ("additive noise 2.0%",)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default=str(OUT / "stress_matrix"))
    parser.add_argument("--quick", action="store_true",
                        help=f"smoke mode: cases {QUICK} on the x4-coarsened grid")
    parser.add_argument("--schemes", nargs="+", help="only these schemes (labels)")
    parser.add_argument("--cases", nargs="+", help="only these cases (names)")
    parser.add_argument("--closure", default="quadratic",
                        help="the closure of every solve (SolveOptions.closure); another "
                             "than quadratic has no streamline reference (it is the "
                             "quadratic model's), so the error columns stay empty")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results = []
    started = time.perf_counter()
    all_cases = cases()
    if args.quick:
        all_cases = [dataclasses.replace(c, coarsening=4.0) for c in all_cases
                     if c.name in QUICK]
    if args.cases:
        all_cases = [c for c in all_cases if c.name in args.cases]
    for k, case in enumerate(all_cases, 1):
        sc, mask, clean = build(case)
        law = law_of(case)
        # Noisy scenes are scored against the clean field's reference.
        reference = (reference_solution(clean, law, nodes=mask, cache_dir=OUT / "reference")
                     if args.closure == "quadratic" else None)
        schemes = [s for s in of.SCHEMES if s != "implicit_fsolve" or (
            case.coarsening >= 4 and (not args.quick or case.name in QUICK_FSOLVE))]
        if "crank_nicolson_linear" in of.SCHEMES:
            schemes.append("crank_nicolson_linear/x4")
        schemes.append("semi_lagrangian/raw")
        if args.schemes:
            schemes = [s for s in schemes if s in args.schemes]
        for scheme_name in schemes:
            for policy in ("raise", "mask"):
                row = {"case": case.name, **run(sc, law, scheme_name, policy, mask, reference,
                                                args.closure)}
                if reference is not None:
                    row["reference_nodes"] = int(reference.computed.sum())
                    row["reference_excluded_stagnant"] = int(reference.excluded_stagnant.sum())
                    row["reference_excluded_slow_path"] = int(
                        reference.excluded_streamline.sum())
                    row["reference_failed"] = int(reference.excluded_failed.sum())
                results.append(row)
        print(f"[{k:2d}/{len(all_cases)} {time.perf_counter() - started:5.0f}s] {case.name}",
              file=sys.stderr, flush=True)
    (out / "results.json").write_text(json.dumps(results, indent=1, default=float))
    summary = summarise(results, args)
    (out / "summary.md").write_text(summary)
    print(summary)


def _fmt(value, spec: str) -> str:
    return "" if value is None else format(value, spec)


def summarise(results: list[dict], args=None) -> str:
    options = "".join([" --quick" if args is not None and args.quick else "",
                       f" --schemes {' '.join(args.schemes)}" if args is not None
                       and args.schemes else "",
                       f" --cases {' '.join(repr(c) for c in args.cases)}"
                       if args is not None and getattr(args, "cases", None) else "",
                       f" --closure {args.closure}" if args is not None
                       and getattr(args, "closure", "quadratic") != "quadratic" else ""])
    lines = [f"Command: `taskset -c 0 .venv/bin/python benchmarks/stress_matrix.py{options}`  ",
             f"Machine: {machine()}  ", f"Date: {stamp()}", ""]
    non_finite = sum(r.get("non_finite", 0) for r in results)
    unclear = [r for r in results if r["status"].startswith("UNCLEAR")]
    lines.append(f"{len(results)} runs; non-finite values returned: {non_finite}; "
                 f"unclear errors (not SolverError): {len(unclear)}.")
    lines.append("")
    per_scheme = []
    for scheme_name in dict.fromkeys(r["scheme"] for r in results):
        raised = [r for r in results if r["scheme"] == scheme_name and r["on_failure"] == "raise"]
        masked = [r for r in results if r["scheme"] == scheme_name and r["on_failure"] == "mask"]
        finished = [r for r in raised if r["status"] == "ok"]
        bad = [r for r in masked if (r.get("min_eigenvalue") or 0.0) < -1e-8]
        solved = [r for r in masked if "max_courant" in r]
        flagged = [r for r in solved if r.get("non_realisable_nodes")]
        per_scheme.append([scheme_name, len(raised), len(finished), len(raised) - len(finished),
                           sum(r.get("non_finite", 0) for r in masked), len(bad),
                           len(flagged),
                           max((r.get("non_realisable_nodes") or 0) for r in solved),
                           _fmt(min(r["window_valid"] for r in solved), ".3f"),
                           _fmt(max(r["max_trace_error"] for r in solved), ".1e"),
                           _fmt(max(r["max_courant"] for r in solved), ".3g"),
                           max(r["newton_iterations_max"] for r in solved)])
    lines.append(markdown_table(["scheme", "cases", "finished (raise)", "stopped (raise)",
                                 "non-finite (mask)", "cases with a non-realisable valid node "
                                 "(mask)", "cases with masked non-realisable nodes (mask)",
                                 "most masked non-realisable nodes", "lowest valid share of "
                                 "window (mask)", "max trace error", "max Courant",
                                 "most iterations in one step"], per_scheme))
    for label in ("semi_lagrangian", "semi_lagrangian/raw"):
        default = [r for r in results if r["scheme"] == label]
        if not default:
            continue
        solved = [r for r in default if "max_courant" in r]
        flagged = sorted({r["case"] for r in solved if r.get("non_realisable_nodes")})
        lines += ["", f"Default scheme `{label}`: {len(default)} runs, "
                  f"{sum(r['status'] != 'ok' and r['on_failure'] == 'raise' for r in default)} "
                  "stopped under raise, "
                  f"{sum(r.get('non_finite', 0) for r in solved)} non-finite values, "
                  f"{sum(r.get('n_non_realisable') or 0 for r in solved)} non-realisable valid "
                  "nodes; it produced non-realisable tensors (masked or raised) only in: "
                  f"{', '.join(flagged) or 'no case'}."]
    lines += ["", "Compact matrix: `ok` or `stop rN` (on_failure='raise' stopped stepping into "
              "row N), then the mean error against the reference (of the clean field for the "
              "noisy cases), `nr K` when the mask run masked K non-realisable nodes, and "
              "`min eig` if a valid node of the returned field has a negative eigenvalue:", ""]
    labels = list(dict.fromkeys(r["scheme"] for r in results))
    compact = []
    for case in dict.fromkeys(r["case"] for r in results):
        cells = []
        for label in labels:
            raised = by_key_get(results, case, label, "raise")
            masked = by_key_get(results, case, label, "mask")
            if raised is None:
                cells.append("")
                continue
            cell = "ok" if raised["status"] == "ok" else _stop_row(raised)
            if masked is not None and masked.get("mean_error") is not None:
                cell += f" {masked['mean_error']:.1e}"
            if masked is not None and masked.get("non_realisable_nodes"):
                cell += f", nr {masked['non_realisable_nodes']}"
            if masked is not None and (masked.get("min_eigenvalue") or 0.0) < -1e-8:
                cell += f", min eig {masked['min_eigenvalue']:.2g}"
            cells.append(cell)
        compact.append([case, *cells])
    lines.append(markdown_table(["case", *labels], compact))
    lines += ["", "Full table:", ""]
    header = ["case", "scheme", "raise", "mask: rows masked", "non-realisable (masked)",
              "dependent (masked)", "window valid", "min eig", "max tr err",
              "max Courant", "Newton it (max)", "mean err", "max err"]
    table = []
    by_key = {(r["case"], r["scheme"], r["on_failure"]): r for r in results}
    for case in dict.fromkeys(r["case"] for r in results):
        for scheme_name in dict.fromkeys(r["scheme"] for r in results if r["case"] == case):
            raised = by_key[case, scheme_name, "raise"]
            masked = by_key[case, scheme_name, "mask"]
            raise_cell = ("ok" if raised["status"] == "ok" else
                          raised["status"] if raised["status"].startswith("UNCLEAR") else
                          "stops: " + _short(raised.get("message", "")))
            mask_cell = (masked["status"] if "failed_rows" not in masked else
                         str(masked["failed_rows"]))
            table.append([case, scheme_name, raise_cell, mask_cell,
                          masked.get("non_realisable_nodes", ""),
                          masked.get("dependent_nodes", ""),
                          _fmt(masked.get("window_valid"), ".3f"),
                          _fmt(masked.get("min_eigenvalue"), ".3g"),
                          _fmt(masked.get("max_trace_error"), ".1e"),
                          _fmt(masked.get("max_courant"), ".3g"),
                          f"{masked.get('newton_iterations', '')} "
                          f"({masked.get('newton_iterations_max', '')})",
                          _fmt(masked.get("mean_error"), ".2e"),
                          _fmt(masked.get("max_error"), ".2e")])
    lines.append(markdown_table(header, table))
    coverage = {r["case"]: r for r in results if "reference_nodes" in r}
    lines += ["", "Reference coverage of each scoring window (nodes with a reference / excluded "
              "because stagnant / because their streamline crosses slow flow or leaves the "
              "grid / failed): " + "; ".join(
                  f"{case} {r['reference_nodes']}/{r['reference_excluded_stagnant']}/"
                  f"{r['reference_excluded_slow_path']}/{r['reference_failed']}"
                  for case, r in coverage.items()) + "."]
    if unclear:
        lines += ["", "Unclear errors:", ""]
        lines += [f"- {r['case']}, {r['scheme']}, {r['on_failure']}: {r['status']}: "
                  f"{r['message'][:200]}" for r in unclear]
    return "\n".join(lines) + "\n"


def by_key_get(results: list[dict], case: str, scheme: str, policy: str) -> dict | None:
    for r in results:
        if r["case"] == case and r["scheme"] == scheme and r["on_failure"] == policy:
            return r
    return None


def _stop_row(row: dict) -> str:
    if row["status"].startswith("UNCLEAR"):
        return row["status"]
    message = row.get("message", "")
    if " to row " in message:
        return "stop r" + message.split(" to row ")[1].split(" ")[0]
    return "stop"


def _short(message: str) -> str:
    """The part of a SolverError message that says where and what."""
    where = message.split(" of scene ")[0].replace("failed stepping from ", "")
    what = message.split(": ", 1)[1].split(";")[0] if ": " in message else message
    return f"{where.split(' ', 2)[-1]}: {what}"[:110]


if __name__ == "__main__":
    main()
