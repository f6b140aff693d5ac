"""The figures of a fit, drawn from the :data:`~orientflow.experiment.requests.RunFigure` a
workflow returns (:func:`draw_run_figure`): its convergence (:func:`plot_convergence`), the
profiles and bootstrap pairs of its uncertainty checks, and the homogeneous start (like
thesis Figs. 3.3, 3.4)."""

from __future__ import annotations

import io
import logging
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from orientflow.artifacts.read import read_fit_history
from orientflow.experiment.requests import (
    BootstrapFigure,
    ConvergenceFigure,
    HomogeneousStartFigure,
    ProfilesFigure,
    RunFigure,
)
from orientflow.figures.style import pyplot
from orientflow.fitting.homogeneous_start import HomogeneousStart
from orientflow.fitting.uncertainty.bootstrap import Bootstrap
from orientflow.fitting.uncertainty.local import LocalUncertainty
from orientflow.fitting.uncertainty.profiles import Profile

if TYPE_CHECKING:
    from matplotlib.figure import Figure

log = logging.getLogger("orientflow")


# What the objective names in a fit's config mean, for the y axis.
OBJECTIVE_NAMES = {"err": "Err (thesis eq. 3.3)", "e_a": "E_A (eq. 4.5, fraction)"}


def objective_label(ylabel: str) -> str:
    """``"mean err"`` -> ``"mean Err (thesis eq. 3.3)"``: objective names spelled out."""
    return " ".join(OBJECTIVE_NAMES.get(word, word) for word in ylabel.split(" "))


def _curves(history: Any) -> tuple[np.ndarray, np.ndarray]:
    """``(objective, status)`` of a FitResult, a history dict or a plain objective array."""
    history = getattr(history, "history", history)
    if isinstance(history, Mapping):
        objective = np.asarray(history["objective"], dtype=float)
        status = np.asarray(history.get("status", np.zeros(objective.size, dtype=int)))
        return objective, status
    objective = np.asarray(history, dtype=float)
    return objective, np.zeros(objective.size, dtype=int)


def plot_convergence(fits: Mapping[str, Any], path: str | Path | io.BytesIO | None = None, *,
                     title: str = "Fit convergence", ylabel: str = "objective",
                     log_scale: bool | None = None) -> Figure | None:
    """Best objective so far against the number of evaluations, one line per fit.

    Args:
        fits: label (e.g. the optimizer's name) -> a ``FitResult``, its ``history`` dict, or
            an array of objective values in evaluation order.
        path: if given, the figure is saved there (PNG by extension) and closed.
        title, ylabel: figure labels (say which objective and whether scenes are synthetic).
        log_scale: logarithmic y axis; default when every value is positive.

    Returns:
        The matplotlib Figure (None when saved to ``path``).  Failed evaluations (non-zero
        status) are marked by ticks along the bottom.
    """
    plt = pyplot()
    figure, axes = plt.subplots(figsize=(8.4, 4.2), constrained_layout=True)
    all_positive = True
    for label, fit in fits.items():
        objective, status = _curves(fit)
        if objective.size == 0:
            continue
        evaluations = np.arange(1, objective.size + 1)
        best = np.minimum.accumulate(objective)
        all_positive &= bool(np.all(best > 0))
        line, = axes.step(evaluations, best, where="post", label=f"{label} (best {best[-1]:.4g})")
        failed = status != 0
        if failed.any():
            # A rug along the bottom: the penalised values themselves would dwarf the curve.
            axes.plot(evaluations[failed], np.full(failed.sum(), 0.02), "|",
                      color=line.get_color(), markersize=8,
                      transform=axes.get_xaxis_transform(),
                      label=f"{label}: {int(failed.sum())} failed (penalised)")
    if log_scale if log_scale is not None else all_positive:
        from matplotlib.ticker import FuncFormatter

        axes.set_yscale("log")
        # Plain numbers ("200", not "2 x 10^2"): fits often span less than a decade.
        plain = FuncFormatter(lambda value, _: f"{value:.4g}")
        axes.yaxis.set_major_formatter(plain)
        axes.yaxis.set_minor_formatter(plain)
    axes.set_xlabel("objective evaluations")
    axes.set_ylabel(f"best {objective_label(ylabel)} so far")
    axes.set_title(title, fontsize="medium")
    axes.grid(True, which="both", alpha=0.3)
    # Outside the axes: the curves fill the plot from corner to corner.
    axes.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0),
                borderaxespad=0.0)
    if path is not None:
        figure.savefig(path, dpi=120)
        plt.close(figure)
        return None
    return figure


