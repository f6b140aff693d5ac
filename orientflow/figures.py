"""Every figure orientflow draws, as PNG with matplotlib's Agg backend.

Of a run's scenes (``output.plots``), after thesis Figs. 4.2-4.7:

* ``angles``: principal-angle maps of the measurement and the model side by side (4.2-4.3).
* ``glyphs``: oval glyphs of the 2D tensors (4.4-4.5), measurement and model side by side and
  both outlined in one overlay panel, so that neither hides the other; each oval's axes are
  the eigenvectors, its semi-axes proportional to the eigenvalues; the subsampling is stated.
* ``errors``: per-node maps of the two scores' terms, Err and E_A (4.6-4.7).
* ``ordering``: maps of the 2D ordering of the measurement and the model.

Axes are in mm with y downward (the inlet row on top), the analysis window is drawn dashed
(in the legend) and the outlet is marked on the bottom edge.  Every title names the scene
(SYNTHETIC when it is), the law with its parameters and the scheme; the angle convention
(which grain axis the angle is of: the symmetry axis, for lentils the disc normal) is stated
under the maps.  Colours are colour-blind safe (Okabe-Ito, viridis-like maps).
Every function of a scene returns True when it wrote the file, False when the figure does
not apply (e.g. error maps of a scene without a measurement).

Of a run (the :data:`~orientflow.experiment.run.RunFigure` a workflow returns, drawn by
:func:`draw_run_figure`): a fit's convergence (:func:`plot_convergence`), the profiles and
bootstrap pairs of its uncertainty checks, the homogeneous start (like thesis Figs. 3.3,
3.4).  Of many runs (``orientflow-compare``): E_A per scene and configuration
(:func:`plot_comparison`) and a metric against a swept key (:func:`plot_sweep`).
"""

from __future__ import annotations

import io
import logging
import math
import textwrap
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from orientflow import compare
from orientflow.errors import ConfigError
from orientflow.experiment.run import (
    BootstrapFigure,
    ConvergenceFigure,
    HomogeneousStartFigure,
    ProfilesFigure,
    RunFigure,
)
from orientflow.fitting.homogeneous_start import HomogeneousStart
from orientflow.fitting.uncertainty import Bootstrap, LocalUncertainty, Profile
from orientflow.projections import (
    ordering_2d,
    principal_angle,
    project_2d,
    to_symmetry_axis,
    visual_form,
)
from orientflow.scenes.scene import Scene
from orientflow.scores import Scores
from orientflow.solution import Solution

if TYPE_CHECKING:
    from matplotlib.figure import Figure

# Figure width per map panel, inches; the height follows the grid's aspect ratio.
PANEL_WIDTH_IN = 4.2

# Okabe & Ito's colour-blind-safe palette (blue, vermillion, bluish green, orange, reddish
# purple, sky blue, yellow, black), for lines and bars of every orientflow figure.
OKABE_ITO = ("#0072B2", "#D55E00", "#009E73", "#E69F00", "#CC79A7", "#56B4E9", "#F0E442",
             "#000000")
# Lines: the palette without its yellow, which is too light on white for a thin line.
LINE_COLOURS = tuple(c for c in OKABE_ITO if c != "#F0E442")
MODEL_COLOUR, MEASUREMENT_COLOUR = OKABE_ITO[0], OKABE_ITO[1]

log = logging.getLogger("orientflow")


