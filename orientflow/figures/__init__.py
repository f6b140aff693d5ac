"""Every figure orientflow draws, as PNG with matplotlib's Agg backend, by subject:

* :mod:`~orientflow.figures.scenes`: the maps of a run's scenes (``output.plots``: angles,
  glyphs, error maps, ordering) and :data:`PLOTS`, the names a run may ask for;
* :mod:`~orientflow.figures.fits`: a fit's convergence, the profiles and bootstrap pairs of
  its uncertainty checks, the homogeneous start, and :func:`draw_run_figure` (the figures a
  workflow returns);
* :mod:`~orientflow.figures.runs`: many runs (``orientflow-compare``): E_A per scene and
  configuration, a metric against a swept key;
* :mod:`~orientflow.figures.layout`: the layout of the scene maps (margins from measured
  text extents, no constrained layout);
* :mod:`~orientflow.figures.style`: the backend (matplotlib imported without its help-text
  tables), the palette and saving, shared by all.

This package re-exports the public names for users and the app; modules of orientflow
import the submodule.
"""

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from orientflow.figures.fits import (
        OBJECTIVE_NAMES,
        draw_run_figure,
        objective_label,
        plot_bootstrap_pairs,
        plot_convergence,
        plot_convergence_files,
        plot_homogeneous_start,
        plot_profiles,
    )
    from orientflow.figures.runs import (
        SweepPlot,
        comparison_figure,
        distinct_colours,
        plot_comparison,
        plot_sweep,
        sweep_figure,
        sweep_file_name,
    )

from orientflow.figures.scenes import (
    PLOTS,
    check_plot_names,
    convention,
    glyph_nodes,
    measured_tensor,
    not_solved_colour,
    plot_angles,
    plot_errors,
    plot_glyphs,
    plot_ordering,
)
from orientflow.figures.style import LINE_COLOURS, OKABE_ITO, pyplot

__all__ = ["LINE_COLOURS", "OBJECTIVE_NAMES", "OKABE_ITO", "PLOTS", "SweepPlot",
           "check_plot_names", "comparison_figure", "convention", "distinct_colours",
           "draw_run_figure", "glyph_nodes", "measured_tensor", "not_solved_colour",
           "objective_label", "plot_angles", "plot_bootstrap_pairs", "plot_comparison",
           "plot_convergence", "plot_convergence_files", "plot_errors", "plot_glyphs",
           "plot_homogeneous_start", "plot_ordering", "plot_profiles", "plot_sweep",
           "pyplot", "sweep_figure", "sweep_file_name"]

# The fit and many-run figures load on first use: they import the fitting layer's
# uncertainty modules and the run table, which a run without a fit (or a scene map) need
# not pay (docs/speed.md).
_ON_FIRST_USE = {**dict.fromkeys(("OBJECTIVE_NAMES", "draw_run_figure", "objective_label",
                                  "plot_bootstrap_pairs", "plot_convergence",
                                  "plot_convergence_files", "plot_homogeneous_start",
                                  "plot_profiles"), "orientflow.figures.fits"),
                 **dict.fromkeys(("SweepPlot", "comparison_figure", "distinct_colours",
                                  "plot_comparison", "plot_sweep", "sweep_figure",
                                  "sweep_file_name"), "orientflow.figures.runs")}


def __getattr__(name: str) -> Any:
    if name in _ON_FIRST_USE:
        return getattr(importlib.import_module(_ON_FIRST_USE[name]), name)
    raise AttributeError(f"module 'orientflow.figures' has no attribute {name!r}")
