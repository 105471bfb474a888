"""The paper's findings, checked on the data at hand.

Each claim names a table cell (table, scheme, horizon, slice) and the sign the
paper reports for the scheme's difference to the baseline (lower is better
for FDE and KDE NLL, so an improvement is a negative difference). The
verdict comes from the paired-bootstrap interval of that difference:
``supported`` when the interval lies on the claimed side of 0, ``contradicted``
when it lies on the other side, ``not resolved`` when it contains 0.

The bootstrap interval only knows the noise of drawing test examples, not
that of training: a model trained with another seed differs too. A
difference no larger than ``noise_factor`` times its seed standard error is
reported as ``within seed noise`` whatever its interval. Two rules give that
standard error (``SeedNoise``):

- ``pooled`` (the default): the seed variance of a cell mean pooled over
  every scheme with at least two seeds in the cell (each weighted by its
  seeds less one, as in a one-way analysis of variance), times ``1 / n_scheme
  + 1 / n_baseline``, the standard error of a difference of two seed means.
  Every retrained model tells how far training moves a cell, whatever its
  scheme; two seeds of one scheme alone give an estimate with one degree of
  freedom, which can land near zero by chance.
- ``baseline``: the standard deviation of the baseline's cell mean over its
  seeds (the table's ``seed_std``): the spread of one baseline seed, from the
  baseline's seeds alone, for comparison.

Where no scheme (``pooled``) or not the baseline (``baseline``) has two seeds
in the cell, the rule has no estimate (NaN) and the interval alone decides.

Given the paper's own tables (``riskpred.report.paper_reference``), each row
also shows the paper's baseline, scheme value and difference in that cell, and
``paper_sign_agreement`` checks each claim's hand-given sign against them.
"""
from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np
import pandas as pd

from riskpred.report.bootstrap import interval_side
from riskpred.report.paper_reference import paper_differences
from riskpred.report.slices import ordered_schemes
from riskpred.report.tables import PaperTable
from riskpred.risk.schemes import PAPER_SCHEMES

BASELINE, LR, NS, LR_NS = PAPER_SCHEMES


@dataclass(frozen=True)
class Claim:
    text: str  # the finding, as the paper states it (paraphrased)
    table: str  # "I" .. "IV"
    scheme: str
    horizon_s: float
    slice: str
    improves: bool  # True: the paper reports a lower (better) value than the baseline


PAPER_CLAIMS = (
    Claim("Non-Stationary improves high-speed vehicles (Table I)", "I", NS, 4.0, ">14m/s", True),
    Claim("Non-Stationary improves non-stationary vehicles (Table I)", "I", NS, 3.0, "no-stat", True),
    Claim("Non-Stationary regresses stationary vehicles (Table I)", "I", NS, 3.0, "stat", False),
    Claim("Location-Risk+Non-Stationary improves non-stationary vehicles (Table I)", "I",
          LR_NS, 3.0, "no-stat", True),
    Claim("Location-Risk improves all vehicles (Table II)", "II", LR, 3.0, "all", True),
    Claim("Location-Risk improves vehicles in high-risk locations (Table II)", "II", LR, 3.0, "H", True),
    Claim("Location-Risk improves vehicle KDE NLL (Table III)", "III", LR, 3.0, "all", True),
    Claim("Non-Stationary improves vehicle KDE NLL (Table III)", "III", NS, 3.0, "all", True),
    Claim("Location-Risk improves pedestrians slightly (Table IV)", "IV", LR, 3.0, "all", True),
    Claim("Location-Risk improves pedestrians in high-risk locations (Table IV)", "IV", LR, 3.0, "H",
          True),
)


class SeedNoise(str, Enum):
    """How a claim's seed standard error is estimated (the module's docstring says why)."""
    POOLED = "pooled"
    BASELINE = "baseline"

    @classmethod
    def parse(cls, rule: SeedNoise | str) -> SeedNoise:
        """``rule`` as a member; a ValueError naming the choices otherwise."""
        try:
            return cls(rule)
        except ValueError:
            raise ValueError(f"noise: expected one of {', '.join(m.value for m in cls)}; got {rule!r}") from None


def seed_standard_error(table: PaperTable, scheme: str, column: tuple[float, str],
                        rule: SeedNoise | str = SeedNoise.POOLED) -> tuple[float, int]:
    """The seed standard error of ``scheme``'s difference to the baseline in
    ``column`` (the metric's unit) and the degrees of freedom behind it, by
    ``rule``; (NaN, 0) where no scheme of the cell has two seeds."""
    rule = SeedNoise.parse(rule)
    std, seeds = table.seed_std[column], table.seeds[column]
    if rule is SeedNoise.BASELINE:
        n = int(seeds[table.baseline])
        return (float(std[table.baseline]), n - 1) if n > 1 else (np.nan, 0)
    replicated = seeds[seeds > 1].index
    df = int((seeds[replicated] - 1).sum())
    if df == 0:
        return np.nan, 0
    variance = float(((seeds[replicated] - 1) * std[replicated] ** 2).sum()) / df
    return float(np.sqrt(variance * (1 / seeds[scheme] + 1 / seeds[table.baseline]))), df


