"""Convergence plot of fits: best objective so far against evaluations, one line per fit."""

from __future__ import annotations

import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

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


def plot_convergence(fits: Mapping[str, Any], path: str | Path | None = None, *,
                     title: str = "Fit convergence", ylabel: str = "objective",
                     log_scale: bool | None = None):
    """Best objective so far against the number of evaluations, one line per fit.

    Args:
        fits: label (e.g. the optimiser's name) -> a ``FitResult``, its ``history`` dict, or
            an array of objective values in evaluation order.
        path: if given, the figure is saved there (PNG by extension) and closed.
        title, ylabel: figure labels (say which objective and whether scenes are synthetic).
        log_scale: logarithmic y axis; default when every value is positive.

    Returns:
        The matplotlib Figure (None when saved to ``path``).  Failed evaluations (non-zero
        status) are marked by ticks along the bottom.
    """
    from orientflow.plots import pyplot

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


def read_fit_history(path: str | Path) -> tuple[str, dict[str, np.ndarray]]:
    """``(label, history)`` of the fit stored in a run's ``result.h5``.

    The label is ``"<optimizer> (<run>)"``, the run by its job number (``#0``) or time
    (Hydra's directory names) or its directory name.  Raises ValueError naming the file
    when it holds no fit.
    """
    import h5py

    path = Path(path)
    with h5py.File(path, "r") as h5:
        if "fit/history" not in h5:
            raise ValueError(f"result file {str(path)!r} holds no fit (run without optimizer)")
        history = {name: h5["fit/history"][name][()] for name in h5["fit/history"]}
        optimizer = h5["fit"].attrs.get("optimizer_name", "fit")
    optimizer = optimizer.decode() if isinstance(optimizer, bytes) else str(optimizer)
    name = path.parent.name
    job, time = re.match(r"(\d+)_", name), re.match(r"\d\d-\d\d-\d\d(\.\d+)?", name)
    run = f"#{job.group(1)}" if job else time.group(0) if time else name[:40]
    return f"{optimizer} ({run})", history


def plot_convergence_files(results: list[str | Path], path: str | Path, **options: Any) -> None:
    """:func:`plot_convergence` of the fits in several runs' ``result.h5`` files (e.g. a
    multirun over ``optimizer=nelder_mead,cma``), one line per run, saved to ``path``."""
    fits: dict[str, Any] = {}
    for result in results:
        label, history = read_fit_history(result)
        while label in fits:  # two runs of one name: keep both lines
            label += "'"
        fits[label] = history
    plot_convergence(fits, path, **options)
