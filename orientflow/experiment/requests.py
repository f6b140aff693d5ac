"""What a workflow asks the app to draw or write after a fit: the figure requests
(:data:`RunFigure`, drawn by :func:`orientflow.figures.fits.draw_run_figure`) and the fit's
:class:`UncertaintyReport` (formatted by :mod:`orientflow.uncertainty_report`).

Data only, returned in :class:`orientflow.experiment.run.RunOutcome`.  A module of its own
so that a run without a fit does not create these dataclasses: generating a dataclass's
methods costs 0.6-1.4 ms of CPU each (Python 3.11, one core of the shared machine), and the
five here were about 4 ms of ``import orientflow.app`` (tests/test_lazy_imports.py keeps
them out of it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from orientflow.fitting.homogeneous_start import HomogeneousStart
    from orientflow.fitting.results import FitResult
    from orientflow.fitting.uncertainty import Bootstrap, LocalUncertainty, Profile


@dataclass
class ConvergenceFigure:
    """Best objective against evaluations of ``fit``, titled ``title``."""

    fit: FitResult
    title: str
    file_name: str = "convergence.png"


@dataclass
class ProfilesFigure:
    """One panel per profile likelihood."""

    profiles: list[Profile]
    title: str
    file_name: str = "profiles.png"


@dataclass
class BootstrapFigure:
    """Pairs plot of the bootstrap refits, with the local ellipse of ``local``."""

    bootstrap: Bootstrap
    local: LocalUncertainty | None
    title: str
    file_name: str = "bootstrap_pairs.png"


@dataclass
class HomogeneousStartFigure:
    """The start law fitted to homogeneous steady states (like thesis Figs. 3.3, 3.4)."""

    start: HomogeneousStart
    file_name: str = "homogeneous_start.png"


RunFigure = ConvergenceFigure | ProfilesFigure | BootstrapFigure | HomogeneousStartFigure


@dataclass
class UncertaintyReport:
    """A fit's uncertainty report for the run directory (``uncertainty.md``), formatted by
    the app (:func:`orientflow.uncertainty_report.uncertainty_markdown`) from the fit's
    local uncertainty and the global checks stored on it.

    Attributes:
        fit: the fit (its ``uncertainty``, ``profiles`` and ``bootstrap``).
        label: what was fitted to what, for the title (``"LinearZeta on rice, lentil"``).
        replicates: the bootstrap replicates asked for (0: none).
    """

    fit: FitResult
    label: str
    replicates: int = 0
