"""The size of the book's figures: drawn at the width they are shown, text readable there.

The book's text column at a 1280 px window shows a cell's figure 672 CSS px
wide (7.0 in at 96 px per inch). A figure drawn wider is scaled down with its
text: a 17 in figure's 10 pt labels become 4 pt. Every figure of the package
is therefore ``TEXT_WIDTH_IN`` wide (shown at its own size) and writes
no text smaller than ``MIN_FONT_PT``; several panels go in rows of at most
``columns``. ``riskpred check-book`` measures the result in a browser.
"""
from __future__ import annotations

import math

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.text import Text

# in: a figure's width: within the 7.0 in (672 px) the book shows it at, with room for the
# notebook's tight bounding box, which adds its padding around the figure
TEXT_WIDTH_IN = 6.4
FIGURE_DPI = 100  # pixels per inch of the figures as notebooks render them (the PNG's width / TEXT_WIDTH_IN)
MIN_FONT_PT = 9.0  # pt: the smallest text a figure writes (ticks, legends, notes)

def page_figure(panels: int = 1, columns: int = 2, panel_height_in: float = 3.2) -> tuple[Figure, list[Axes]]:
    """A figure ``TEXT_WIDTH_IN`` wide with ``panels`` axes in rows of at most
    ``columns``, each row ``panel_height_in`` tall (constrained layout); the
    axes in reading order (unused grid cells are not drawn)."""
    if panels < 1 or columns < 1:
        raise ValueError(f"page_figure: expected panels >= 1 and columns >= 1, got {panels} and {columns}")
    columns = min(columns, panels)
    rows = math.ceil(panels / columns)
    fig = Figure(figsize=(TEXT_WIDTH_IN, panel_height_in * rows), dpi=FIGURE_DPI, layout="constrained")
    grid = np.atleast_1d(fig.subplots(rows, columns, squeeze=False)).ravel()
    for ax in grid[panels:]:
        ax.remove()
    return fig, list(grid[:panels])


def smallest_text_pt(fig: Figure) -> float:
    """The smallest font size (pt) of the visible text of ``fig`` (titles,
    labels, ticks, legends, notes); inf when it has none. The tests hold every
    figure of the package to ``MIN_FONT_PT``."""
    fig.canvas.draw()  # tick labels get their text when drawn
    texts = list(fig.findobj(Text))
    for ax in fig.axes:  # findobj meets the axes' tick templates, not the drawn tick labels
        texts += [*ax.get_xticklabels(), *ax.get_yticklabels()]
    sizes = [t.get_fontsize() for t in texts if t.get_visible() and t.get_text().strip()]
    return min(sizes, default=math.inf)
