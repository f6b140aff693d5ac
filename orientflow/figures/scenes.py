"""The figures of a run's scenes (``output.plots``), after thesis Figs. 4.2-4.7:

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
"""

from __future__ import annotations

import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from orientflow.errors import ConfigError
from orientflow.figures.style import (
    MEASUREMENT_COLOUR,
    MODEL_COLOUR,
    agg_figure,
    save_png,
    unhinted_text,
)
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
    # y=1.0: a title at a fixed height (the layout leaves room for it), not matplotlib's
    # automatic one, which measures the ticks again.
    ax.set_title(title, fontsize=10, y=1.0)
    _decorate(ax, scene)
    return image


def _figure(n_panels: int, n_bars: int, dpi: int) -> tuple[Any, list[Any], list[Any]]:
    """``(figure, panel axes, colour-bar axes)``: an Agg figure at ``dpi`` with
    ``n_panels`` map axes and ``n_bars`` colour-bar axes, placed later by :func:`_finish`."""
    fig = agg_figure(8.0, 6.0, dpi)
    axes = [fig.add_axes((0.0, 0.0, 1.0, 1.0)) for _ in range(n_panels)]
    bars = [fig.add_axes((0.0, 0.0, 1.0, 1.0), label="<colorbar>") for _ in range(n_bars)]
    return fig, axes, bars


def _finish(fig: Any, axes: Sequence[Any], bars: Sequence[Any], scene: Scene, what: str,
            solution: Solution | None = None, caption: str = "",
            extra_handles: Sequence[Any] = (), bar_per_panel: bool = False) -> None:
    """Lay the figure out around its filled panels (:mod:`orientflow.figures.layout`): on
    top the scene, ``what``, the law and the scheme; below the legend (window, outlet,
    ``extra_handles``) with ``caption`` as its title, wrapped to the figure's width.
    Without a colour bar per panel, the panels after the first show no y labels."""
    if not bar_per_panel:
        # Side by side with nothing between them, the panels share the first one's y axis
        # labels (the same rows of the same scene).
        for ax in axes[1:]:
            ax.tick_params(axis="y", labelleft=False)
            ax.set_ylabel("")
    # Imported where a figure is drawn: the app imports this module for check_plot_names in
    # every run, and layout's dataclasses cost about 8 ms of CPU a minimal run never uses.
    from orientflow.figures import layout

    row = layout.row_layout(fig, axes, bars, bar_per_panel=bar_per_panel)
    characters = row.characters(what, 10)
    title = "\n".join(textwrap.fill(line, characters) for line in
                      _title(scene, what, solution, width=characters).split("\n"))
    suptitle = fig.suptitle(title, fontsize=10)
    handles = [*extra_handles, *_legend_handles(scene)]
    # The caption is the legend's title: one block under the maps, nothing over the data.
    legend_title = (textwrap.fill(caption, row.characters(caption, 8)) if caption else None)
    for columns in range(len(handles), 0, -1):
        legend = fig.legend(handles=handles, loc="lower center", ncols=columns, fontsize=8,
                            frameon=False, title=legend_title, title_fontsize=8,
                            borderaxespad=0.0)
        wide = legend.get_window_extent(row.measure.renderer).width / fig.dpi
        if columns == 1 or wide <= row.width - 2 * layout.EDGE_IN:
            break
        legend.remove()
    legend.get_title().set_color("0.25")
    layout.place(fig, row, suptitle, legend)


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


@unhinted_text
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
    fig, axes, bars = _figure(len(panels), 1, dpi)
    for ax, (what, theta, mask) in zip(axes, panels, strict=True):
        image = _map_panel(ax, scene, theta, mask, what, "twilight_shifted", -90.0, 90.0)
    bar = fig.colorbar(image, cax=bars[0],
                       label="symmetry-axis angle theta (deg; + turns x towards y, down)")
    bar.set_ticks(np.arange(-90, 91, 30))
    _finish(fig, axes, bars, scene, "principal angle of the symmetry axis "
            f"({not_solved_colour('twilight_shifted')[1]}: not solved)", solution=solution,
            caption=convention(scene))
    return save_png(None, fig, path, dpi)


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


@unhinted_text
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
    fig, axes, _ = _figure(len(panels), 0, dpi)
    for ax, (what, layers) in zip(axes, panels, strict=True):
        for (polygons, _), colour, filled in layers:
            if filled:
                ax.add_collection(PolyCollection(list(polygons), facecolors=colour,
                                                 edgecolors="none", alpha=0.6))
            else:
                ax.add_collection(PolyCollection(list(polygons), facecolors="none",
                                                 edgecolors=colour, linewidths=1.1))
        ax.set_xlim(scene.x[0] - scene.dx, scene.x[-1] + scene.dx)
        ax.set_title(f"{what}\n({layers[0][0][1]})", fontsize=9, y=1.0)
        _decorate(ax, scene)
    _finish(fig, axes, [], scene, f"2D tensor ovals of {n_nodes} nodes: semi-axes along the "
            "eigenvectors, proportional to the eigenvalues", solution=solution,
            caption=convention(scene), extra_handles=handles)
    return save_png(None, fig, path, dpi)


@unhinted_text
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
    fig, axes, bars = _figure(2, 2, dpi)
    image = _map_panel(axes[0], scene, err, scored, f"Err term (sum {scores.err:.4g})",
                       "viridis", 0.0, float(max(err[scored].max(initial=0.0), 1e-12)))
    fig.colorbar(image, cax=bars[0], label="|dtheta|/(2 pi) + |dzeta| (dimensionless)")
    image = _map_panel(axes[1], scene, e_a, scored,
                       f"E_A term (mean {100 * scores.e_a:.2f} %)", "magma", 0.0,
                       float(max(e_a[scored].max(initial=0.0), 1e-12)))
    fig.colorbar(image, cax=bars[1], label="|T_exp - T_model|_F / |T_exp|_F (%)")
    _finish(fig, axes, bars, scene, "model against measurement per node (grey: not scored)",
            solution=solution, caption="Err (thesis eq. 3.3) sums its term over the scored "
            "nodes; E_A (eq. 4.5) is the mean of its term. " + convention(scene),
            bar_per_panel=True)
    return save_png(None, fig, path, dpi)


@unhinted_text
def plot_ordering(scene: Scene, solution: Solution, scores: Scores | None, path: str | Path, *,
                  dpi: int = 120) -> bool:
    """2D ordering maps (eigenvalue gap, 0 isotropic .. 1 aligned), measurement and model."""
    panels = [("model", ordering_2d(project_2d(solution.A)), solution.valid)]
    T_measured = measured_tensor(scene)
    if T_measured is not None:
        panels.insert(0, ("measurement", ordering_2d(T_measured),
                          _measured_mask(scene)))
    fig, axes, bars = _figure(len(panels), 1, dpi)
    for ax, (what, values, mask) in zip(axes, panels, strict=True):
        image = _map_panel(ax, scene, values, mask, what, "cividis", 0.0, 1.0)
    fig.colorbar(image, cax=bars[0],
                 label="2D ordering zeta (eigenvalue gap; 0 isotropic, 1 aligned)")
    _finish(fig, axes, bars, scene, f"2D ordering ({not_solved_colour('cividis')[1]}: not "
            "solved)", solution=solution, caption=convention(scene))
    return save_png(None, fig, path, dpi)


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
