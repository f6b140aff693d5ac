"""Noise ladder (issue 9): every scheme and gradient estimator on noisy velocity fields.

For the analytic rice and lentil hoppers with a 10 mm outlet on the thesis grid, PIV-like
noise (:func:`orientflow.gradients.piv_noise`) is added to ``u, v``: additive 0, 0.25, 0.5,
1, 2, 5 % of max |v|, and multiplicative 1, 2, 5, 10 % (seed 1).  Every scheme of
``orientflow.SCHEMES`` (with its options from ``conf/scheme/`` where it has one;
``implicit_fsolve`` only once, on rice at 1 % additive noise, because it takes minutes) is
solved with every gradient estimator (``conf/gradient/``, plus ``auto`` without the
divergence-free projection)
under the app's solve options (``conf/config.yaml``, Nadler law), and compared with the
streamline reference of the CLEAN field (:func:`orientflow.reference.reference_solution`)
over the physical thesis window: mean and max ``|A - A_ref|_F`` over the window's valid
nodes, valid nodes with a non-realisable A (whole grid), the valid fraction of the window,
and the time of the estimator (once per scene) and of the march.  Then the thesis-size
rice hopper is written as scene files (clean, 0.5, 1, 2 % additive noise, and 1 % with
negative v in the dead corners) and solved by the ``orientflow`` command itself
(``scene=file``).

Usage (progress on stderr):

    nice .venv/bin/python benchmarks/noise_ladder.py            # full: writes the docs
    .venv/bin/python benchmarks/noise_ladder.py --quick         # CI smoke (coarse grid)

Writes ``benchmarks/out/noise_ladder[_quick]/{results.json, summary.md, noise_ladder.png}``;
the full run also writes ``docs/figures/noise_ladder.png`` and the section between the
noise-ladder markers of ``docs/benchmarks.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import hydra
import numpy as np
from _common import OUT, machine, markdown_table, physical_window, scene, stamp
from omegaconf import OmegaConf

import orientflow as of
from orientflow.gradients import add_velocity_noise
from orientflow.kinematics import kinematics_of
from orientflow.reference import ReferenceError, reference_solution, solution_error

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
MARK_START = "<!-- noise_ladder:start -->"
MARK_END = "<!-- noise_ladder:end -->"
ADDITIVE = [0.0, 0.0025, 0.005, 0.01, 0.02, 0.05]
MULTIPLICATIVE = [0.01, 0.02, 0.05, 0.1]
SEED = 1
FSOLVE_ONCE = ("rice", "additive", 0.01)


def conf_dir() -> Path:
    """The app's config tree (``conf/`` of the checkout)."""
    for candidate in (ROOT / "conf", ROOT / "orientflow" / "conf"):
        if (candidate / "config.yaml").exists():
            return candidate
    raise SystemExit("noise_ladder: cannot find conf/config.yaml")


def load_group(group: str) -> dict[str, object]:
    """Every option of a config group, instantiated from its YAML."""
    return {path.stem: hydra.utils.instantiate(OmegaConf.load(path), _convert_="all")
            for path in sorted((conf_dir() / group).glob("*.yaml"))}


def app_solve_options() -> tuple[dict, str, str]:
    """``cfg.solve`` of the app, and its default scheme and gradient estimator."""
    cfg = OmegaConf.load(conf_dir() / "config.yaml")
    options = OmegaConf.to_container(cfg.solve, resolve=True)
    defaults = {k: v for entry in cfg.defaults if isinstance(entry, dict) or
                OmegaConf.is_dict(entry) for k, v in dict(entry).items()}
    return options, str(defaults.get("scheme")), str(defaults.get("gradient"))


def ladder(quick: bool) -> list[tuple[str, float]]:
    if quick:
        return [("additive", 0.0), ("additive", 0.01)]
    return [("additive", a) for a in ADDITIVE] + [("multiplicative", m) for m in MULTIPLICATIVE]


