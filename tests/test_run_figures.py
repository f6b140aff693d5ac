"""The figures of a run beyond its maps: the ordering map's colour for nodes not solved,
the bootstrap pairs' legend and labels, the homogeneous start's one encoding of zeta."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.colors import to_rgb
from matplotlib.figure import Figure

from orientflow import figures
from orientflow.fitting.homogeneous_start import homogeneous_start
from orientflow.fitting.uncertainty import Bootstrap


@pytest.fixture
def drawn(monkeypatch):
    """The figures saved while the fixture is used (saved to a buffer, kept open)."""
    saved: list[Figure] = []
    original = Figure.savefig

    def keep(self, path, *args, **kwargs):
        saved.append(self)
        return original(self, path, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", keep)
    monkeypatch.setattr(figures.pyplot(), "close", lambda *a: None)
    yield saved
    for fig in saved:
        figures.pyplot().close(fig)


@pytest.mark.parametrize(("cmap", "distance"), [("cividis", 0.6), ("twilight_shifted", 0.45),
                                               ("viridis", 0.6)])
def test_not_solved_is_far_from_every_colour_of_its_map(cmap, distance):
    import matplotlib

    bad = np.array(to_rgb(figures.not_solved_colour(cmap)[0]))
    colours = matplotlib.colormaps[cmap](np.linspace(0, 1, 256))[:, :3]
    # cividis runs through neutral greys (0.5 at its middle), twilight_shifted is near-white
    # at 0 deg: light grey 0.85 was 0.47 and 0.02 away from them in RGB; white and green
    # are 0.69 and 0.50 away.
    assert np.linalg.norm(colours - bad, axis=1).min() > distance, cmap


def test_bootstrap_pairs_explain_their_marks_and_label_every_axis(drawn, tmp_path):
    rng = np.random.default_rng(0)
    boot = Bootstrap(parameter_names=["lam_a", "psi_c"], generating=np.array([0.5, 1.0]),
                     estimates=rng.normal([0.5, 1.0], 0.05, size=(30, 2)),
                     objective=np.ones(30), standard_errors=np.array([0.05, 0.05]),
                     sigma=[0.01], seed=0)
    figures.plot_bootstrap_pairs(boot, tmp_path / "b.png", truth=np.array([0.52, 0.98]))
    fig, = drawn
    legend = [t.get_text() for legend in fig.legends for t in legend.get_texts()]
    assert any("generating values" in text for text in legend)
    assert any("true values" in text for text in legend)
    histograms = [fig.axes[0], fig.axes[3]]
    assert [ax.get_xlabel() for ax in histograms] == ["lam_a", "psi_c"]
    assert all(ax.get_ylabel() == "refits" for ax in histograms)


def test_homogeneous_start_encodes_zeta_once(drawn, tmp_path):
    figures.plot_homogeneous_start(homogeneous_start(), tmp_path / "h.png")
    fig, = drawn
    colour_bars = [ax for ax in fig.axes if ax.get_label() == "<colorbar>"]
    assert len(colour_bars) == 1
    scale = colour_bars[0].collections or colour_bars[0].images
    assert scale is not None
    for ax in fig.axes[:2]:
        # Curves in the colour bar's colours (viridis), not the default cycle; the legend
        # names the orderings once, not one entry per curve.
        curves = [line for line in ax.get_lines() if line.get_linestyle() == "-"]
        assert len(curves) == 4
        assert all(line.get_color() not in figures.LINE_COLOURS for line in curves)
        assert len(ax.get_legend().get_texts()) == 3