def pyplot(line_colours: bool = True) -> Any:
    """``matplotlib.pyplot`` on the Agg backend; with ``line_colours`` the Okabe-Ito colour
    cycle for lines, else the cycle left as it is (the figures of the uncertainty checks and
    the homogeneous start)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    if line_colours:
        from cycler import cycler

        plt.rcParams["axes.prop_cycle"] = cycler(color=list(LINE_COLOURS))
    return plt


def _title(scene: Scene, what: str, solution: Solution | None = None, width: int = 0) -> str:
    """``scene (SYNTHETIC): what`` and, given the solution, a line naming the law with its
    parameters and the scheme (wrapped to ``width`` characters when positive)."""
    tag = " (SYNTHETIC)" if scene.provenance.get("synthetic") else ""
    title = f"{scene.name}{tag}: {what}"
    law, scheme = getattr(solution, "law", ""), getattr(solution, "scheme", "")
    if law or scheme:
        context = ", ".join(p for p in (f"law {law}" if law else "",
                                         f"scheme {scheme}" if scheme else "") if p)
        if width > 0:
            context = "\n".join(textwrap.wrap(context, width))
        title += "\n" + context
    return title


def convention(scene: Scene) -> str:
    """Which grain axis the angles and ovals describe, for a caption."""
    if scene.r_g < 0:
        grain = ("oblate grains (r_g < 0, e.g. lentils): the symmetry axis is the disc "
                 "normal (short axis); the measurement is converted to it (eq. 4.2)")
    elif scene.r_g > 0:
        grain = "prolate grains (r_g > 0, e.g. rice): the symmetry axis is the long axis"
    else:
        grain = "spheres (r_g = 0): no preferred axis"
    return (f"Angles of the grain symmetry axis from +x towards +y (down), axial in "
            f"(-90, 90] deg; {grain}.")


def _extent(scene: Scene) -> list[float]:
    """imshow extent with node-centred cells and y increasing downward, mm."""
    half_x, half_y = 0.5 * scene.dx, 0.5 * scene.dy
    return [scene.x[0] - half_x, scene.x[-1] + half_x, scene.y[-1] + half_y,
            scene.y[0] - half_y]


def _outlet(scene: Scene) -> tuple[float, float, float, bool]:
    """``(x_left, x_right, y, known)`` of the outlet slot, mm.

    The slot is centred in x; its width and its distance below the last row come from the
    provenance when the scene records them (``outlet_width_mm``, ``height_above_outlet_mm``).
    In an axisymmetric scene the orifice runs from the axis to ``orifice_radius_mm``.
    """
    if getattr(scene, "geometry", "planar") == "axisymmetric":
        radius = scene.provenance.get("orifice_radius_mm")
        y = float(scene.y[-1]) + float(scene.provenance.get("height_above_orifice_mm", 0.0))
        return 0.0, float(radius or 0.0), y, radius is not None
    centre = float(0.5 * (scene.x[0] + scene.x[-1]))
    width = scene.provenance.get("outlet_width_mm")
    below = float(scene.provenance.get("height_above_outlet_mm", 0.0) or 0.0)
    y = float(scene.y[-1]) + below
    if width is None:
        return centre, centre, y, False
    return centre - 0.5 * float(width), centre + 0.5 * float(width), y, True


def _decorate(ax: Any, scene: Scene) -> None:
    """Labels in mm, the analysis window dashed, the outlet in black on the bottom edge."""
    from matplotlib.patches import Rectangle

    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm, downward)")
    ax.set_aspect("equal")
    if getattr(scene, "geometry", "planar") == "axisymmetric":  # the r-z half-plane
        ax.set_xlabel("r (mm, from the axis)")
        ax.axvline(0.0, color="k", linestyle="-.", linewidth=1.0)
        ax.annotate("axis", (0.0, scene.y[0]), xytext=(3, -3), textcoords="offset points",
                    ha="left", va="top", fontsize=8, rotation=90)
    if scene.window is not None:
        r0, r1, c0, c1 = scene.window
        x0, y0 = scene.x[c0] - 0.5 * scene.dx, scene.y[r0] - 0.5 * scene.dy
        ax.add_patch(Rectangle((x0, y0), (c1 - c0) * scene.dx, (r1 - r0) * scene.dy,
                               fill=False, linestyle="--", linewidth=1.0, edgecolor="k",
                               label="analysis window"))
    left, right, y, known = _outlet(scene)
    bottom = scene.y[-1] + 0.5 * scene.dy
    ax.set_ylim(max(bottom, y) + scene.dy, scene.y[0] - 0.5 * scene.dy)
    label = "outlet" if known else "outlet (centre assumed)"
    if known:
        ax.plot([left, right], [y, y], color="k", linewidth=5, solid_capstyle="butt",
                clip_on=False)
    else:
        ax.plot([left], [y], marker="^", color="k", clip_on=False)
    ax.annotate(label, ((left + right) / 2, y), xytext=(0, 5), textcoords="offset points",
                ha="center", va="bottom", fontsize=8,
                bbox={"boxstyle": "round,pad=0.15", "facecolor": "white", "alpha": 0.8,
                      "edgecolor": "none"})


def _legend_handles(scene: Scene) -> list[Any]:
    """Legend entries of what :func:`_decorate` draws (window, outlet)."""
    from matplotlib.lines import Line2D

    handles = []
    if scene.window is not None:
        handles.append(Line2D([], [], color="k", linestyle="--", linewidth=1.0,
                              label="analysis window (scored nodes)"))
    known = _outlet(scene)[3]
    handles.append(Line2D([], [], color="k", linewidth=5 if known else 0,
                          marker="" if known else "^",
                          label="outlet" if known else "outlet (centre assumed)"))
    return handles


# Colour of masked nodes (stagnant, not solved, not scored) on each colour map, and its
# name for the titles: light grey, but white on cividis, whose mid-tones are greys, and
# Okabe-Ito's bluish green on twilight_shifted, which is near-white at 0 deg.
NOT_SOLVED_COLOURS = {"cividis": ("white", "white"), "twilight_shifted": ("#009E73", "green")}
NOT_SOLVED_DEFAULT = ("0.85", "grey")


def not_solved_colour(cmap: str) -> tuple[str, str]:
    """``(matplotlib colour, name)`` of the masked nodes on the map ``cmap``."""
    return NOT_SOLVED_COLOURS.get(cmap, NOT_SOLVED_DEFAULT)


def _map_panel(ax: Any, scene: Scene, values: np.ndarray, mask: np.ndarray, title: str,
               cmap: str, vmin: float, vmax: float) -> Any:
    """One map; masked nodes (stagnant, not solved, not scored) in
    :func:`not_solved_colour`."""
    import matplotlib

    colours = matplotlib.colormaps[cmap].with_extremes(bad=not_solved_colour(cmap)[0])
    image = ax.imshow(np.ma.masked_where(~mask, values), extent=_extent(scene),
                      cmap=colours, vmin=vmin, vmax=vmax, interpolation="nearest")
    ax.set_title(title, fontsize=10)
    _decorate(ax, scene)
    return image


def _figure(scene: Scene, n_panels: int, what: str, bar: float = 1.3,
            solution: Solution | None = None, caption: str = "",
            extra_handles: Sequence[Any] = ()) -> tuple[Any, Any, Any]:
    """A row of ``n_panels`` map axes sized to the grid; on top the scene, ``what``, the law
    and the scheme; below the legend (window, outlet, ``extra_handles``) and ``caption``."""
    plt = pyplot()
    ny, nx = scene.shape
    height = PANEL_WIDTH_IN * (ny * scene.dy) / (nx * scene.dx) + 1.3
    width = PANEL_WIDTH_IN * n_panels + bar
    fig, axes = plt.subplots(1, n_panels, figsize=(width, height), squeeze=False,
                             constrained_layout=True)
    characters = int(width * 11)
    fig.suptitle(_title(scene, what, solution, width=characters), fontsize=10)
    handles = [*extra_handles, *_legend_handles(scene)]
    # The caption is the legend's title: one block under the maps, nothing over the data.
    title = "\n".join(textwrap.wrap(caption, characters + 10)) if caption else None
    legend = fig.legend(handles=handles, loc="outside lower center", ncols=len(handles),
                        fontsize=8, frameon=False, title=title, title_fontsize=8)
    legend.get_title().set_color("0.25")
    return plt, fig, axes


def _save(plt: Any, fig: Any, path: str | Path, dpi: int) -> bool:
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return True


def measured_tensor(scene: Scene) -> np.ndarray | None:
    """The measurement as 2D trace-1 tensors in the model's symmetry-axis convention,
    ``(ny, nx, 2, 2)``, or None without a measurement (eq. 4.2, docs/model.md section 4)."""
    if scene.measurement is None:
        return None
    convention = getattr(scene, "measurement_convention", "symmetry_axis")
    return visual_form(to_symmetry_axis(scene.measurement, scene.r_g, convention))


def _measured_mask(scene: Scene) -> np.ndarray:
    measured = getattr(scene, "measurement_valid", None)
    return np.ones(scene.shape, dtype=bool) if measured is None else np.asarray(measured, bool)


def plot_angles(scene: Scene, solution: Solution, scores: Scores | None, path: str | Path, *,
                dpi: int = 120) -> bool:
    """Principal-angle maps, measurement (if any) and model side by side, in degrees.

    Args:
        scene, solution, scores: one scene of a run (scores may be None).
        path: the PNG to write.
        dpi: resolution of the PNG.
    """
    theta_model = np.degrees(principal_angle(project_2d(solution.A)))
    panels = [("model", theta_model, solution.valid)]
    T_measured = measured_tensor(scene)
    if T_measured is not None:
        panels.insert(0, ("measurement", np.degrees(principal_angle(T_measured)),
                          _measured_mask(scene)))
    plt, fig, axes = _figure(scene, len(panels), "principal angle of the symmetry axis "
                             f"({not_solved_colour('twilight_shifted')[1]}: not solved)",
                             solution=solution,
                             caption=convention(scene))
    for ax, (what, theta, mask) in zip(axes[0], panels, strict=True):
        image = _map_panel(ax, scene, theta, mask, what, "twilight_shifted", -90.0, 90.0)
    bar = fig.colorbar(image, ax=axes[0].tolist(), shrink=0.8,
                       label="symmetry-axis angle theta (deg; + turns x towards y, down)")
    bar.set_ticks(np.arange(-90, 91, 30))
    return _save(plt, fig, path, dpi)


def _ellipses(T: np.ndarray, centres: np.ndarray, scale: float,
              n_vertices: int = 24) -> np.ndarray:
    """Polygons ``(n, n_vertices, 2)`` of ovals of 2D tensors ``T`` ``(n, 2, 2)`` at
    ``centres`` ``(n, 2)``: semi-axes ``scale * eigenvalue`` along the eigenvectors.

    Drawn in data coordinates, so the ovals stay right with the y axis pointing down.
    """
    eigenvalues, eigenvectors = np.linalg.eigh(T)
    phi = np.linspace(0.0, 2.0 * np.pi, n_vertices)
    # (n, 2 axes) * (n_vertices, 2 axes) -> points = sum_k e_k * l_k * trig_k(phi)
    trig = np.stack([np.cos(phi), np.sin(phi)], axis=-1)
    radii = scale * np.clip(eigenvalues, 0.0, None)
    return centres[:, None, :] + np.einsum("nak,nk,pk->npa", eigenvectors, radii, trig)


def glyph_nodes(shape: tuple[int, int], max_columns: int) -> tuple[np.ndarray, np.ndarray, int]:
    """``(rows, cols, step)``: every ``step``-th node in x and y, ``step`` the smallest that
    leaves at most ``max_columns`` glyphs across; rows and cols are flat index arrays."""
    ny, nx = shape
    step = max(1, int(np.ceil(nx / max_columns)))
    rows, cols = np.meshgrid(np.arange(0, ny, step), np.arange(0, nx, step), indexing="ij")
    return rows.ravel(), cols.ravel(), step


def _ordinal(n: int) -> str:
    suffix = "th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    return f"{n}{suffix}"


def plot_glyphs(scene: Scene, solution: Solution, scores: Scores | None, path: str | Path, *,
                dpi: int = 120, max_columns: int = 26) -> bool:
    """Oval glyphs of the 2D tensors: measurement and model side by side (filled), and an
    overlay at half the density (model filled, measurement outlined) so that differences in
    angle and ordering show node by node.

    Every ``step``-th node in x and y is drawn so that at most ``max_columns`` ovals span
    the grid (``max_columns / 2`` in the overlay); the titles say which.
    """
    from matplotlib.collections import PolyCollection
    from matplotlib.lines import Line2D

    T_model = project_2d(solution.A)
    T_measured = measured_tensor(scene)
    n_nodes = scene.shape[0] * scene.shape[1]

    def ovals(T: np.ndarray, mask: np.ndarray, columns: int) -> tuple[np.ndarray, str]:
        rows, cols, step = glyph_nodes(scene.shape, columns)
        keep = mask[rows, cols]
        centres = np.stack([scene.x[cols], scene.y[rows]], axis=-1)[keep]
        # An aligned tensor (eigenvalue 1) spans 0.9 of the glyph spacing.
        scale = 0.45 * step * min(scene.dx, scene.dy)
        every = "every node" if step == 1 else f"every {_ordinal(step)} node in x and y"
        return _ellipses(T[rows, cols][keep], centres, scale), f"{every}, {keep.sum()} ovals"

    panels = [("model", [(ovals(T_model, solution.valid, max_columns), MODEL_COLOUR, True)])]
    handles = [Line2D([], [], color=MODEL_COLOUR, linewidth=6, alpha=0.6, label="model")]
    if T_measured is not None:
        seen = _measured_mask(scene)
        panels.insert(0, ("measurement", [(ovals(T_measured, seen, max_columns),
                                           MEASUREMENT_COLOUR, True)]))
        sparse = max(2, max_columns // 2)
        panels.append(("overlay", [(ovals(T_model, solution.valid, sparse), MODEL_COLOUR, True),
                                   (ovals(T_measured, seen, sparse), MEASUREMENT_COLOUR,
                                    False)]))
        handles.append(Line2D([], [], color=MEASUREMENT_COLOUR, linewidth=1.5,
                              label="measurement (filled alone, outlined in the overlay)"))
    plt, fig, axes = _figure(
        scene, len(panels), f"2D tensor ovals of {n_nodes} nodes: semi-axes along the "
        "eigenvectors, proportional to the eigenvalues", bar=0.3, solution=solution,
        caption=convention(scene), extra_handles=handles)
    for ax, (what, layers) in zip(axes[0], panels, strict=True):
        for (polygons, _), colour, filled in layers:
            if filled:
                ax.add_collection(PolyCollection(list(polygons), facecolors=colour,
                                                 edgecolors="none", alpha=0.6))
            else:
                ax.add_collection(PolyCollection(list(polygons), facecolors="none",
                                                 edgecolors=colour, linewidths=1.1))
        ax.set_xlim(scene.x[0] - scene.dx, scene.x[-1] + scene.dx)
        ax.set_title(f"{what}\n({layers[0][0][1]})", fontsize=9)
        _decorate(ax, scene)
    return _save(plt, fig, path, dpi)


def plot_errors(scene: Scene, solution: Solution, scores: Scores | None, path: str | Path, *,
                dpi: int = 120) -> bool:
    """Per-node maps of Err's term ``|d_theta|/(2 pi) + |d_zeta|`` and of E_A's term (%).

    Returns False (nothing written) for a scene without scores.
    """
    if scores is None:
        return False
    scored = np.asarray(scores.scored, dtype=bool)
    err = np.nan_to_num(np.asarray(scores.err_map, dtype=float))
    e_a = 100.0 * np.nan_to_num(np.asarray(scores.e_a_map, dtype=float))
    plt, fig, axes = _figure(scene, 2, "model against measurement per node (grey: not "
                             "scored)", bar=2.4, solution=solution,
                             caption="Err (thesis eq. 3.3) sums its term over the scored "
                             "nodes; E_A (eq. 4.5) is the mean of its term. "
                             + convention(scene))
    image = _map_panel(axes[0, 0], scene, err, scored, f"Err term (sum {scores.err:.4g})",
                       "viridis", 0.0, float(max(err[scored].max(initial=0.0), 1e-12)))
    fig.colorbar(image, ax=axes[0, 0], shrink=0.8,
                 label="|dtheta|/(2 pi) + |dzeta| (dimensionless)")
    image = _map_panel(axes[0, 1], scene, e_a, scored,
                       f"E_A term (mean {100 * scores.e_a:.2f} %)", "magma", 0.0,
                       float(max(e_a[scored].max(initial=0.0), 1e-12)))
    fig.colorbar(image, ax=axes[0, 1], shrink=0.8, label="|T_exp - T_model|_F / |T_exp|_F (%)")
    return _save(plt, fig, path, dpi)


def plot_ordering(scene: Scene, solution: Solution, scores: Scores | None, path: str | Path, *,
                  dpi: int = 120) -> bool:
    """2D ordering maps (eigenvalue gap, 0 isotropic .. 1 aligned), measurement and model."""
    panels = [("model", ordering_2d(project_2d(solution.A)), solution.valid)]
    T_measured = measured_tensor(scene)
    if T_measured is not None:
        panels.insert(0, ("measurement", ordering_2d(T_measured),
                          _measured_mask(scene)))
    plt, fig, axes = _figure(scene, len(panels), f"2D ordering "
                             f"({not_solved_colour('cividis')[1]}: not solved)",
                             solution=solution, caption=convention(scene))
    for ax, (what, values, mask) in zip(axes[0], panels, strict=True):
        image = _map_panel(ax, scene, values, mask, what, "cividis", 0.0, 1.0)
    fig.colorbar(image, ax=axes[0].tolist(), shrink=0.8,
                 label="2D ordering zeta (eigenvalue gap; 0 isotropic, 1 aligned)")
    return _save(plt, fig, path, dpi)


PLOTS = {"angles": plot_angles, "glyphs": plot_glyphs, "errors": plot_errors,
         "ordering": plot_ordering}


def check_plot_names(plots: Sequence[str]) -> None:
    """Refuse ``output.plots`` names that are not figures of :data:`PLOTS`.

    Raises:
        ConfigError: naming the unknown figures and the known ones.
    """
    unknown = [p for p in plots if p not in PLOTS]
    if unknown:
        raise ConfigError(f"output.plots has unknown figure(s) {unknown}; choose from "
                          f"{list(PLOTS)}")


# -- a fit's convergence (best objective so far against evaluations) ---------------------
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
    from orientflow.artifacts import read_fit_history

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


# -- comparing runs (orientflow-compare --figure, --plot, --html) -----------------------------
# Comparison figures: width, inches; one bar's height, inches (value labels beside it);
# title characters per inch of width at 9 pt; legend characters per inch at 8 pt.
COMPARE_WIDTH_IN = 8.0
BAR_HEIGHT_IN = 0.16
TITLE_CHARS_PER_IN = 12
LEGEND_CHARS_PER_IN = 13
MARKERS = "osD^vP*Xh<>p"
LINE_STYLES = ("-", "--", ":", "-.")


def distinct_colours(n: int) -> list[str]:
    """``n`` colours that differ from one another: Okabe-Ito's for up to 7 (its yellow left
    out, too light for a line), else evenly spaced along matplotlib's ``turbo`` map, which
    runs through every hue (pair them with :data:`MARKERS` and :data:`LINE_STYLES` so that
    no two series rely on colour alone)."""
    if n <= len(LINE_COLOURS):
        return list(LINE_COLOURS[:n])
    import matplotlib
    from matplotlib.colors import to_hex

    colours = matplotlib.colormaps["turbo"]
    return [to_hex(colours(0.05 + 0.9 * k / (n - 1))) for k in range(n)]


def _wrap(text: str, width_in: float, per_in: int = TITLE_CHARS_PER_IN) -> str:
    """``text`` wrapped to fit ``width_in`` inches (each line of it wrapped on its own)."""
    width = max(20, int(width_in * per_in))
    return "\n".join("\n".join(textwrap.wrap(line, width)) or line for line in text.split("\n"))


def _legend_below(fig: Any, handles: Sequence[Any], labels: Sequence[str], title: str | None,
                  width_in: float) -> tuple[Any, float]:
    """A legend under the axes in as many columns as the longest label allows; returns it
    and the height it needs, inches (the caller adds that to the figure)."""
    longest = max((len(label) for label in labels), default=1) + 4
    columns = max(1, min(len(labels), int(width_in * LEGEND_CHARS_PER_IN) // longest))
    rows = math.ceil(len(labels) / columns)
    legend = fig.legend(handles, labels, loc="outside lower center", ncols=columns,
                        fontsize=8, title=title, title_fontsize=8, frameon=False)
    return legend, 0.2 * rows + (0.25 if title else 0.0) + 0.1


def _horizontal_bars(ax: Any, categories: Sequence[str], series: Mapping[str, Mapping[str, float]],
                     colours: Sequence[str], fmt: str) -> list[Any]:
    """Grouped horizontal bars: one group per category (top to bottom), one bar per series
    in it; the value beside each bar (no two labels share a line).  Returns the handles."""
    n = max(1, len(series))
    height = 0.8 / n
    positions = np.arange(len(categories))
    handles = []
    for k, (label, values) in enumerate(series.items()):
        widths = [values.get(c, np.nan) for c in categories]
        bars = ax.barh(positions - 0.4 + (k + 0.5) * height, widths, height, label=label,
                       color=colours[k])
        ax.bar_label(bars, labels=["" if not np.isfinite(w) else fmt % w for w in widths],
                     fontsize=6.5, padding=2)
        handles.append(bars)
    ax.set_yticks(positions, list(categories))
    ax.set_ylim(len(categories) - 0.5, -0.5)  # the first category on top
    ax.margins(x=0.12)  # room for the value labels at the bar ends
    ax.grid(True, axis="x", alpha=0.3)
    return handles


def _bar_figure(plt: Any, n_bars: int, labels: Sequence[str]) -> tuple[Any, Any, float]:
    """A figure for ``n_bars`` horizontal bars under the category ``labels`` (a wide label
    column takes width from the bars, never the other way round)."""
    label_in = min(3.5, 0.065 * max((len(label) for label in labels), default=4) + 0.3)
    width = COMPARE_WIDTH_IN + label_in
    height = 1.8 + BAR_HEIGHT_IN * n_bars
    fig, ax = plt.subplots(figsize=(width, height), constrained_layout=True)
    return fig, ax, width


def comparison_figure(rows: Sequence[dict[str, Any]]) -> tuple[Any, list[str]] | None:
    """The figure of :func:`plot_comparison` and its configuration labels (None when no
    completed, scored row is left); the caller saves and closes it."""
    scored = compare.scored_rows(rows, "e_a_percent")
    if not scored:
        return None
    dimensions = compare.dimensions(scored)
    varying = compare.varying_dimensions(scored, dimensions)
    fixed = [d for d in dimensions if d not in varying]
    chosen, repeats = compare.latest_rows(
        scored, lambda r: (r["scene"], compare.describe(r, varying)))
    scenes = sorted({r["scene"] for r in scored})
    groups = sorted({compare.describe(r, varying) for r in scored})
    series = {scene: {name: chosen[(scene, name)]["e_a_percent"] for name in groups
                      if (scene, name) in chosen} for scene in scenes}
    plt = pyplot()
    fig, ax, width = _bar_figure(plt, len(groups) * len(scenes), groups)
    handles = _horizontal_bars(ax, groups, series, distinct_colours(len(scenes)), "%.2f")
    ax.set_xlabel("E_A (%, eq. 4.5), lower is better")
    if varying:
        ax.set_ylabel(", ".join(varying))
    notes = [n for n in (compare.shared_context(scored, fixed),) if n]
    if repeats:
        notes.append(f"{repeats} repeated run(s) of a configuration: latest drawn")
    ax.set_title(_wrap("E_A per configuration and scene" + ("\n" + "; ".join(notes)
                                                            if notes else ""), width),
                 fontsize=9)
    # The title says "SYNTHETIC scenes" when all are; otherwise the legend marks each.
    synthetic = {r["scene"] for r in scored if r["synthetic"]}
    names = [f"{s} (SYNTHETIC)" if s in synthetic and len(synthetic) < len(scenes) else s
             for s in scenes]
    legend, extra = _legend_below(fig, handles, names, "scene", width)
    fig.set_figheight(fig.get_figheight() + extra)
    return fig, groups


def plot_comparison(rows: Sequence[dict[str, Any]], path: str | Path | io.BytesIO,
                    dpi: int = 120) -> list[str] | None:
    """Bar chart of E_A (%) per configuration and scene (as thesis Table 4.2): one group of
    horizontal bars per configuration, one bar (colour) per scene, the value beside it.

    A configuration is the combination of law, scheme, optimizer and the swept keys that
    change results (:func:`orientflow.compare.dimensions`: the output level does not);
    only the parts that vary between the runs label the groups, the rest is in the title.
    Repeated runs of one configuration and scene draw the latest (said in the title).  The
    figure grows in height with the number of bars, never in width.

    Returns:
        The configuration labels, or None (nothing written) when no completed, scored row
        is left.
    """
    drawn = comparison_figure(rows)
    if drawn is None:
        return None
    fig, groups = drawn
    _save_png(pyplot(), fig, path, dpi)
    return groups


def _save_png(plt: Any, fig: Any, path: str | Path | io.BytesIO, dpi: int) -> None:
    fig.savefig(path, dpi=dpi, format="png")
    plt.close(fig)


@dataclass
class SweepPlot:
    """What :func:`plot_sweep` drew: ``metric`` and ``key`` (resolved column names), the x
    values in order, and per series label its ``(x, y)`` points."""

    metric: str
    key: str
    x: list[Any]
    series: dict[str, list[tuple[Any, float]]] = field(default_factory=dict)


def sweep_file_name(metric: str, key: str) -> str:
    """Default file of ``--plot METRIC:KEY``: ``<metric>_vs_<key>.png``."""
    return f"{metric}_vs_{key}.png".replace("/", "_")


def _sparse_ticks(values: Sequence[float], axis_in: float) -> list[float]:
    """The swept values to label on a numeric axis ``axis_in`` inches long: each value
    unless it would sit closer than about 0.45 in to the last one labelled."""
    if not values:
        return []
    span = (max(values) - min(values)) or 1.0
    kept = [values[0]]
    for value in values[1:]:
        if (value - kept[-1]) / span * axis_in >= 0.45:
            kept.append(value)
    return kept


def sweep_figure(rows: Sequence[dict[str, Any]], metric: str, key: str
                 ) -> tuple[Any, SweepPlot] | None:
    """The figure of :func:`plot_sweep` and what it drew (None: nothing to draw); the caller
    saves and closes it.  Raises as :func:`plot_sweep`."""
    columns = compare.columns_of(rows) if rows else compare.COLUMNS
    metric = compare.resolve_column(metric, columns)
    key = compare.resolve_column(key, columns)
    if not compare.is_numeric(rows, metric):
        raise ValueError(f"--plot metric {metric!r} is not a number column; choose one of "
                         f"{', '.join(c for c in columns if compare.is_numeric(rows, c))}")
    scored = compare.scored_rows(rows, metric)
    used = [r for r in scored if compare._text(r.get(key, ""))]
    if not used:
        return None
    numeric_x = compare.is_numeric(used, key)
    candidates = [d for d in ("scene", *compare.dimensions(used)) if d != key]
    others = compare.varying_dimensions(used, candidates)
    fixed = [d for d in candidates if d not in others]
    chosen, repeats = compare.latest_rows(
        used, lambda r: (compare.describe(r, others), compare._text(r[key])))
    if numeric_x:
        xs = sorted({r[key] for r in used if not math.isnan(r[key])})
    else:
        xs = sorted({compare._text(r[key]) for r in used})
    drawn = SweepPlot(metric=metric, key=key, x=list(xs))
    for row in sorted(chosen.values(), key=lambda r: (compare.describe(r, others), r["run"])):
        x = row[key] if numeric_x else compare._text(row[key])
        drawn.series.setdefault(compare.describe(row, others), []).append((x, row[metric]))
    labels = sorted(drawn.series)
    colours = distinct_colours(len(labels))
    header = compare.HEADERS.get(metric, metric)
    plt = pyplot()
    if numeric_x:
        width = COMPARE_WIDTH_IN
        fig, ax = plt.subplots(figsize=(width, 4.2), constrained_layout=True)
        handles = []
        for k, label in enumerate(labels):
            points = sorted(drawn.series[label])
            line, = ax.plot([p[0] for p in points], [p[1] for p in points],
                            marker=MARKERS[k % len(MARKERS)], color=colours[k], label=label,
                            linestyle=LINE_STYLES[k % len(LINE_STYLES)])
            handles.append(line)
        ticks = _sparse_ticks(xs, width - 1.5)
        ax.set_xticks(ticks, [compare._text(x) for x in ticks])
        ax.set_xlabel(key)
        ax.set_ylabel(header)
        ax.grid(True, alpha=0.3)
    else:
        fig, ax, width = _bar_figure(plt, len(xs) * len(labels), xs)
        series = {label: dict(drawn.series[label]) for label in labels}
        handles = _horizontal_bars(ax, xs, series, colours, "%.3g")
        ax.set_ylabel(key)
        ax.set_xlabel(header)
    notes = [n for n in (compare.shared_context(used, fixed),) if n]
    if repeats:
        notes.append(f"{repeats} repeated run(s): latest drawn")
    if len(scored) > len(used):
        notes.append(f"{len(scored) - len(used)} run(s) without a {key} left out")
    ax.set_title(_wrap(f"{header} against {key}" + ("\n" + "; ".join(notes) if notes else ""),
                       width), fontsize=9)
    if len(labels) > 1 or others:
        legend, extra = _legend_below(fig, handles, labels,
                                      ", ".join(others) if others else None, width)
        fig.set_figheight(fig.get_figheight() + extra)
    return fig, drawn


def plot_sweep(rows: Sequence[dict[str, Any]], metric: str, key: str,
               path: str | Path | io.BytesIO, dpi: int = 120) -> SweepPlot | None:
    """``metric`` against the swept ``key``: a line per combination of the other varying
    keys (scene included) for a numeric key, grouped horizontal bars for any other key.

    Series differ in colour (:func:`distinct_colours`) and, for lines, in marker and line
    style; the legend is under the axes, in columns; the numeric axis labels the swept
    values that do not crowd each other.

    Args:
        rows: rows of :func:`orientflow.compare.collect`.
        metric, key: column names as :func:`orientflow.compare.resolve_column` accepts,
            e.g. ``e_a`` and ``law.lam_a``, or ``solve_s`` and ``scheme``.
        path: the PNG to write (or a binary buffer).

    Returns:
        The :class:`SweepPlot` drawn, or None (nothing written) without a completed row
        with a value of ``metric``.

    Raises:
        ValueError: ``metric`` or ``key`` is not a column, or ``metric`` not a number.
    """
    made = sweep_figure(rows, metric, key)
    if made is None:
        return None
    fig, drawn = made
    _save_png(pyplot(), fig, path, dpi)
    return drawn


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
