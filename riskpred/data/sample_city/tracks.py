"""FCD rows -> scenes, key frames and annotated agent tracks (one table per location).

Frames: global x east, y north (m); yaw counter-clockwise from east (rad).
SUMO reports the front-bumper position and an angle in degrees clockwise
from north; boxes are centred half a length behind it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
import shapely

from .config import SampleCityConfig
from .demand import PERSON_TYPES, VEHICLE_TYPES

# SUMO type -> (nuScenes category, class priority when two boxes overlap: higher is kept)
CATEGORIES = {
    "car": ("vehicle.car", 3), "ego": ("vehicle.car", 3), "parked": ("vehicle.car", 3),
    "truck": ("vehicle.truck", 3), "bus": ("vehicle.bus.rigid", 3),
    "bicycle": ("vehicle.bicycle", 2),
    "adult": ("human.pedestrian.adult", 1), "child": ("human.pedestrian.child", 1),
}
VEHICLE_CATEGORIES = ("vehicle.car", "vehicle.truck", "vehicle.bus.rigid")
PEDESTRIAN_CATEGORIES = ("human.pedestrian.adult", "human.pedestrian.child")
MIN_OVERLAP_M2 = 1e-3  # boxes sharing less area than this only touch
SAMPLE_SHIFT_M = 5_000.0  # x shift between samples in the overlap search (> any map extent)
# A key-frame step (0.5 s) longer than this is no drive (30 m/s, above every speed limit and
# speed factor of the towns) but a SUMO teleport of a vehicle stuck for time-to-teleport
# seconds: the track ends there and a new instance starts, as an annotator would see a new car.
TELEPORT_STEP_M = 15.0
PEDESTRIAN_NOISE_STREAM = 50_000  # added to the build seed: the pedestrians' jitter draws apart from the vehicles'


@dataclass
class LocationTracks:
    """Annotated key frames of one location.

    ``frames``: one row per (scene, sample): scene, sample, log, frame (2 Hz
    tick), ego_x, ego_y, ego_yaw. ``anns``: one row per annotation: scene,
    sample, agent, type, category, attribute, x, y, z (box centre), w, l, h,
    yaw, speed (m/s), edge (SUMO edge), dist (to the ego, m), instance
    (int, unique per contiguous track within a scene).
    """

    location: str
    frames: pd.DataFrame
    anns: pd.DataFrame
    dropped_overlap: int  # annotations removed because their box overlapped another one


def _sizes() -> pd.DataFrame:
    rows = {name: (width, length, height) for name, (_, length, width, height, _) in VEHICLE_TYPES.items()}
    rows.update({name: (width, length, height) for name, (length, width, height, _) in PERSON_TYPES.items()})
    return pd.DataFrame.from_dict(rows, orient="index", columns=["w", "l", "h"])


def box_centres(fcd: pd.DataFrame) -> pd.DataFrame:
    """Add w, l, h (m), box centre x, y, z and yaw to fcd rows (front bumper, deg cw from north)."""
    sizes = _sizes().reindex(fcd["type"].to_numpy())
    if sizes["w"].isna().any():
        unknown = sorted(set(fcd["type"][sizes["w"].isna().to_numpy()]))
        raise ValueError(f"fcd vehicle_type: unknown SUMO types {unknown}")
    out = fcd.copy()
    for col in ("w", "l", "h"):
        out[col] = sizes[col].to_numpy()
    theta = np.deg2rad(out["angle"].to_numpy())
    half = 0.5 * out["l"].to_numpy()
    out["x"] = out["x"].to_numpy() - half * np.sin(theta)  # heading unit vector = (sin, cos)
    out["y"] = out["y"].to_numpy() - half * np.cos(theta)
    out["z"] = 0.5 * out["h"].to_numpy()
    out["yaw"] = np.angle(np.exp(1j * (0.5 * np.pi - theta)))  # wrapped to (-pi, pi]
    return out


def scene_frames(fcd: pd.DataFrame, cfg: SampleCityConfig, ego_ids: tuple[str, ...]) -> pd.DataFrame:
    """Consecutive scenes of ``frames_per_scene`` ticks along each ego's drive (one log per ego)."""
    n = cfg.frames_per_scene
    parts = []
    for log, ego in enumerate(ego_ids):
        ego_rows = fcd[fcd["id"] == ego].sort_values("frame")
        ticks = ego_rows["frame"].to_numpy()
        if ticks.size == 0:
            continue
        # the longest run of consecutive ticks from the first one (teleports leave gaps)
        run = int(np.argmax(np.diff(ticks) != 1)) + 1 if np.any(np.diff(ticks) != 1) else ticks.size
        n_scenes = min(cfg.scenes_per_log, run // n)
        if n_scenes == 0:
            continue
        sel = ego_rows.iloc[: n_scenes * n]
        parts.append(pd.DataFrame({
            "log": log, "ego": ego, "scene_in_log": np.repeat(np.arange(n_scenes), n),
            "sample": np.tile(np.arange(n), n_scenes), "frame": sel["frame"].to_numpy(),
            "ego_x": sel["x"].to_numpy(), "ego_y": sel["y"].to_numpy(),
            "ego_yaw": sel["yaw"].to_numpy(), "ego_speed": sel["speed"].to_numpy()}))
    if not parts:
        raise ValueError("sample city: no ego vehicle drove a whole scene; lengthen the simulation")
    frames = pd.concat(parts, ignore_index=True)
    frames["scene"] = frames.groupby(["log", "scene_in_log"], sort=True).ngroup()
    return frames


def _attributes(anns: pd.DataFrame, cfg: SampleCityConfig) -> np.ndarray:
    cat = anns["category"].to_numpy()
    speed = anns["speed"].to_numpy()
    is_ped = np.isin(cat, PEDESTRIAN_CATEGORIES)
    vehicle_state = np.where(speed > cfg.moving_speed_mps, "vehicle.moving", "vehicle.stopped")
    vehicle_state = np.where(anns["type"].to_numpy() == "parked", "vehicle.parked", vehicle_state)
    ped_state = np.where(speed > cfg.ped_moving_speed_mps, "pedestrian.moving", "pedestrian.standing")
    return np.where(is_ped, ped_state,
                    np.where(cat == "vehicle.bicycle", "cycle.with_rider", vehicle_state))


def box_polygons(anns: pd.DataFrame, offset: np.ndarray) -> np.ndarray:
    """Shapely boxes [M] of annotations, x shifted by ``offset`` [M] (keeps samples apart)."""
    c, s = np.cos(anns["yaw"].to_numpy()), np.sin(anns["yaw"].to_numpy())
    hl, hw = 0.5 * anns["l"].to_numpy(), 0.5 * anns["w"].to_numpy()
    sign_l = np.array([1, 1, -1, -1])
    sign_w = np.array([1, -1, -1, 1])
    x = anns["x"].to_numpy()[:, None] + sign_l * (hl * c)[:, None] - sign_w * (hw * s)[:, None]
    y = anns["y"].to_numpy()[:, None] + sign_l * (hl * s)[:, None] + sign_w * (hw * c)[:, None]
    corners = np.stack([x + offset[:, None], y], axis=-1)  # [M, 4, 2]
    return shapely.polygons(corners)


def overlapping_pairs(anns: pd.DataFrame, sample_key: np.ndarray) -> np.ndarray:
    """Index pairs [P, 2] (i < j) of annotations in the same sample whose boxes overlap."""
    if len(anns) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    # compact sample codes keep the shifted coordinates small (exact areas in float64)
    codes = pd.factorize(sample_key)[0].astype(np.float64)
    polys = box_polygons(anns, codes * SAMPLE_SHIFT_M)
    left, right = shapely.STRtree(polys).query(polys, predicate="intersects")
    keep = left < right
    left, right = left[keep], right[keep]
    area = shapely.area(shapely.intersection(polys[left], polys[right]))
    keep = area > MIN_OVERLAP_M2
    return np.stack([left[keep], right[keep]], axis=1)


def _assign_instances(anns: pd.DataFrame) -> pd.DataFrame:
    """Sort by (scene, agent, sample); a new instance wherever a track has a gap or a
    teleport (a step longer than ``TELEPORT_STEP_M``)."""
    anns = anns.sort_values(["scene", "agent", "sample"], kind="stable").reset_index(drop=True)
    step = np.hypot(np.diff(anns["x"].to_numpy()), np.diff(anns["y"].to_numpy()))
    same = (anns["scene"].to_numpy()[1:] == anns["scene"].to_numpy()[:-1]) & \
           (anns["agent"].to_numpy()[1:] == anns["agent"].to_numpy()[:-1]) & \
           (np.diff(anns["sample"].to_numpy()) == 1) & (step <= TELEPORT_STEP_M)
    anns["instance"] = np.concatenate([[0], np.cumsum(~same)]) if len(anns) else np.zeros(0, int)
    return anns


def _moving_agents(anns: pd.DataFrame, categories, moving_attribute: str) -> np.ndarray:
    """[len(anns)] True for the annotations of an agent of ``categories`` that carries
    ``moving_attribute`` at some key frame of its scene."""
    moves = (anns["attribute"] == moving_attribute).groupby([anns["scene"], anns["agent"]]).transform("any")
    return (anns["category"].isin(categories) & moves).to_numpy()


def _jitter(anns: pd.DataFrame, rows: np.ndarray, std_m: float, seed: int) -> None:
    """Add N(0, ``std_m``) m per axis to the box centres of ``rows`` (in place), as annotated
    boxes jitter; nothing when ``std_m`` is 0."""
    if std_m > 0:
        noise = np.random.default_rng(seed).normal(0.0, std_m, (int(rows.sum()), 2))
        anns.loc[rows, "x"] += noise[:, 0]
        anns.loc[rows, "y"] += noise[:, 1]


def location_tracks(fcd: pd.DataFrame, cfg: SampleCityConfig, location: str,
                    ego_ids: tuple[str, ...], noise_seed: int = 0) -> LocationTracks:
    """Annotate every agent within ``annotation_radius_m`` of the scene's ego at each key frame."""
    boxes = box_centres(fcd)
    frames = scene_frames(boxes, cfg, ego_ids)
    joined = boxes.merge(frames[["scene", "sample", "frame", "ego", "ego_x", "ego_y"]], on="frame")
    dist = np.hypot(joined["x"] - joined["ego_x"], joined["y"] - joined["ego_y"])
    keep = (joined["id"] != joined["ego"]).to_numpy() & (dist.to_numpy() <= cfg.annotation_radius_m)
    anns = joined.loc[keep].assign(dist=dist[keep]).rename(columns={"id": "agent"})
    anns = anns.drop(columns=["ego", "ego_x", "ego_y", "angle", "lane", "frame"])
    anns["category"] = anns["type"].map({k: v[0] for k, v in CATEGORIES.items()})
    anns["attribute"] = _attributes(anns, cfg)
    anns = anns.sort_values(["scene", "sample", "agent"], kind="stable").reset_index(drop=True)
    # agents that never move within the scene keep their exact boxes: jitter would lengthen a parked
    # vehicle's path past the stationary rule's 1 m and make it a curvy track for the frequency multiplier
    _jitter(anns, _moving_agents(anns, VEHICLE_CATEGORIES, "vehicle.moving"), cfg.annotation_noise_m, noise_seed)
    _jitter(anns, _moving_agents(anns, PEDESTRIAN_CATEGORIES, "pedestrian.moving"),
            cfg.pedestrian_annotation_noise_m, noise_seed + PEDESTRIAN_NOISE_STREAM)
    # Busy crosswalks: SUMO lets a few boxes overlap; drop the lower-priority one (ped < bike < vehicle).
    pairs = overlapping_pairs(anns, anns["scene"].to_numpy() * cfg.frames_per_scene + anns["sample"].to_numpy())
    prio = anns["type"].map({k: v[1] for k, v in CATEGORIES.items()}).to_numpy()
    agent_code = pd.factorize(anns["agent"], sort=True)[0]
    i, j = pairs[:, 0], pairs[:, 1]
    i_loses = (prio[i] < prio[j]) | ((prio[i] == prio[j]) & (agent_code[i] > agent_code[j]))
    drop = np.unique(np.where(i_loses, i, j))
    anns = anns.drop(index=drop)
    return LocationTracks(location, frames, _assign_instances(anns), int(drop.size))
