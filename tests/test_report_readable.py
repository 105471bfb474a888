"""report.readable: a table's presentation changes, its rows and values do not."""
import numpy as np
import pandas as pd

from riskpred.report.readable import readable, words


def test_columns_in_words_fixed_decimals_and_row_labels_instead_of_numbers():
    frame = pd.DataFrame({"scheme": ["baseline", "location_risk"], "seed": [0, 1], "train_hours": [2.0, np.nan],
                          "difference": [-0.7606, 0.00012], "running": [False, True]})
    shown = readable(frame, index=["scheme", "seed"])
    assert list(shown.index.names) == ["scheme", "seed"] and list(shown.index) == [("baseline", 0),
                                                                                  ("location_risk", 1)]
    assert list(shown.columns) == ["training (h)", "difference", "in training now"]
    assert shown["difference"].tolist() == ["-0.76", "0.00"] and shown["training (h)"].tolist() == ["2.00", "-"]
    assert shown["in training now"].tolist() == ["no", "yes"]
    assert readable(frame).index.name == "scheme"  # the first column labels the rows by default
    assert words(("fde_ml", "3s")) == "most-likely FDE (m) 3s" and words("min_fde_1") == "min fde 1"
