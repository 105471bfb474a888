"""The field's standard metrics beside the paper's: one table per horizon.

Rows are (node type, scheme); columns are minADE_k / minFDE_k over the first k
samples (m), the 2 m miss rate of the most-likely path and of the first k
samples (%), the off-road rate of the samples and of the most-likely path (%,
vehicles only) and the most-likely and constant-velocity FDE for reference.
Each value is the mean over seeds of a seed's mean over its examples; the
seed standard deviation (ddof 1; NaN with one seed) sits in a frame beside it.
"""
from __future__ import annotations

from dataclasses import dataclass

import pandas as pd

from riskpred.report.slices import ordered_schemes

# result column -> (label, scale): rates are shown in %
STANDARD_METRICS = {
    "min_ade_1": ("minADE_1 (m)", 1.0), "min_ade_5": ("minADE_5 (m)", 1.0), "min_ade_10": ("minADE_10 (m)", 1.0),
    "min_fde_1": ("minFDE_1 (m)", 1.0), "min_fde_5": ("minFDE_5 (m)", 1.0), "min_fde_10": ("minFDE_10 (m)", 1.0),
    "miss_ml": ("miss 2 m, ML (%)", 100.0), "miss_1": ("miss 2 m, k=1 (%)", 100.0),
    "miss_5": ("miss 2 m, k=5 (%)", 100.0), "miss_10": ("miss 2 m, k=10 (%)", 100.0),
    "off_road": ("off-road, samples (%)", 100.0), "off_road_ml": ("off-road, ML (%)", 100.0),
    "fde_ml": ("FDE ML (m)", 1.0), "fde_cv": ("FDE const. vel. (m)", 1.0),
}


@dataclass
class StandardTable:
    horizon_s: float
    mean: pd.DataFrame  # [(node_type, scheme), metric label]
    seed_std: pd.DataFrame  # same shape
    seeds: pd.Series  # [(node_type, scheme)] seeds behind each row
    examples: pd.Series  # [(node_type, scheme)] examples per seed (the first seed's count)


def standard_table(results: pd.DataFrame, horizon_s: float) -> StandardTable:
    """The standard metrics of ``results`` (per-example table with the
    columns of ``riskpred.experiments.metric_columns``) at ``horizon_s``;
    a metric the table lacks is left out, a node type without it (off-road
    for pedestrians) is NaN."""
    part = results[results["horizon_s"] == horizon_s]
    if part.empty:
        raise ValueError(f"standard_table: no rows at horizon {horizon_s:g} s; have "
                         f"{sorted(results['horizon_s'].unique())}")
    columns = [c for c in STANDARD_METRICS if c in part]
    if not columns:
        raise ValueError(f"standard_table: the result table has none of {list(STANDARD_METRICS)}")
    per_seed = part.groupby(["node_type", "scheme", "seed"])[columns].mean()
    counts = part.groupby(["node_type", "scheme", "seed"]).size()
    grouped = per_seed.groupby(level=["node_type", "scheme"])
    mean, std = grouped.mean(), grouped.std(ddof=1)
    order = [(nt, s) for nt in sorted(mean.index.unique("node_type"))
             for s in ordered_schemes(mean.loc[nt].index)]
    scales = pd.Series({c: STANDARD_METRICS[c][1] for c in columns})
    labels = {c: STANDARD_METRICS[c][0] for c in columns}

    def shaped(frame: pd.DataFrame) -> pd.DataFrame:
        return (frame.loc[order, columns] * scales).rename(columns=labels)

    seeds = per_seed.groupby(level=["node_type", "scheme"]).size().loc[order]
    examples = counts.groupby(level=["node_type", "scheme"]).first().loc[order]
    return StandardTable(horizon_s, shaped(mean), shaped(std), seeds, examples)


def formatted(table: StandardTable, decimals: int = 2) -> pd.DataFrame:
    """``mean ± seed std`` strings (just the mean with one seed), for display as
    narrow as the text column: one row per measure (the seeds and the examples
    per seed first), one column per node type and scheme."""
    def cell(m: float, s: float) -> str:
        if pd.isna(m):
            return "n/a"
        return f"{m:.{decimals}f}" if pd.isna(s) else f"{m:.{decimals}f} ± {s:.{decimals}f}"

    body = pd.DataFrame({c: [cell(m, s) for m, s in zip(table.mean[c], table.seed_std[c])]
                         for c in table.mean.columns}, index=table.mean.index)
    body.insert(0, "examples", table.examples.to_numpy())
    body.insert(0, "seeds", table.seeds.to_numpy())
    shown = body.T
    shown.index.name = "measure at the horizon"
    return shown


def single_sample_tails(results: pd.DataFrame, horizon_s: float, far_m: tuple[float, ...] = (20.0, 100.0)
                        ) -> pd.DataFrame:
    """How far off one sampled trajectory lands, beyond its mean: per node
    type, scheme and seed, the median, 99th percentile and maximum of
    ``min_fde_1`` (the first sample's FDE at ``horizon_s``, m) and the share of
    examples (%) where it misses by more than each of ``far_m``. A mean
    minFDE_1 far above its median comes from a few samples thrown far away
    (a control drawn from a very wide Gaussian, integrated through the
    dynamics); those also spread the KDE of the 2000 samples thin, so they
    belong beside the KDE NLL."""
    part = results[results["horizon_s"] == horizon_s]
    if part.empty or "min_fde_1" not in part:
        raise ValueError(f"single_sample_tails: no min_fde_1 at horizon {horizon_s:g} s")
    keys = ["node_type", "scheme", "seed"]
    grouped = part.groupby(keys)["min_fde_1"]
    table = pd.DataFrame({"examples": grouped.size(), "mean (m)": grouped.mean(), "median (m)": grouped.median(),
                          "99th percentile (m)": grouped.quantile(0.99), "max (m)": grouped.max()})
    for far in far_m:
        table[f"> {far:g} m (%)"] = 100.0 * (part["min_fde_1"] > far).groupby([part[k] for k in keys]).mean()
    order = [(nt, s, seed) for nt in sorted(table.index.unique("node_type"))
             for s in ordered_schemes(table.loc[nt].index.unique("scheme"))
             for seed in sorted(table.loc[(nt, s)].index)]
    return table.loc[order]