def check_claims(tables: dict[str, PaperTable], claims: tuple[Claim, ...] = PAPER_CLAIMS,
                 noise_factor: float = 2.0, noise: SeedNoise | str = SeedNoise.POOLED,
                 paper: dict[str, pd.DataFrame] | None = None) -> pd.DataFrame:
    """One row per claim: the measured difference, its interval, the matched
    example count, the seed standard error of the difference by ``noise``
    (``seed_se``, NaN where no scheme has two seeds in the cell) with its
    degrees of freedom (``seed_df``), and the verdict. Claims whose cell is
    absent are skipped. With ``paper`` (``paper_reference.paper_tables``), the
    columns ``paper_baseline``, ``paper_value`` and ``paper_difference`` give
    the paper's numbers in the claim's cell (NaN where the paper lacks it)."""
    noise = SeedNoise.parse(noise)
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
        se, df = seed_standard_error(table, claim.scheme, column, noise)
        result = verdict(low, high, claim.improves)
        if np.isfinite(se) and abs(diff) <= noise_factor * se:
            result = "within seed noise"
        rows.append({"claim": claim.text, "horizon_s": claim.horizon_s, "slice": claim.slice, "examples": n,
                     "difference": diff, "ci_low": low, "ci_high": high, "seed_se": se, "seed_df": df,
                     "verdict": result})
        if paper is not None:
            rows[-1].update(_paper_cell(paper, claim))
    return pd.DataFrame(rows)


def _paper_cell(paper: dict[str, pd.DataFrame], claim: Claim, baseline: str = BASELINE) -> dict[str, float]:
    """The paper's baseline, scheme value and (rounded) difference in the claim's cell; NaN where absent."""
    table = paper.get(claim.table)
    column = (claim.horizon_s, claim.slice)
    if table is None or column not in table.columns or not {claim.scheme, baseline} <= set(table.index):
        return {"paper_baseline": np.nan, "paper_value": np.nan, "paper_difference": np.nan}
    diff = paper_differences({claim.table: table}, baseline)[claim.table]
    return {"paper_baseline": float(table.loc[baseline, column]), "paper_value": float(table.loc[claim.scheme, column]),
            "paper_difference": float(diff.loc[claim.scheme, column])}


def paper_sign_agreement(paper: dict[str, pd.DataFrame], claims: tuple[Claim, ...] = PAPER_CLAIMS) -> pd.DataFrame:
    """One row per claim: its hand-given sign (``improves``) against the
    paper's own difference in that cell. ``agrees`` is True / False, or
    ``None`` with ``note`` saying why where the paper's difference is 0 at its
    printed precision or the cell is not in the paper's tables."""
    rows = []
    for claim in claims:
        cell = _paper_cell(paper, claim)
        diff = cell["paper_difference"]
        if not np.isfinite(diff):
            agrees, note = None, "cell not in the paper's tables"
        elif diff == 0:
            agrees, note = None, "the paper's difference is 0 at its printed precision"
        else:
            agrees, note = bool((diff < 0) == claim.improves), ""
        rows.append({"claim": claim.text, "table": claim.table, "scheme": claim.scheme,
                     "horizon_s": claim.horizon_s, "slice": claim.slice, "improves": claim.improves, **cell,
                     "agrees": agrees, "note": note})
    return pd.DataFrame(rows)


def verdict(low: float, high: float, improves: bool) -> str:
    """supported / contradicted / not resolved, from a difference interval [low, high]."""
    side = interval_side(low, high)
    if side == 0:
        return "not resolved"
    return "supported" if (side < 0) == improves else "contradicted"


def verdict_counts(claims: pd.DataFrame) -> str:
    """How many findings got each verdict, most frequent first: e.g. ``4 supported,
    2 contradicted of 6 findings`` (``claims``: ``check_claims``)."""
    counts = claims["verdict"].value_counts()
    return ", ".join(f"{n} {v}" for v, n in counts.items()) + f" of {len(claims)} findings"


def seeds_evaluated(results: pd.DataFrame) -> str:
    """Which seeds of each scheme a result table holds, e.g. ``baseline 0, 1;
    location_risk 0`` (schemes in the paper's order, seeds ascending), so
    that a verdict says how many trainings stand behind it."""
    seeds = results.groupby("scheme")["seed"].unique()
    return "; ".join(f"{scheme} {', '.join(map(str, sorted(seeds[scheme])))}"
                     for scheme in ordered_schemes(seeds.index))


ANSWER_COLUMNS = ("finding", "at", "paper (nuScenes)", "sample city", "95 % interval", "verdict")


def answer_table(paper: dict[str, pd.DataFrame], checked: pd.DataFrame | None = None,
                 claims: tuple[Claim, ...] = PAPER_CLAIMS, decimals: int = 2) -> pd.DataFrame:
    """The chapter's answer, one row per finding of the paper (``ANSWER_COLUMNS``, text
    for reading): where (horizon and slice), the paper's difference to the baseline in
    that cell, the study's difference on the sample city with its 95 % interval, and
    the verdict of ``check_claims`` (``checked``); "not evaluated" where the study has
    no run of the scheme yet. Differences are scheme minus baseline (m, or nats for
    Table III: negative is better)."""
    done = {} if checked is None or checked.empty else checked.set_index("claim").to_dict("index")

    def number(value) -> str:
        return f"{value:+.{decimals}f}" if np.isfinite(value) else "-"

    rows = []
    for claim in claims:
        cell = _paper_cell(paper, claim)
        row = done.get(claim.text)
        rows.append({"finding": claim.text, "at": f"{claim.horizon_s:g} s, {claim.slice}",
                     "paper (nuScenes)": number(cell["paper_difference"]),
                     "sample city": number(row["difference"]) if row else "not evaluated",
                     "95 % interval": f"[{number(row['ci_low'])}, {number(row['ci_high'])}]" if row else "",
                     "verdict": row["verdict"] if row else ""})
    return pd.DataFrame(rows, columns=list(ANSWER_COLUMNS))
