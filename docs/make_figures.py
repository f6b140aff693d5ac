"""Regenerate the screenshots in docs/figures/ from real runs: ``bash tasks.sh figures``.

Runs, in a scratch directory (about a minute on 2 cores):

1. one lentil run with every figure (angles, glyphs, errors) -> ``run_*.png``;
2. a sweep ``-m scene=rice_10mm,lentil_10mm law=linear_zeta law.lam_a=0.1,0.5,1.0,1.5``
   -> ``compare.png`` (``--figure``), ``sweep_e_a_lam_a.png`` (``--plot e_a:law.lam_a``)
   and ``report.png`` (the ``--html`` report rendered by headless chromium, when
   installed: ``apt-get install chromium``; otherwise the report is kept as HTML only);
3. a scheme sweep -> ``sweep_solve_s_scheme.png`` (``--plot solve_s:scheme``);
4. two short fits ``-m optimizer=nelder_mead,cma optimizer.budget=40`` ->
   ``convergence.png``.

The scenes are the packaged SYNTHETIC ones; the figures show what orientflow draws, not
results about real grains.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def orientflow(args: list[str], cwd: Path) -> None:
    print("+ orientflow " + " ".join(args), flush=True)
    subprocess.run([str(BIN / "orientflow"), *args], cwd=cwd, check=True,
                   stdout=subprocess.DEVNULL)


def compare(args: list[str], cwd: Path) -> None:
    print("+ orientflow-compare " + " ".join(args), flush=True)
    subprocess.run([str(BIN / "orientflow-compare"), *args], cwd=cwd, check=True,
                   stdout=subprocess.DEVNULL)


def chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        if shutil.which(name):
            return shutil.which(name)
    return None


def render_html(page: Path, png: Path, width: int = 1300, height: int = 4000) -> bool:
    """Screenshot of ``page`` by headless chromium, cropped to the content; False when
    chromium is not installed."""
    browser = chromium()
    if browser is None:
        return False
    subprocess.run([browser, "--headless", "--no-sandbox", "--disable-gpu",
                    "--hide-scrollbars", f"--window-size={width},{height}",
                    f"--screenshot={png}", page.resolve().as_uri()],
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                   timeout=120)
    import numpy as np
    from matplotlib.image import imread, imsave

    image = imread(png)
    used = np.flatnonzero((image[..., :3] < 0.98).any(axis=(1, 2)))
    imsave(png, image[: used[-1] + 20] if used.size else image)
    return True


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "figures",
                        help="where the PNGs go (default docs/figures)")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="orientflow-figures-") as scratch:
        work = Path(scratch)
        orientflow(["scene=lentil_10mm", "law=linear_zeta", "output.plots=[angles,glyphs,errors]",
                    "hydra.run.dir=single"], work)
        for kind in ("angles", "glyphs", "errors"):
            shutil.copy(work / "single" / f"lentil_10mm_{kind}.png", args.out / f"run_{kind}.png")

        orientflow(["-m", "scene=rice_10mm,lentil_10mm", "law=linear_zeta",
                    "law.lam_a=0.1,0.5,1.0,1.5", "output=minimal", "output.plots=[angles]"],
                   work)
        (sweep,) = (work / "outputs").glob("*/*_multirun*")
        compare([str(sweep.relative_to(work)), "--figure", str(args.out / "compare.png"),
                 "--plot", f"e_a:law.lam_a:{args.out / 'sweep_e_a_lam_a.png'}",
                 "--html", str(work / "report.html")], work)
        if render_html(work / "report.html", args.out / "report.png"):
            print(f"rendered the report to {args.out / 'report.png'}")
        else:
            print("chromium is not installed: report.png not rendered (apt-get install "
                  "chromium)", file=sys.stderr)

        orientflow(["-m", "scheme=implicit_linear,crank_nicolson_linear,heun,explicit",
                    "output=minimal", "hydra.sweep.dir=schemes"], work)
        compare(["schemes", "--plot",
                 f"solve_s:scheme:{args.out / 'sweep_solve_s_scheme.png'}"], work)

        orientflow(["-m", "optimizer=nelder_mead,cma", "optimizer.budget=40",
                    "law=linear_zeta", "fit.free=[lam_a,lam_b]", "output=minimal",
                    "hydra.sweep.dir=fits"], work)
        from orientflow.figures import plot_convergence_files

        plot_convergence_files(sorted((work / "fits").glob("*/result.h5")),
                               args.out / "convergence.png",
                               title="Fit of linear_zeta (lam_a, lam_b) on rice_10mm "
                                     "(SYNTHETIC), budget 40", ylabel="mean err")
    for png in sorted(args.out.glob("*.png")):
        print(f"{png.relative_to(ROOT) if png.is_relative_to(ROOT) else png}: "
              f"{png.stat().st_size // 1024} KiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
