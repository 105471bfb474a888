"""Realism figures of the annotated sample city (printed by the build, asserted by tests).

Definitions (as the book's method chapter, book/method.md, states them): a vehicle track is an instance of category
car / truck / bus.rigid; it is stationary when the path length of its box
centre is < 1 m. VRUs are pedestrians and bicycles. Per sample, the closest
(non-stationary vehicle, VRU) pair counts once, at the VRU's position (as
riskpred.risk.heatmap does by default; the pair's midpoint is reported too),
on a 100 x 100 grid over the location's drivable-area bounds.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

from .tracks import PEDESTRIAN_CATEGORIES, VEHICLE_CATEGORIES, LocationTracks, overlapping_pairs

STATIONARY_PATH_M = 1.0
HIGH_SPEED_MPS = 14.0
GRID_BINS = 100
TOP_BIN_SHARE = 0.05
CROSSING_AHEAD_M = 25.0  # a pedestrian this far ahead of a moving vehicle ...
CROSSING_LATERAL_M = 2.5  # ... and this close to its centre line is "in front" of it
SIDEWAYS_STEP_M = 1.0  # a moving vehicle's key-frame step (0.5 s) this far sideways is no real motion


def sideways_steps(anns: pd.DataFrame) -> np.ndarray:
    """Sideways displacement (m) of every key-frame step of a moving vehicle: consecutive
    samples of one instance in one scene, the first annotated ``vehicle.moving``; measured
    across the mean of the two annotations' yaws, so that a turn along a circular arc
    (whose chord runs along that mean) counts as 0 and only motion no heading explains
    remains: a lane change of a lane width within one step, a teleport."""
    veh = anns[anns["category"].isin(VEHICLE_CATEGORIES)].sort_values(["scene", "instance", "sample"])
    scene, inst, sample = (veh[c].to_numpy() for c in ("scene", "instance", "sample"))
    x, y, yaw = (veh[c].to_numpy() for c in ("x", "y", "yaw"))
    pair = (scene[1:] == scene[:-1]) & (inst[1:] == inst[:-1]) & (sample[1:] - sample[:-1] == 1)
    pair &= veh["attribute"].to_numpy()[:-1] == "vehicle.moving"
    return across_heading(np.diff(x), np.diff(y), yaw[:-1], yaw[1:])[pair]


def across_heading(dx: np.ndarray, dy: np.ndarray, yaw_from: np.ndarray, yaw_to: np.ndarray) -> np.ndarray:
    """|displacement| (m) of the steps (dx, dy) across the mean of the headings (rad) at
    their two ends: 0 for motion along a circular arc, whose chord runs along that mean."""
    mean_yaw = np.angle(np.exp(1j * yaw_from) + np.exp(1j * yaw_to))
    return np.abs(-dx * np.sin(mean_yaw) + dy * np.cos(mean_yaw))


def track_table(anns: pd.DataFrame) -> pd.DataFrame:
    """One row per instance: category, path length (m), max speed (m/s), parked flag."""
    step = np.hypot(anns.groupby("instance")["x"].diff(), anns.groupby("instance")["y"].diff())
    g = anns.assign(step=step.fillna(0.0), is_parked=anns["attribute"] == "vehicle.parked").groupby("instance")
    return pd.DataFrame({"category": g["category"].first(), "path_m": g["step"].sum(),
                         "max_speed": g["speed"].max(),
                         "parked": g["is_parked"].any()})


def closest_interactions(anns: pd.DataFrame) -> pd.DataFrame:
    """Per sample, the closest (non-stationary vehicle, VRU) pair: scene, sample, dist,
    vru_x, vru_y, mid_x, mid_y (m, global)."""
    tracks = track_table(anns)
    moving = tracks.index[tracks["category"].isin(VEHICLE_CATEGORIES) & (tracks["path_m"] >= STATIONARY_PATH_M)]
    veh = anns[anns["instance"].isin(moving)][["scene", "sample", "x", "y"]]
    vru = anns[anns["category"].isin(PEDESTRIAN_CATEGORIES + ("vehicle.bicycle",))][["scene", "sample", "x", "y"]]
    pairs = veh.merge(vru, on=["scene", "sample"], suffixes=("_v", "_u"))  # [pairs within each sample]
    pairs["dist"] = np.hypot(pairs["x_v"] - pairs["x_u"], pairs["y_v"] - pairs["y_u"])
    best = pairs.loc[pairs.groupby(["scene", "sample"])["dist"].idxmin()]
    return pd.DataFrame({"scene": best["scene"].to_numpy(), "sample": best["sample"].to_numpy(),
                         "dist": best["dist"].to_numpy(),
                         "vru_x": best["x_u"].to_numpy(), "vru_y": best["y_u"].to_numpy(),
                         "mid_x": 0.5 * (best["x_v"] + best["x_u"]).to_numpy(),
                         "mid_y": 0.5 * (best["y_v"] + best["y_u"]).to_numpy()})


def top_bin_share(points: np.ndarray, bounds: tuple[float, float, float, float]) -> tuple[float, int]:
    """Share of the points [P, 2] in the top 5% of non-empty bins, and the non-empty bin count."""
    x0, y0, x1, y1 = bounds
    counts, _, _ = np.histogram2d(points[:, 0], points[:, 1], bins=GRID_BINS, range=[[x0, x1], [y0, y1]])
    nonzero = np.sort(counts[counts > 0])[::-1]
    if nonzero.size == 0:
        return 0.0, 0
    top = max(1, math.ceil(TOP_BIN_SHARE * nonzero.size))
    return float(nonzero[:top].sum() / nonzero.sum()), int(nonzero.size)


def peds_in_front_of_moving(anns: pd.DataFrame) -> int:
    """Annotations of pedestrians on a crosswalk, just ahead of a moving vehicle."""
    ped = anns[anns["category"].isin(PEDESTRIAN_CATEGORIES) & anns["edge"].str.contains("_c")]
    veh = anns[anns["category"].isin(VEHICLE_CATEGORIES) & (anns["attribute"] == "vehicle.moving")]
    pairs = ped[["scene", "sample", "x", "y", "agent"]].merge(
        veh[["scene", "sample", "x", "y", "yaw"]], on=["scene", "sample"], suffixes=("_p", "_v"))
    dx, dy = pairs["x_p"] - pairs["x_v"], pairs["y_p"] - pairs["y_v"]
    ahead = dx * np.cos(pairs["yaw"]) + dy * np.sin(pairs["yaw"])
    lateral = -dx * np.sin(pairs["yaw"]) + dy * np.cos(pairs["yaw"])
    hit = (ahead > 0) & (ahead < CROSSING_AHEAD_M) & (lateral.abs() < CROSSING_LATERAL_M)
    return int(pairs.loc[hit, ["scene", "sample", "agent"]].drop_duplicates().shape[0])


def location_figures(tracks: LocationTracks, bounds: tuple[float, float, float, float]) -> dict:
    """Every realism figure of one location."""
    anns = tracks.anns
    table = track_table(anns)
    veh = table[table["category"].isin(VEHICLE_CATEGORIES)]
    closest = closest_interactions(anns)
    share, nonempty = top_bin_share(closest[["vru_x", "vru_y"]].to_numpy(), bounds)
    share_mid, _ = top_bin_share(closest[["mid_x", "mid_y"]].to_numpy(), bounds)
    key = anns["scene"].to_numpy() * 10_000 + anns["sample"].to_numpy()
    return {
        "scenes": int(tracks.frames["scene"].nunique()),
        "samples": int(len(tracks.frames)),
        "vehicle_annotations": int(anns["category"].isin(VEHICLE_CATEGORIES).sum()),
        "pedestrian_annotations": int(anns["category"].isin(PEDESTRIAN_CATEGORIES).sum()),
        "bicycle_annotations": int((anns["category"] == "vehicle.bicycle").sum()),
        "vehicle_tracks": int(len(veh)),
        "stationary_vehicle_share": float((veh["path_m"] < STATIONARY_PATH_M).mean()) if len(veh) else 0.0,
        "stationary_share_excluding_parked": float(
            (veh.loc[~veh["parked"], "path_m"] < STATIONARY_PATH_M).mean()) if (~veh["parked"]).any() else 0.0,
        "parked_vehicle_tracks": int(veh["parked"].sum()),
        "high_speed_vehicle_share": float((veh["max_speed"] > HIGH_SPEED_MPS).mean()) if len(veh) else 0.0,
        "peds_in_front_of_moving_vehicles": peds_in_front_of_moving(anns),
        "interaction_samples": int(len(closest)),
        "interaction_top5pct_bin_share": share,
        "interaction_nonempty_bins": nonempty,
        "interaction_top5pct_bin_share_midpoint": share_mid,
        "dropped_overlapping_annotations": tracks.dropped_overlap,
        "remaining_overlaps": int(len(overlapping_pairs(anns, key))),
        "sideways_step_share": _sideways_share(anns),
    }


def _sideways_share(anns: pd.DataFrame) -> float:
    """Share of the moving vehicles' key-frame steps that go more than SIDEWAYS_STEP_M sideways."""
    steps = sideways_steps(anns)
    return float((steps > SIDEWAYS_STEP_M).mean()) if steps.size else 0.0