def noisy(clean: of.Scene, kind: str, level: float) -> of.Scene:
    if level == 0.0:
        return clean
    if kind == "additive":
        return add_velocity_noise(clean, absolute=level, seed=SEED)
    return add_velocity_noise(clean, absolute=0.0, multiplicative=level, seed=SEED)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true",
                        help="tiny smoke run: rice on the grid coarsened x2, 2 noise levels, "
                             "2 schemes, 2 estimators; does not touch docs/")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    out = Path(args.out or OUT / ("noise_ladder_quick" if args.quick else "noise_ladder"))
    out.mkdir(parents=True, exist_ok=True)

    solve_options, default_scheme, default_gradient = app_solve_options()
    configured = load_group("scheme")
    schemes = {name: configured.get(name) or cls() for name, cls in of.SCHEMES.items()}
    estimators = load_group("gradient")
    estimators["auto-no_div_free"] = type(estimators["auto"])(divergence_free=False)
    grains = ["rice", "lentil"]
    coarsening = 1.0
    if args.quick:
        grains, coarsening = ["rice"], 2.0
        schemes = {k: schemes[k] for k in (default_scheme, "implicit")}
        estimators = {k: estimators[k] for k in (default_gradient, "finite_difference")}
    law = of.Nadler()
    results = []
    started = time.perf_counter()
    steps = ladder(args.quick)
    for grain in grains:
        clean = scene(grain, 10.0, coarsening)
        window = physical_window(clean)
        reference = reference_solution(clean, law, nodes=window, cache_dir=OUT / "reference",
                                       v_min=solve_options["v_min"])
        print(f"[{time.perf_counter() - started:6.0f}s] {grain}: {reference.summary()}",
              file=sys.stderr, flush=True)
        for kind, level in steps:
            sc = noisy(clean, kind, level)
            for est_name, estimator in estimators.items():
                start = time.perf_counter()
                kinematics = kinematics_of(sc, gradient=estimator)
                estimate_s = time.perf_counter() - start
                for scheme_name, scheme in schemes.items():
                    if scheme_name == "implicit_fsolve" and (
                            (grain, kind, level) != FSOLVE_ONCE or est_name != default_gradient):
                        continue
                    row = {"grain": grain, "kind": kind, "level": level,
                           "estimator": est_name, "scheme": scheme_name,
                           "estimate_s": estimate_s,
                           "noise_estimate": sc.velocity_noise / max(
                               float(np.hypot(clean.u, clean.v).max()), 1e-300),
                           "gradient": dict(kinematics.settings)}
                    start = time.perf_counter()
                    try:
                        solution = of.solve(sc, law, scheme, gradient=estimator, **solve_options)
                    except of.SolverError as error:
                        row.update(status="SolverError", message=str(error))
                        results.append(row)
                        continue
                    row["solve_s"] = time.perf_counter() - start
                    d = solution.diagnostics
                    valid_window = solution.valid & window
                    row.update(status="ok", n_non_realisable=d.realisability.n_failing,
                               min_eigenvalue=d.realisability.min_eigenvalue,
                               valid_fraction=float(valid_window.sum() / window.sum()),
                               n_stagnant=d.n_stagnant, n_invalid=d.n_invalid,
                               non_finite=int((~np.isfinite(solution.A)).any(axis=(-2, -1))
                                              .sum()))
                    try:
                        error = solution_error(solution.A, solution.valid, reference, window)
                        row.update(mean_error=error.mean_frobenius,
                                   max_error=error.max_frobenius, n_compared=error.n_nodes)
                    except ReferenceError:
                        row.update(mean_error=None, max_error=None, n_compared=0)
                    results.append(row)
            print(f"[{time.perf_counter() - started:6.0f}s] {grain} {kind} {level:g}",
                  file=sys.stderr, flush=True)
    (out / "results.json").write_text(json.dumps(results, indent=1, default=float))
    demo = app_demo(out / "app", args.quick, started)
    (out / "app_demo.json").write_text(json.dumps(demo, indent=1, default=float))
    figure = out / "noise_ladder.png"
    plot(results, figure, default_scheme, default_gradient)
    summary = summarise(results, args.quick, default_scheme, default_gradient)
    summary += "\n" + summarise_demo(demo)
    (out / "summary.md").write_text(summary)
    if not args.quick:
        (DOCS / "figures").mkdir(parents=True, exist_ok=True)
        plot(results, DOCS / "figures" / "noise_ladder.png", default_scheme, default_gradient)
        write_docs(summary)
    print(summary)