def plot_convergence_files(results: Sequence[str | Path], path: str | Path | io.BytesIO,
                           **options: Any) -> None:
    """:func:`plot_convergence` of the fits in several runs' ``result.h5`` files (e.g. a
    multirun over ``optimizer=nelder_mead,cma``), one line per run, saved to ``path``."""
    fits: dict[str, Any] = {}
    for result in results:
        label, history = read_fit_history(result)
        while label in fits:  # two runs of one name: keep both lines
            label += "'"
        fits[label] = history
    plot_convergence(fits, path, **options)


# -- the uncertainty checks of a fit (orientflow.fitting.uncertainty) ----------------------
def plot_profiles(profiles: Sequence[Profile], path: str | Path, title: str = "",
                  dpi: int = 120) -> None:
    """One panel per profile: the objective's rise over the fit's value against the
    parameter, and the threshold of the profile interval (dashed)."""
    plt = pyplot(line_colours=False)

    n = len(profiles)
    fig, axes = plt.subplots(1, n, figsize=(3.2 * n + 0.6, 3.2), squeeze=False,
                             constrained_layout=True)
    for ax, prof in zip(axes[0], profiles, strict=True):
        rise = prof.objective - prof.best_value
        ax.plot(prof.values, rise, "o-", ms=3, label="profile")
        if np.isfinite(prof.threshold):
            ax.axhline(prof.threshold, color="grey", ls="--", lw=0.8,
                       label=f"{100 * prof.level:.0f} % threshold")
        ax.set_xlabel(prof.parameter)
        ax.set_ylabel("objective - best")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def plot_bootstrap_pairs(boot: Bootstrap, path: str | Path, local: LocalUncertainty | None = None,
                         truth: np.ndarray | None = None, title: str = "",
                         dpi: int = 120) -> None:
    """Pairs plot of the refitted values: histograms on the diagonal, scatter below it,
    with the fit's local ``level`` ellipse (when given) and the generating / true values."""
    plt = pyplot(line_colours=False)
    from scipy.stats import chi2

    p = len(boot.parameter_names)
    fig, axes = plt.subplots(p, p, figsize=(1.9 * p + 0.8, 1.9 * p + 0.6), squeeze=False,
                             constrained_layout=True)
    X = boot.estimates
    radius = math.sqrt(chi2.ppf(boot.level, 2))
    circle = np.stack([np.cos(np.linspace(0, 2 * np.pi, 100)),
                       np.sin(np.linspace(0, 2 * np.pi, 100))])
    for i in range(p):
        for j in range(p):
            ax = axes[i][j]
            if j > i:
                ax.axis("off")
                continue
            if i == j:
                ax.hist(X[:, i], bins=max(5, len(X) // 5), color="tab:blue", alpha=0.7)
                ax.axvline(boot.generating[i], color="k", lw=0.8)
                ax.set_ylabel("refits", fontsize=7)
                ax.set_xlabel(boot.parameter_names[i], fontsize=8)
            else:
                ax.plot(X[:, j], X[:, i], ".", ms=3, alpha=0.7)
                ax.plot(boot.generating[j], boot.generating[i], "k+", ms=8)
                if truth is not None:
                    ax.plot(truth[j], truth[i], "rx", ms=6)
                if local is not None and local.ok and np.isfinite(
                        local.standard_errors[[i, j]]).all():
                    cov = local.covariance[np.ix_([j, i], [j, i])]
                    w, v = np.linalg.eigh(cov)
                    ellipse = v @ (np.sqrt(np.clip(w, 0, None))[:, None] * circle) * radius
                    ax.plot(local.estimate[j] + ellipse[0], local.estimate[i] + ellipse[1],
                            "r-", lw=0.8)
                if i == p - 1:
                    ax.set_xlabel(boot.parameter_names[j], fontsize=8)
                if j == 0:
                    ax.set_ylabel(boot.parameter_names[i], fontsize=8)
            ax.tick_params(labelsize=6)
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles = [Patch(color="tab:blue", alpha=0.7, label="refits (bars, dots)"),
               Line2D([], [], color="k", marker="+", ms=8, linestyle="-", lw=0.8,
                      label="generating values (the fit)")]
    if truth is not None:
        handles.append(Line2D([], [], color="r", marker="x", ms=6, linestyle="",
                              label="true values"))
    if local is not None and local.ok:
        handles.append(Line2D([], [], color="r", lw=0.8,
                              label=f"local {100 * boot.level:.0f} % ellipse"))
    # Into the empty upper-right triangle (a figure legend: the layout keeps the grid).
    fig.legend(handles=handles, loc="upper right" if p > 1 else "outside lower center",
               fontsize=7, frameon=False)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


# -- the homogeneous start (orientflow.fitting.homogeneous_start) ---------------------------
def plot_homogeneous_start(start: HomogeneousStart, path: str | Path, dpi: int = 120) -> None:
    """Figures like thesis Figs. 3.3 and 3.4: the fitted lam(r_g, zeta) and psi(r_g, zeta)
    as curves over r_g at a few orderings, with the homogeneous data, into ``path``."""
    plt = pyplot(line_colours=False)

    from matplotlib.colors import Normalize
    from matplotlib.lines import Line2D

    r = np.linspace(-0.7, 0.8, 151)
    figure, axes = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    v = start.law.values
    levels = (0.2, 0.4, 0.6, 0.8)
    # zeta has one encoding, colour on one scale: the fitted curves at a few orderings and
    # the homogeneous data share the colour bar.
    zeta = np.asarray(start.zeta, dtype=float)
    norm = Normalize(min(levels[0], float(zeta.min())), max(levels[-1], float(zeta.max())))
    colours = plt.get_cmap("viridis")
    for level in levels:
        lam = (v["lam_a"] * level + v["lam_b"] * (1 - level)) * r
        psi = (v["psi_a"] * level + v["psi_b"] * (1 - level)) * np.abs(r) + v["psi_c"]
        axes[0].plot(r, lam, lw=1.2, color=colours(norm(level)))
        axes[1].plot(r, psi, lw=1.2, color=colours(norm(level)))
    handles = [Line2D([], [], color="0.4", lw=1.2,
                      label=f"fit at zeta = {', '.join(f'{z:g}' for z in levels)}"),
               Line2D([], [], color="0.4", marker="o", linestyle="",
                      label="Nadler et al. (eq. 2.15), homogeneous steady states"),
               Line2D([], [], color="k", marker="x", linestyle="",
                      label="fit at the data's zeta")]
    for axis, data, fitted, name in ((axes[0], start.lam, start.lam_fit, "lam"),
                                     (axes[1], start.psi, start.psi_fit, "psi")):
        points = axis.scatter(start.r_g, data, c=zeta, cmap=colours, norm=norm, zorder=3)
        axis.plot(start.r_g, fitted, "kx", zorder=4)
        axis.set_xlabel("r_g")
        axis.set_ylabel(name)
        axis.legend(handles=handles, fontsize=7)
    figure.colorbar(points, ax=axes.tolist(),
                    label="zeta (colour of the curves and of the steady states)")
    axes[0].set_title("lam(r_g, zeta) (like thesis Fig. 3.3)")
    axes[1].set_title("psi(r_g, zeta) (like thesis Fig. 3.4)")
    figure.savefig(path, dpi=dpi)
    plt.close(figure)


# -- the run-level figures a workflow returns ----------------------------------------------
def draw_run_figure(figure: RunFigure, path: str | Path, dpi: int = 120) -> None:
    """Draw one of a workflow's :data:`~orientflow.experiment.run.RunFigure` into ``path``."""
    if isinstance(figure, ConvergenceFigure):
        fit = figure.fit
        plot_convergence({fit.optimizer_name: fit}, path, title=figure.title,
                         ylabel=f"{fit.reduce} {fit.objective}")
    elif isinstance(figure, ProfilesFigure):
        plot_profiles(figure.profiles, path, figure.title, dpi=dpi)
    elif isinstance(figure, BootstrapFigure):
        plot_bootstrap_pairs(figure.bootstrap, path, figure.local, title=figure.title, dpi=dpi)
    elif isinstance(figure, HomogeneousStartFigure):
        plot_homogeneous_start(figure.start, path, dpi=dpi)
    else:
        raise TypeError(f"no figure of a {type(figure).__name__}")
