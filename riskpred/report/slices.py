"""Slices of the per-example result table (``schema.results``) and paired comparisons.

Vehicle speed slices: ``all``; ``stat`` = path length (first history to last
future step) < 1 m; ``no-stat`` = the rest; ``>14m/s`` = maximum history speed
> 14 m/s. Location categories by the example's heatmap weight, with edges as
parameters (default the quarters of [1, 10]: 3.25, 5.5, 7.75): vehicles
``L`` = w < 3.25, ``M`` = 3.25 <= w < 5.5, ``H`` = w >= 5.5 (3rd and 4th
quarter); pedestrians ``L`` = w < 3.25, ``H`` = the rest.

Paired comparisons match examples on (node_type, scene, t, agent, horizon_s);
a scheme trained with several seeds contributes the mean over its seeds per example.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from riskpred.report.bootstrap import BootstrapConfig, paired_bootstrap
from riskpred.risk.schemes import PAPER_SCHEMES
from riskpred.schema.results import RESULT_COLUMNS

EXAMPLE_KEYS = ("node_type", "scene", "t", "agent", "horizon_s")
METADATA_COLUMNS = ("map_name", "x", "y", "path_length", "max_hist_speed", "location_weight")
# m/s: an example whose history speed never exceeds this has a "standing" history (the latent and control
# diagnostics and the comparison with the released models split vehicles by it); the rest are "moving"
STANDING_SPEED_MPS = 0.5
SPEED_SLICES = ("all", "stat", "no-stat", ">14m/s")
VEHICLE_LOCATION_SLICES = ("all", "L", "M", "H")
PEDESTRIAN_LOCATION_SLICES = ("all", "L", "H")


@dataclass
class SliceConfig:
    stationary_path_length_m: float = 1.0  # stat: path length below this (m)
    high_speed_mps: float = 14.0  # high speed: max history speed above this (m/s)
    weight_edges: tuple[float, float, float] = (3.25, 5.5, 7.75)  # quarter edges of the weight range [1, 10]
    horizons_s: tuple[float, ...] = (1.0, 2.0, 3.0, 4.0)  # evaluation horizons (s)
    baseline: str = "baseline"  # the scheme every difference is taken against


def check_results(table: pd.DataFrame) -> None:
    missing = [c for c in RESULT_COLUMNS if c not in table.columns]
    if missing:
        raise ValueError(f"result table lacks columns {missing}; expected {list(RESULT_COLUMNS)}")


def ordered_schemes(schemes) -> list[str]:
    """The paper's four schemes first, in its order, then any others alphabetically."""
    present = set(schemes)
    return [s for s in PAPER_SCHEMES if s in present] + sorted(present - set(PAPER_SCHEMES))


def location_category(weight, node_type: str, edges: tuple[float, float, float] = (3.25, 5.5, 7.75)) -> np.ndarray:
    """Category [N] of each weight: vehicles L / M / H, pedestrians L / H (see the module docstring)."""
    w = np.asarray(weight, dtype=np.float64)
    if node_type == "VEHICLE":
        return np.where(w < edges[0], "L", np.where(w < edges[1], "M", "H"))
    return np.where(w < edges[0], "L", "H")


SLICE_LABEL_COLUMNS = ("speed_slice", "high_speed", "location_category")


def slice_labels(table: pd.DataFrame, config: SliceConfig | None = None) -> pd.DataFrame:
    """Each row's slice labels of Tables I-IV at ``config``'s thresholds
    (default: the paper's), for a reader of a result file who filters it
    without this package: ``speed_slice`` "stat" / "no-stat" (path length
    below / not below ``stationary_path_length_m``), ``high_speed`` (maximum
    history speed above ``high_speed_mps``; the ">14m/s" column), and
    ``location_category`` L / M / H for vehicles, L / H for pedestrians
    (Table I slices vehicles by speed; the speed labels are given for every
    row). The tables recompute the slices from the raw columns, so other
    thresholds need no new file."""
    config = config or SliceConfig()
    category = np.empty(len(table), dtype=object)
    node_types = table["node_type"].to_numpy()
    weights = table["location_weight"].to_numpy(np.float64)
    for node_type in np.unique(node_types):
        rows = node_types == node_type
        category[rows] = location_category(weights[rows], node_type, config.weight_edges)
    speed = slice_masks(table, "VEHICLE", "speed", config)  # the speed slices do not depend on the node type
    return pd.DataFrame({"speed_slice": np.where(speed["stat"], "stat", "no-stat"), "high_speed": speed[">14m/s"],
                         "location_category": category}, index=table.index)