APP_LEVELS = [0.0, 0.005, 0.01, 0.02]
APP_SEEDS = [1, 2, 3]
APP_TARGETS = {0.0: 1e-3, 0.005: 1e-2, 0.01: 2e-2, 0.02: 4e-2}


def negative_corners(clean: of.Scene, level: float, seed: int) -> of.Scene:
    """The noisy field with its dead corners (clean v below the noise) made negative:
    ``v = -|noise|``, down to 3 standard deviations, as PIV gives around zero."""
    noisy = add_velocity_noise(clean, absolute=level, seed=seed)
    sigma = level * float(np.hypot(clean.u, clean.v).max())
    v = noisy.v.copy()
    corners = np.zeros(clean.shape, bool)
    corners[-25:, :12] = corners[-25:, -12:] = True
    dead = corners & (clean.v < sigma)
    v[dead] = -np.minimum(np.abs(v[dead] - clean.v[dead]), 3 * sigma)
    return of.Scene(x=noisy.x, y=noisy.y, u=noisy.u, v=v, r_g=noisy.r_g,
                    A_inlet=noisy.A_inlet, name=f"{noisy.name}_negative_corners",
                    window=noisy.window, provenance={**noisy.provenance,
                                                     "negative_corners": True})


def app_demo(directory: Path, quick: bool, started: float) -> list[dict]:
    """The thesis-size rice hopper as scene files, solved by the ``orientflow`` command.

    ``orientflow scene=file scene.names=[FILE] output=full`` (the app's defaults), error
    against the clean streamline reference over
    the thesis window, read back from ``result.h5``.
    """
    import subprocess

    from orientflow import artifacts

    directory.mkdir(parents=True, exist_ok=True)
    clean = of.kinematic_hopper(name="hopper_clean")
    window = physical_window(clean)
    reference = reference_solution(clean, of.Nadler(), nodes=window,
                                   cache_dir=OUT / "reference")
    seeds = APP_SEEDS[:1] if quick else APP_SEEDS
    cases = [("clean", 0.0, clean)]
    cases += [(f"additive {100 * a:g} %, seed {seed}", a,
               add_velocity_noise(clean, absolute=a, seed=seed, name=f"hopper_noise{a:g}_{seed}"))
              for a in (APP_LEVELS[1:2] if quick else APP_LEVELS[1:]) for seed in seeds]
    cases.append(("additive 1 %, negative v in the corners", 0.01,
                  negative_corners(clean, 0.01, SEED + 1)))
    if quick:  # one command-line run shows the path works (tests/test_noisy_velocity_app.py
        cases = cases[1:2]  # checks the clean and corner cases through the app)
    rows = []
    for label, level, sc in cases:
        path = directory / f"{sc.name}.h5"
        of.save_scene(sc, path)
        run_dir = directory / f"run_{sc.name}"
        command = [sys.executable, "-m", "orientflow", "scene=file",
                   f"scene.names=[{path}]", "output=full",
                   "output.plots=[]", f"hydra.run.dir={run_dir}"]
        start = time.perf_counter()
        done = subprocess.run(command, capture_output=True, text=True)
        row = {"case": label, "level": level, "command": " ".join(command[1:]),
               "wall_s": time.perf_counter() - start, "exit": done.returncode}
        if done.returncode == 0:
            record = artifacts.read_summary(run_dir / artifacts.RESULT_NAME)["scenes"][0]
            arrays = artifacts.read_arrays(run_dir / artifacts.RESULT_NAME, sc.name)
            error = solution_error(arrays["A"], arrays["valid"], reference, window)
            d = record["diagnostics"]
            row.update(mean_error=error.mean_frobenius, max_error=error.max_frobenius,
                       n_non_realisable=d["n_non_realisable"],
                       valid_fraction=float((arrays["valid"] & window).sum() / window.sum()),
                       noise_fraction=d["velocity_noise_fraction"],
                       gradient=d.get("gradient_chosen"), sigma=d.get("gradient_sigma_nodes"),
                       target=APP_TARGETS.get(level) if "negative" not in label else None,
                       min_v=float(sc.v.min()))
        else:
            row["stderr"] = done.stderr.strip().splitlines()[-1:] if done.stderr else []
        rows.append(row)
        print(f"[{time.perf_counter() - started:6.0f}s] app: {label}", file=sys.stderr,
              flush=True)
    return rows


