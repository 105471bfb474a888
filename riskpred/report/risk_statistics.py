"""Location-risk statistics of a dataset, for the data chapters and the
sample-city build: how a heatmap's counts spread over its bins (beside the
paper's released maps), how many test examples fall into each location-risk
category, and how often vehicles brake in the high- against the low-risk
bins (the mechanism the location-risk weights feed on). Weights are the
heatmap's (1-10), speeds in m/s, steps at 2 Hz."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pandas as pd

from riskpred.data.config import nuscenes_config
from riskpred.data.examples import ExampleBuilder
from riskpred.report.slices import SliceConfig, location_category
from riskpred.risk.paper_counts import top_bin_share as counts_top_share

LOCATION_EDGES = SliceConfig.weight_edges  # weight edges of the L / M / H location categories
STATIONARY_PATH_M = SliceConfig.stationary_path_length_m  # the paper's stat slice: a shorter path (m)

HIGH_WEIGHT = LOCATION_EDGES[0]  # bins above the lowest category edge (3.25) count as risky
BRAKE_TO_MPS = 1.0  # a vehicle "brakes" when its speed falls below this within its future
BRAKE_HORIZON = 8  # future steps searched for the brake (4 s at 2 Hz)
MOVING_NOW_MPS = 3.0  # a vehicle example counts for the braking share when it is this fast now


def heatmap_statistics(heatmaps, threshold: float = HIGH_WEIGHT) -> pd.DataFrame:
    """One row per map (index ``map_name``): ``interaction_counts`` (sum of the counts),
    ``nonempty_bins``, ``top5pct_share`` (share of the counts held by the top 5 % of
    non-empty bins: how concentrated the risk is) and ``share_above_<threshold>`` (share of
    the non-empty bins whose weight exceeds ``threshold``). ``heatmaps``: map name ->
    RiskHeatmap, from ``riskpred.datasets.location_heatmaps`` or the paper's released counts
    (``riskpred.risk.paper_counts.paper_heatmaps``)."""
    rows = []
    for name in sorted(heatmaps):
        h = heatmaps[name]
        nonempty = h.counts > 0
        rows.append({"map_name": name, "interaction_counts": float(h.counts.sum()),
                     "nonempty_bins": int(nonempty.sum()), "top5pct_share": counts_top_share(h.counts),
                     f"share_above_{threshold:g}": float((h.weights[nonempty] > threshold).mean())
                     if nonempty.any() else 0.0})
    return pd.DataFrame(rows).set_index("map_name")


def _future_speeds(scenes, examples: pd.DataFrame, steps: int) -> np.ndarray:
    """Speeds [E, steps + 1] (m/s, smoothed states) of each example's agent at t .. t + steps."""
    by_name = {s.name: s for s in scenes}
    out = np.full((len(examples), steps + 1), np.nan)
    for name, rows in examples.groupby("scene").indices.items():
        scene = by_name[name]
        agent_row = {a: i for i, a in enumerate(scene.agent_id)}
        agents = np.array([agent_row[a] for a in examples["agent"].to_numpy()[rows]])
        times = examples["t"].to_numpy()[rows].astype(np.int64)[:, None] + np.arange(steps + 1)
        # a vehicle frozen to the scene's end stays present past it, with the state it has there
        inside = times <= scene.last_frame[agents][:, None]
        velocity = scene.state[agents[:, None], np.minimum(times, scene.num_frames - 1), 2:4]  # [R, S, 2]
        out[rows] = np.where(inside, np.linalg.norm(velocity, axis=-1), np.nan)
    return out


def braking_shares(scenes, examples: pd.DataFrame, edges: tuple[float, float, float] = LOCATION_EDGES,
                   horizon: int = BRAKE_HORIZON) -> pd.DataFrame:
    """Per vehicle location category (rows L, M, H): of the examples faster than
    MOVING_NOW_MPS now, how many fall below BRAKE_TO_MPS within ``horizon`` future steps
    (columns ``moving``, ``braking``, ``share``). The paper's mechanism in one figure:
    vehicles that yield to pedestrians on crossings stop more often where interactions are
    frequent (H), if the data has that mechanism. ``examples``: ``riskpred.experiments.data.example_metadata`` of the
    VEHICLE examples of ``scenes``."""
    speeds = _future_speeds(scenes, examples, horizon)
    moving = speeds[:, 0] > MOVING_NOW_MPS
    brakes = np.nanmin(speeds[:, 1:], axis=1) < BRAKE_TO_MPS
    category = location_category(examples["location_weight"].to_numpy(), "VEHICLE", edges)
    rows = []
    for name in ("L", "M", "H"):
        sel = moving & (category == name)
        n, k = int(sel.sum()), int((sel & brakes).sum())
        rows.append({"category": name, "moving": n, "braking": k, "share": k / n if n else float("nan")})
    return pd.DataFrame(rows).set_index("category")