def overall_figures(per_location: dict[str, dict], all_anns: list[pd.DataFrame]) -> dict:
    """Totals over locations; shares recomputed over all vehicle tracks."""
    tables = [track_table(a) for a in all_anns]
    veh = pd.concat([t[t["category"].isin(VEHICLE_CATEGORIES)] for t in tables], ignore_index=True)
    total = {key: sum(f[key] for f in per_location.values()) for key in (
        "scenes", "samples", "vehicle_annotations", "pedestrian_annotations", "bicycle_annotations",
        "vehicle_tracks", "parked_vehicle_tracks", "peds_in_front_of_moving_vehicles",
        "dropped_overlapping_annotations", "remaining_overlaps")}
    total["stationary_vehicle_share"] = float((veh["path_m"] < STATIONARY_PATH_M).mean())
    total["high_speed_vehicle_share"] = float((veh["max_speed"] > HIGH_SPEED_MPS).mean())
    sideways = np.concatenate([sideways_steps(a) for a in all_anns])
    total["sideways_step_share"] = float((sideways > SIDEWAYS_STEP_M).mean()) if sideways.size else 0.0
    total["min_interaction_top5pct_bin_share"] = min(f["interaction_top5pct_bin_share"]
                                                     for f in per_location.values())
    return total


# ---------------------------------------------------------------- heatmap and split statistics
# Figures of the location-risk scheme as the experiments see them: computed by riskpred's own
# heatmap code on the scene arrays of a split, so they apply to the paper's released maps too.