def summarise_demo(rows: list[dict]) -> str:
    lines = ["### Through the app: thesis-size rice hopper as scene files", "",
             "`orientflow scene=file scene.names=[FILE] output=full` (the app's defaults: "
             "scheme and gradient as above), each FILE the clean analytic hopper (78 x 119, "
             "1.712 mm, 10 mm outlet, B 2 mm) with additive PIV-like noise (three seeds "
             "per level); error against the clean streamline reference over the thesis window "
             "(3286 nodes).", ""]
    table = []
    for r in rows:
        if r["exit"] != 0:
            table.append([r["case"], f"exit {r['exit']}: {r.get('stderr')}", "", "", "", "",
                          ""])
            continue
        target = r.get("target")
        table.append([r["case"], f"{r['noise_fraction']:.2g}",
                      f"{r['gradient']} {r['sigma']:.2f}" if r["sigma"] else r["gradient"],
                      f"{r['mean_error']:.2e}" + (f" (target {target:g})" if target else ""),
                      f"{r['max_error']:.2e}", r["n_non_realisable"],
                      f"{r['valid_fraction']:.3f}"])
    lines.append(markdown_table(["field", "estimated noise", "auto chose (sigma, nodes)",
                                 "mean error", "max error", "non-realisable", "valid (window)"],
                                table))
    per_level = []
    for level in dict.fromkeys(r["level"] for r in rows if "seed" in r["case"]):
        errors = [r["mean_error"] for r in rows if r["level"] == level and "seed" in r["case"]
                  and r.get("mean_error") is not None]
        if errors:
            per_level.append(f"{100 * level:g} %: {np.mean(errors):.2e} (worst seed "
                             f"{max(errors):.2e}, target {APP_TARGETS[level]:g})")
    if per_level:
        lines += ["", "Mean error averaged over the seeds: " + "; ".join(per_level) + "."]
    return "\n".join(lines) + "\n"


def _fmt(value, spec: str = ".2e") -> str:
    return "-" if value is None else format(value, spec)


def _level_label(kind: str, level: float) -> str:
    return f"{'+' if kind == 'additive' else 'x'}{100 * level:g} %"


def summarise(results: list[dict], quick: bool, default_scheme: str,
              default_gradient: str) -> str:
    command = ("`.venv/bin/python benchmarks/noise_ladder.py --quick`" if quick else
               "`nice .venv/bin/python benchmarks/noise_ladder.py`")
    lines = [f"Command: {command}  ", f"Machine: {machine()}  ", f"Date: {stamp()}", "",
             f"Defaults (conf/): scheme `{default_scheme}`, gradient `{default_gradient}`. "
             "Error: mean / max `|A - A_ref|_F` against the clean-field streamline reference "
             "over the valid nodes of the physical thesis window; `+` additive noise as a "
             "fraction of max |v|, `x` multiplicative; `nr` valid nodes with a "
             "non-realisable A (whole grid); `valid` the valid fraction of the window.", ""]
    levels = list(dict.fromkeys((r["kind"], r["level"]) for r in results))
    header = ["scheme", "gradient"] + [_level_label(*lv) for lv in levels]
    for grain in dict.fromkeys(r["grain"] for r in results):
        rows_of = [r for r in results if r["grain"] == grain]
        estimates = {(r["kind"], r["level"]): r for r in rows_of}
        lines.append(f"### {grain} 10 mm: mean error (max error; nr; valid)")
        lines.append("")
        lines.append("Estimated noise level (fraction of max |v|): " + ", ".join(
            f"{_level_label(*lv)}: {estimates[lv]['noise_estimate']:.2g}" for lv in levels))
        lines.append("")
        table = []
        pairs = list(dict.fromkeys((r["scheme"], r["estimator"]) for r in rows_of))
        for scheme_name, est in pairs:
            cells = []
            for lv in levels:
                match = [r for r in rows_of if (r["kind"], r["level"]) == lv
                         and r["scheme"] == scheme_name and r["estimator"] == est]
                if not match:
                    cells.append("")
                    continue
                r = match[0]
                if r["status"] != "ok":
                    cells.append(r["status"])
                    continue
                cells.append(f"{_fmt(r['mean_error'])} ({_fmt(r['max_error'], '.1e')}; "
                             f"{r['n_non_realisable']}; {r['valid_fraction']:.3f})")
            bold = "**" if (scheme_name, est) == (default_scheme, default_gradient) else ""
            table.append([f"{bold}{scheme_name}{bold}", f"{bold}{est}{bold}", *cells])
        lines.append(markdown_table(header, table))
        lines.append("")
    times = [r for r in results if r.get("solve_s") is not None]
    if times:
        lines.append("Median time per solve (s), march only, by scheme: " + ", ".join(
            f"{s} {np.median([r['solve_s'] for r in times if r['scheme'] == s]):.3g}"
            for s in dict.fromkeys(r["scheme"] for r in times)) + ".  Estimator time per "
            "scene (s), median: " + ", ".join(
            f"{e} {np.median([r['estimate_s'] for r in times if r['estimator'] == e]):.3g}"
            for e in dict.fromkeys(r["estimator"] for r in times)) + ".")
        lines.append("")
    fsolve = [r for r in results if r["scheme"] == "implicit_fsolve"]
    if fsolve:
        lines.append("`implicit_fsolve` ran once (rice, +1 %, default estimator): it is the "
                     "thesis's baseline and takes minutes per solve.")
    return "\n".join(lines) + "\n"


