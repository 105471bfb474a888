"""The paper's findings, checked on the data at hand.

Each claim names a table cell (table, scheme, horizon, slice) and the sign the
paper reports for the scheme's difference to the baseline (lower is better
for FDE and KDE NLL, so an improvement is a negative difference). The
verdict comes from the paired-bootstrap interval of that difference:
``holds`` when the interval lies on the claimed side of 0, ``contradicted``
when it lies on the other side, ``not resolved`` when it contains 0.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from riskpred.report.tables import PaperTable


@dataclass(frozen=True)
class Claim:
    text: str  # the finding, as the paper states it (paraphrased)
    table: str  # "I" .. "IV"
    scheme: str
    horizon_s: float
    slice: str
    improves: bool  # True: the paper reports a lower (better) value than the baseline


PAPER_CLAIMS = (
    Claim("Non-Stationary improves high-speed vehicles (Table I)", "I", "non_stationary", 4.0, ">14m/s", True),
    Claim("Non-Stationary improves non-stationary vehicles (Table I)", "I", "non_stationary", 3.0, "no-stat", True),
    Claim("Non-Stationary regresses stationary vehicles (Table I)", "I", "non_stationary", 3.0, "stat", False),
    Claim("Location-Risk+Non-Stationary improves non-stationary vehicles (Table I)", "I",
          "location_risk+non_stationary", 3.0, "no-stat", True),
    Claim("Location-Risk improves all vehicles (Table II)", "II", "location_risk", 3.0, "all", True),
    Claim("Location-Risk improves vehicles in high-risk locations (Table II)", "II", "location_risk", 3.0, "H", True),
    Claim("Location-Risk improves vehicle KDE NLL (Table III)", "III", "location_risk", 3.0, "all", True),
    Claim("Non-Stationary improves vehicle KDE NLL (Table III)", "III", "non_stationary", 3.0, "all", True),
    Claim("Location-Risk improves pedestrians slightly (Table IV)", "IV", "location_risk", 3.0, "all", True),
    Claim("Location-Risk improves pedestrians in high-risk locations (Table IV)", "IV", "location_risk", 3.0, "H",
          True),
)


def check_claims(tables: dict[str, PaperTable], claims: tuple[Claim, ...] = PAPER_CLAIMS) -> pd.DataFrame:
    """One row per claim: the measured difference, its interval, the matched
    example count and the verdict (claims whose cell is absent are skipped)."""
    rows = []
    for claim in claims:
        table = tables.get(claim.table)
        column = (claim.horizon_s, claim.slice)
        if table is None or claim.scheme not in table.diff.index or column not in table.diff.columns:
            continue
        diff = float(table.diff.loc[claim.scheme, column])
        low = float(table.ci_low.loc[claim.scheme, column])
        high = float(table.ci_high.loc[claim.scheme, column])
        n = int(table.diff_counts.loc[claim.scheme, column])
        rows.append({"claim": claim.text, "horizon_s": claim.horizon_s, "slice": claim.slice, "examples": n,
                     "difference": diff, "ci_low": low, "ci_high": high,
                     "verdict": verdict(low, high, claim.improves)})
    return pd.DataFrame(rows)


def verdict(low: float, high: float, improves: bool) -> str:
    """holds / contradicted / not resolved, from a difference interval [low, high]."""
    if not (np.isfinite(low) and np.isfinite(high)):
        return "not resolved"
    better, worse = high < 0, low > 0
    if better or worse:
        return "holds" if better == improves else "contradicted"
    return "not resolved"