def slice_masks(examples: pd.DataFrame, node_type: str, kind: str, config: SliceConfig) -> dict[str, np.ndarray]:
    """Boolean masks over ``examples`` rows: ``kind`` "speed" (Table I) or "location" (Tables II-IV)."""
    if kind == "speed":
        stat = examples["path_length"].to_numpy() < config.stationary_path_length_m
        return {"all": np.ones(len(examples), bool), "stat": stat, "no-stat": ~stat,
                ">14m/s": examples["max_hist_speed"].to_numpy() > config.high_speed_mps}
    if kind == "location":
        category = location_category(examples["location_weight"].to_numpy(), node_type, config.weight_edges)
        names = VEHICLE_LOCATION_SLICES if node_type == "VEHICLE" else PEDESTRIAN_LOCATION_SLICES
        return {n: (np.ones(len(examples), bool) if n == "all" else category == n) for n in names}
    raise ValueError(f"slice kind must be 'speed' or 'location', got {kind!r}")


def per_example(table: pd.DataFrame, metric: str, node_type: str, horizon_s: float) -> pd.DataFrame:
    """One row per example at ``horizon_s``: metadata columns plus one ``metric`` column per scheme.

    Schemes lacking an example hold NaN there; several seeds are averaged.
    """
    check_results(table)
    if metric not in table.columns:
        raise ValueError(f"result table has no metric column {metric!r}")
    rows = table[(table["node_type"] == node_type) & np.isclose(table["horizon_s"], horizon_s)]
    keys = list(EXAMPLE_KEYS)
    values = rows.groupby(keys + ["scheme"], sort=True)[metric].mean().unstack("scheme")  # [examples, schemes]
    meta = rows.groupby(keys, sort=True)[list(METADATA_COLUMNS)].first()
    wide = meta.join(values)
    wide.columns.name = None
    return wide.reset_index()


def paired_difference(examples: pd.DataFrame, scheme: str, baseline: str) -> np.ndarray:
    """Per-example ``scheme - baseline`` [n] over the rows where both are present."""
    if scheme not in examples.columns or baseline not in examples.columns:
        raise ValueError(f"paired_difference: need columns {scheme!r} and {baseline!r}")
    diff = examples[scheme].to_numpy(np.float64) - examples[baseline].to_numpy(np.float64)
    return diff[np.isfinite(diff)]


def binned_difference(table: pd.DataFrame, scheme: str, column: str, edges, node_type: str,
                      horizon_s: float = 3.0, metric: str = "fde_ml", baseline: str = "baseline",
                      bootstrap: BootstrapConfig | None = None) -> pd.DataFrame:
    """Mean paired difference to the baseline per bin of ``column`` (Fig. 3).

    Bins are ``[edges[i], edges[i+1])``, the last one closed. Columns: bin_low,
    bin_high, n, mean_diff, ci_low, ci_high (95 % paired bootstrap by default).
    """
    bootstrap = bootstrap or BootstrapConfig()
    examples = per_example(table, metric, node_type, horizon_s)
    edges = np.asarray(edges, dtype=np.float64)
    values = examples[column].to_numpy(np.float64)
    which = np.clip(np.searchsorted(edges, values, side="right") - 1, 0, len(edges) - 2)
    inside = (values >= edges[0]) & (values <= edges[-1])
    rows = []
    for i in range(len(edges) - 1):  # one pass per bin, each vectorized
        diff = paired_difference(examples[inside & (which == i)], scheme, baseline)
        res = paired_bootstrap(diff, bootstrap, key=f"{scheme}|{column}|{node_type}|{horizon_s}|{i}")
        rows.append({"bin_low": edges[i], "bin_high": edges[i + 1], "n": res.n, "mean_diff": res.mean,
                     "ci_low": res.low, "ci_high": res.high})
    return pd.DataFrame(rows)


def map_bin_difference(table: pd.DataFrame, scheme: str, grid, map_name: str, node_type: str = "VEHICLE",
                       horizon_s: float = 3.0, metric: str = "fde_ml",
                       baseline: str = "baseline") -> tuple[np.ndarray, np.ndarray]:
    """Per grid bin (Fig. 1c): (mean paired difference [n_y, n_x], NaN where empty; counts [n_y, n_x]).

    Examples are placed by their raw current position (x, y) on ``map_name``.
    """
    examples = per_example(table, metric, node_type, horizon_s)
    examples = examples[examples["map_name"] == map_name]
    if scheme not in examples.columns or baseline not in examples.columns:
        raise ValueError(f"map_bin_difference: no {scheme!r} and {baseline!r} results on map {map_name!r}")
    diff = examples[scheme].to_numpy(np.float64) - examples[baseline].to_numpy(np.float64)
    row, col, inside = grid.cell_index(examples[["x", "y"]].to_numpy(np.float64))
    keep = inside & np.isfinite(diff)
    flat = row[keep] * grid.n_x + col[keep]
    size = grid.n_x * grid.n_y
    counts = np.bincount(flat, minlength=size)
    sums = np.bincount(flat, weights=diff[keep], minlength=size)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(counts > 0, sums / counts, np.nan)
    return mean.reshape(grid.shape), counts.reshape(grid.shape)