def plot(results: list[dict], path: Path, default_scheme: str, default_gradient: str) -> None:
    """Mean error against noise level: per grain and noise kind, one line per estimator
    (default scheme) and one per scheme (default estimator)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grains = list(dict.fromkeys(r["grain"] for r in results))
    kinds = list(dict.fromkeys(r["kind"] for r in results))
    fig, axes = plt.subplots(2 * len(grains), len(kinds), squeeze=False,
                             figsize=(5.5 * len(kinds), 3.6 * 2 * len(grains)))
    for g, grain in enumerate(grains):
        for k, kind in enumerate(kinds):
            for panel, (fixed_key, fixed, line_key) in enumerate(
                    (("scheme", default_scheme, "estimator"),
                     ("estimator", default_gradient, "scheme"))):
                ax = axes[2 * g + panel, k]
                chosen = [r for r in results if r["grain"] == grain and r[fixed_key] == fixed
                          and r.get("mean_error") is not None
                          and (r["kind"] == kind or r["level"] == 0.0)]
                for name in dict.fromkeys(r[line_key] for r in chosen):
                    pts = sorted((r["level"], r["mean_error"]) for r in chosen
                                 if r[line_key] == name)
                    if len(pts) < 2:
                        continue
                    x = [max(p[0], 1e-4) * 100 for p in pts]
                    ax.loglog(x, [p[1] for p in pts], "o-", ms=3,
                              lw=2.2 if name in (default_scheme, default_gradient) else 1.0,
                              label=name)
                ax.set_title(f"{grain} 10 mm, {kind} noise, {fixed_key} {fixed}", fontsize=9)
                ax.set_xlabel("noise, % (0 plotted at 0.01 %)")
                ax.set_ylabel("mean |A - A_ref|_F")
                ax.grid(True, which="both", alpha=0.3)
                ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def write_docs(summary: str) -> None:
    """Replace the noise-ladder section of docs/benchmarks.md (appended if missing)."""
    path = DOCS / "benchmarks.md"
    text = path.read_text()
    block = (f"{MARK_START}\n{summary}\n![noise ladder](figures/noise_ladder.png)\n"
             f"{MARK_END}")
    if MARK_START in text and MARK_END in text:
        head, rest = text.split(MARK_START, 1)
        text = head + block + rest.split(MARK_END, 1)[1]
    else:
        text = text.rstrip("\n") + "\n\n## Noise ladder (issue 9)\n\n" + block + "\n"
    path.write_text(text)


if __name__ == "__main__":
    main()
