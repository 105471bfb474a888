"""Tables as a reader sees them: column names in words with units, fixed decimals, no row numbers.

The package's tables keep short code names (``fde_ml``, ``train_hours``) for
the code that reads them; a chapter shows them through ``readable``, which
changes only their presentation: the same rows and values, the columns
renamed by ``COLUMN_WORDS``, every float at fixed decimals (never
``-7.606e-01``) and the first columns as row labels instead of row numbers.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

# code names of the package's table columns, in words with their units
COLUMN_WORDS = {
    "node_type": "agents",
    "examples": "examples",
    "state": "state",
    "epochs": "epochs",
    "planned": "planned epochs",
    "evaluated": "evaluated",
    "running": "in training now",
    "train_hours": "training (h)",
    "timed_epochs": "epochs timed",
    "eval_hours": "evaluation (h)",
    "fde_ml": "most-likely FDE (m)",
    "fde_cv": "constant-velocity FDE (m)",
    "fde_best": "best-of-20 FDE (m)",
    "ade_ml": "most-likely ADE (m)",
    "kde_nll": "KDE NLL (nats)",
    "difference": "difference",
    "low": "95 % interval, low",
    "high": "95 % interval, high",
    "verdict": "verdict",
    "seed_se": "seed standard error",
    "seed_df": "seed degrees of freedom",
    "prior_entropy": "prior entropy (nats)",
    "uniform_entropy": "uniform entropy (nats)",
    "prior_max": "largest prior probability",
    "log_likelihood": "log-likelihood (nats)",
    "max_hist_speed": "maximum history speed (m/s)",
    "location_weight": "location weight",
    "path_length": "path length (m)",
}


def words(name) -> str:
    """A column's name in words (``COLUMN_WORDS``; others as they are, ``_`` as spaces)."""
    if isinstance(name, tuple):
        return " ".join(words(part) for part in name if str(part))
    return COLUMN_WORDS.get(str(name), str(name).replace("_", " "))


def readable(frame: pd.DataFrame, decimals: int = 2, index: list[str] | None = None) -> pd.DataFrame:
    """``frame`` for display: columns and index names in words, floats as
    fixed-decimal text ("-" where missing), booleans as yes / no. A plain
    0..n-1 index gives way to the ``index`` columns as row labels (default:
    the first column), so that no row number is shown."""
    shown = frame.copy()
    if isinstance(shown.index, pd.RangeIndex) and len(shown.columns):
        shown = shown.set_index(index or [shown.columns[0]])
    for column in shown.columns:
        values = shown[column]
        if pd.api.types.is_bool_dtype(values):
            shown[column] = values.map({True: "yes", False: "no"})
        elif pd.api.types.is_float_dtype(values):
            shown[column] = ["-" if not np.isfinite(v) else f"{v:.{decimals}f}" for v in values.to_numpy(float)]
    shown.columns = [words(c) for c in shown.columns]
    shown.index = shown.index.set_names([None if n is None else words(n) for n in shown.index.names])
    return shown
