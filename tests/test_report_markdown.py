"""The one markdown-table writer: pipe tables whose cells cannot break a row."""
import numpy as np
import pandas as pd

from riskpred.report.markdown import frame_markdown, markdown_table


def test_frame_markdown_shows_missing_values_as_a_dash():
    frame = pd.DataFrame({"a": [1.23456, np.nan], "b": ["x|y", None], "c": pd.array([2, None], dtype="Int64")})
    assert frame_markdown(frame, 2) == "| a | b | c |\n|---|---|---|\n| 1.23 | x\\|y | 2 |\n| - | - | - |\n"
    assert markdown_table(["a|b"], [["`x`"]]) == ["| a\\|b |", "|---|", "| `x` |"]  # header cells escaped too
