"""Markdown tables, the one writer behind every table the package prints as text.

Tables I-IV (``tables.to_markdown``), the committed results' README
(``results_index``) and the study's report page (``study_report``) are read in
a terminal, a note or GitHub's renderer, so they are pipe tables: a header
row, a ``|---|`` separator and one row per line. A ``|`` inside a cell would
end the cell early, so it is escaped.
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
import pandas as pd


def markdown_table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> list[str]:
    """The lines of a pipe table: ``header``, the separator, then ``rows``
    (cells as text, one list per row, each as long as ``header``)."""
    def line(cells: Sequence[str]) -> str:
        return "| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |"

    return [line(header), "|---" * len(header) + "|", *(line(row) for row in rows)]


def frame_markdown(frame: pd.DataFrame, decimals: int = 3) -> str:
    """A data frame as a markdown table: its columns as the header, floats at
    ``decimals`` places, NaN and missing values as ``-``; the index is not
    shown (reset it first to keep it)."""
    def cell(value) -> str:
        if value is None or value is pd.NA or (isinstance(value, (float, np.floating)) and not np.isfinite(value)):
            return "-"
        if isinstance(value, (float, np.floating)):
            return f"{value:.{decimals}f}"
        return str(value)

    rows = ([cell(v) for v in row] for row in frame.itertuples(index=False))
    return "\n".join(markdown_table([str(c) for c in frame.columns], rows)) + "\n"