def braking_contrast(braking: pd.DataFrame, high: str = "H", low: str = "L") -> dict:
    """How clearly the ``high`` category brakes more often than the ``low`` one, from a
    ``braking_shares`` table: {``ratio`` (share high / share low), ``z`` (the pooled
    two-proportion z statistic; above 3 the difference is far beyond what chance gives at
    these counts)}. NaN where a category has no moving vehicle or no vehicle brakes."""
    k1, n1 = float(braking.loc[high, "braking"]), float(braking.loc[high, "moving"])
    k2, n2 = float(braking.loc[low, "braking"]), float(braking.loc[low, "moving"])
    if not (n1 and n2):
        return {"ratio": float("nan"), "z": float("nan")}
    p1, p2, pooled = k1 / n1, k2 / n2, (k1 + k2) / (n1 + n2)
    spread = math.sqrt(pooled * (1.0 - pooled) * (1.0 / n1 + 1.0 / n2))
    return {"ratio": p1 / p2 if p2 else float("nan"), "z": (p1 - p2) / spread if spread else float("nan")}


def category_counts(examples: dict[str, pd.DataFrame], edges: tuple[float, float, float] = LOCATION_EDGES,
                    stationary_path_m: float = STATIONARY_PATH_M) -> pd.DataFrame:
    """Examples per location category (rows L, M, H) and column: ``VEHICLE`` (all),
    ``moving VEHICLE`` (path length over history and future >= ``stationary_path_m``, the
    paper's no-stat slice) and ``PEDESTRIAN`` (L / H only). ``examples``: node type ->
    ``riskpred.experiments.data.example_metadata``."""
    columns = {}
    for node_type, frame in examples.items():
        cat = pd.Series(location_category(frame["location_weight"].to_numpy(), node_type, edges))
        columns[node_type] = cat.value_counts()
        if node_type == "VEHICLE":
            columns["moving VEHICLE"] = cat[frame["path_length"].to_numpy() >= stationary_path_m].value_counts()
    return pd.DataFrame(columns).reindex(["L", "M", "H"]).fillna(0).astype(int)


def epoch_examples(scenes, node_type: str = "VEHICLE", frequency_multiplier: bool = True) -> int:
    """Training examples of ``node_type`` in one epoch over ``scenes`` (all timesteps), with
    Trajectron++'s node frequency multiplier by default: what one epoch costs."""
    config = dataclasses.replace(nuscenes_config(), map_node_types=())  # the index needs no map patches
    return len(ExampleBuilder(scenes, node_type, config).index(frequency_multiplier=frequency_multiplier))


def braking_summary(braking: pd.DataFrame, high: str = "H", low: str = "L") -> str:
    """One sentence with the braking shares of ``high`` and ``low`` and their counts, the
    ratio and the z statistic (``braking_contrast``), from a ``braking_shares`` table."""
    contrast = braking_contrast(braking, high, low)

    def part(name: str) -> str:
        row = braking.loc[name]
        return f"{name} {int(row['braking']):,} of {int(row['moving']):,} ({row['share']:.1%})"

    return (f"moving vehicles (> {MOVING_NOW_MPS:g} m/s) braking below {BRAKE_TO_MPS:g} m/s within "
            f"{BRAKE_HORIZON / 2:g} s: {part(high)} against {part(low)}; "
            f"{contrast['ratio']:.2f} x, two-proportion z = {contrast['z']:.2f}")


def maps_beside_paper(heatmaps, paper=None) -> pd.DataFrame:
    """``heatmap_statistics`` of ``heatmaps`` (this data's maps) with those of the paper's
    released nuScenes maps (``paper``: map name -> RiskHeatmap, or None when absent) below
    them, a ``source`` column saying which is which: one table to compare them by."""
    parts = [heatmap_statistics(heatmaps).assign(source="this data")]
    if paper:
        parts.append(heatmap_statistics(paper).assign(source="paper (nuScenes)"))
    table = pd.concat(parts)
    return table[["source"] + [c for c in table.columns if c != "source"]]
