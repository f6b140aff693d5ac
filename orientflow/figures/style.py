"""What every orientflow figure shares: matplotlib on the Agg backend (:func:`pyplot`), the
colour-blind-safe palette (Okabe-Ito) and saving a figure."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

# Figure width per map panel, inches; the height follows the grid's aspect ratio.
PANEL_WIDTH_IN = 4.2

# Okabe & Ito's colour-blind-safe palette (blue, vermillion, bluish green, orange, reddish
# purple, sky blue, yellow, black), for lines and bars of every orientflow figure.
OKABE_ITO = ("#0072B2", "#D55E00", "#009E73", "#E69F00", "#CC79A7", "#56B4E9", "#F0E442",
             "#000000")
# Lines: the palette without its yellow, which is too light on white for a thin line.
LINE_COLOURS = tuple(c for c in OKABE_ITO if c != "#F0E442")
MODEL_COLOUR, MEASUREMENT_COLOUR = OKABE_ITO[0], OKABE_ITO[1]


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



def save_png(plt: Any, fig: Any, path: str | Path | io.BytesIO, dpi: int) -> bool:
    """Write ``fig`` as PNG to ``path`` (a file or a buffer) and close it; True."""
    fig.savefig(path, dpi=dpi, format="png")
    plt.close(fig)
    return True
