"""The paper's released nuScenes models beside the study on the sample city.

The released models were trained on nuScenes; the study's runs on the sample
city. Evaluated on the city's test examples, the released models meet a
domain they never saw (other maps, SUMO's traffic, other speeds), so the gap
between them and the study's run of the same scheme measures that shift, not
the schemes. It is paired by example (``report.slices.EXAMPLE_KEYS``): each
released model's most-likely FDE against the study's, averaged over the
study's evaluated seeds, on the examples both have. Both tables also hold
the constant-velocity FDE of every example, which depends on the data alone:
where it differs, the two were not evaluated on the same examples.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from riskpred.report.bootstrap import BootstrapConfig, interval_side, paired_bootstrap
from riskpred.report.slices import paired_difference, per_example

SHIFT_COLUMNS = ("scheme", "node_type", "examples", "study_seeds", "fde_released", "fde_study", "difference",
                 "low", "high", "verdict")
RELEASED = "released "  # prefix of the released models' scheme names in the joined table
SAME_DATA_TOLERANCE = 1e-6  # m: the constant-velocity FDE of one example in two tables of the same data


def shift_verdict(low: float, high: float) -> str:
    """The released model against the study's from the interval of their difference (m)."""
    return {-1: "released better", 1: "study better", 0: "not resolved"}[interval_side(low, high)]


def released_versus_study(released: pd.DataFrame, study: pd.DataFrame, horizon_s: float = 3.0,
                          config: BootstrapConfig | None = None) -> pd.DataFrame:
    """One row per scheme that both tables hold and node type (``SHIFT_COLUMNS``):
    the matched examples at ``horizon_s``, the study's evaluated seeds, the mean
    most-likely FDE of the released model and of the study's run (each example
    averaged over seeds first), the mean paired difference released - study
    with its bootstrap interval (m), and the verdict. Empty when the tables
    share no example (the released models evaluated on other data).
    ``ValueError`` when a shared example's constant-velocity FDE differs."""
    schemes = sorted(set(released["scheme"]) & set(study["scheme"])) if len(study) else []
    joined = pd.concat([released.assign(scheme=RELEASED + released["scheme"]), study], ignore_index=True)
    rows = []
    for node_type in sorted(set(released["node_type"])):
        fde = per_example(joined, "fde_ml", node_type, horizon_s)
        cv = per_example(joined, "fde_cv", node_type, horizon_s)
        for scheme in schemes:
            if scheme not in fde.columns or RELEASED + scheme not in fde.columns:
                continue
            shared = fde[scheme].notna() & fde[RELEASED + scheme].notna()
            if not shared.any():
                continue
            gap = float(np.max(np.abs(cv.loc[shared, scheme] - cv.loc[shared, RELEASED + scheme])))
            if gap > SAME_DATA_TOLERANCE:
                raise ValueError(f"released_versus_study: the constant-velocity FDE of {node_type} examples differs "
                                 f"by up to {gap:.3g} m between the released models' table and the study's; expected "
                                 "both evaluated on the same data")
            result = paired_bootstrap(paired_difference(fde[shared], RELEASED + scheme, scheme), config,
                                      key=f"shift/{scheme}/{node_type}/{horizon_s}")
            seeds = study[(study["scheme"] == scheme) & (study["node_type"] == node_type)]["seed"].nunique()
            rows.append({"scheme": scheme, "node_type": node_type, "examples": result.n, "study_seeds": seeds,
                         "fde_released": fde.loc[shared, RELEASED + scheme].mean(),
                         "fde_study": fde.loc[shared, scheme].mean(), "difference": result.mean,
                         "low": result.low, "high": result.high, "verdict": shift_verdict(result.low, result.high)})
    return pd.DataFrame(rows, columns=list(SHIFT_COLUMNS))
