"""What a dataset holds: the loading report as tables, vehicle-track speeds
with the stationary and high-speed shares, what the frequency multiplier makes
of the vehicle training examples, and whole-map views.

Speeds are the norm of the (smoothed) velocity in m/s; the stationary share
counts tracks whose maximum speed is exactly 0, i.e. tracks frozen by the
stationary rule (the paper found 27% of nuScenes vehicles so).
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from riskpred.data.config import NODE_TYPE_IDS, DataConfig, nuscenes_config
from riskpred.data.scenes import SceneArrays
from riskpred.report.figure_style import page_figure

HIGH_SPEED_MPS = 14.0


def report_tables(report: dict) -> dict[str, pd.DataFrame]:
    """The loading report as small tables: totals, agents by type, examples
    by type, and dropped annotations/agents by reason."""
    totals = pd.DataFrame({"count": {"scenes": report["scenes"], "stationary vehicles": report["stationary_vehicles"]}})
    agents = pd.Series(report["agents"], name="agents").rename_axis("type").to_frame()
    examples = pd.Series(report.get("examples", {}), name="examples").rename_axis("type").to_frame()
    dropped = pd.Series(report["dropped"], name="count").rename_axis("reason").to_frame()
    return {"totals": totals, "agents": agents, "examples": examples, "dropped": dropped}


def vehicle_track_speeds(scenes: Sequence[SceneArrays]) -> pd.DataFrame:
    """One row per vehicle track: scene, map, agent, ego flag, stationary flag,
    maximum speed over the track (m/s)."""
    rows = []
    vehicle = NODE_TYPE_IDS["VEHICLE"]
    for scene in scenes:
        is_vehicle = scene.agent_type == vehicle
        speed = np.linalg.norm(scene.state[is_vehicle][..., 2:4], axis=-1)  # [A_v, T]
        max_speed = np.nanmax(np.where(np.isfinite(speed), speed, np.nan), axis=1)
        rows.append(pd.DataFrame({
            "scene": scene.name, "map_name": scene.map_name, "agent": scene.agent_id[is_vehicle],
            "is_robot": scene.is_robot[is_vehicle], "stationary": scene.stationary[is_vehicle],
            "max_speed": max_speed,
        }))
    return pd.concat(rows, ignore_index=True) if rows else pd.DataFrame(
        columns=["scene", "map_name", "agent", "is_robot", "stationary", "max_speed"])


def speed_shares(tracks: pd.DataFrame, high_speed: float = HIGH_SPEED_MPS) -> pd.DataFrame:
    """Per map and overall: tracks, share with maximum speed 0, share above ``high_speed``."""
    def shares(group: pd.DataFrame) -> pd.Series:
        return pd.Series({
            "vehicle tracks": len(group),
            "max speed = 0 (stationary)": float((group["max_speed"] == 0).mean()),
            f"max speed > {high_speed:g} m/s": float((group["max_speed"] > high_speed).mean()),
        })

    per_map = tracks.groupby("map_name")[["max_speed"]].apply(shares)
    per_map.loc["all"] = shares(tracks)
    per_map["vehicle tracks"] = per_map["vehicle tracks"].astype(int)
    return per_map


TRACK_CLASSES = ("ego", "stationary", "curvy", "straight")


def vehicle_track_classes(scenes: Sequence[SceneArrays], config: DataConfig | None = None) -> pd.DataFrame:
    """One row per vehicle track (scene, agent, ``track_class``): ``ego`` (the
    recording vehicle, which the model also predicts and the smoother leaves
    alone), ``stationary`` (frozen by the stationary rule), ``curvy`` (a moving
    track the frequency multiplier would repeat: curvature above
    ``config.curvature_medium``) or ``straight``; with its curvature and path
    length (m). The classes by which a vehicle's prediction is read against
    constant velocity (``report.constant_velocity.versus_constant_velocity_by``)."""
    config = config or nuscenes_config()
    parts = []
    for scene in scenes:
        rows = np.nonzero(scene.agent_type == NODE_TYPE_IDS["VEHICLE"])[0]
        moving = scene.track_length[rows] > config.stationary_path_length
        curvy = moving & (scene.curvature[rows] > config.curvature_medium)
        track_class = np.select([scene.is_robot[rows], scene.stationary[rows], curvy], list(TRACK_CLASSES[:3]),
                                TRACK_CLASSES[3])
        parts.append(pd.DataFrame({"scene": scene.name, "agent": scene.agent_id[rows], "track_class": track_class,
                                   "curvature": scene.curvature[rows], "track_length": scene.track_length[rows]}))
    columns = ["scene", "agent", "track_class", "curvature", "track_length"]
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(columns=columns)


def frequency_multiplier_summary(scenes: Sequence[SceneArrays], config: DataConfig | None = None) -> pd.DataFrame:
    """What Trajectron++'s node frequency multiplier (``data.examples.frequency_multipliers``,
    the paper's training setting) makes of the vehicle training examples of
    ``scenes``: one row for the tracks it leaves alone (multiplier 1) and one
    for those it repeats (the curvy ones), with their tracks, smallest / median
    / largest multiplier, examples without and with the multiplier, and each
    row's share of the examples with it. Its counters grow with the tracks seen,
    so the fewer curvy tracks a dataset has, the more often each is repeated."""
    from riskpred.data.examples import example_index, frequency_multipliers

    config = config or nuscenes_config()
    plain = example_index(scenes, "VEHICLE", config)
    mults = frequency_multipliers(scenes, config)
    offsets = np.cumsum([0] + [len(m) for m in mults])[:-1]  # each scene's first row in the concatenated agents
    per_example = np.concatenate(mults)[offsets[plain.scene_index] + plain.agent_index] if mults else \
        np.zeros(0, np.int64)  # [E] the multiplier of each example's track
    tracks = np.concatenate([m[(sc.agent_type == NODE_TYPE_IDS["VEHICLE"]) & ~sc.is_robot]
                             for m, sc in zip(mults, scenes)]) if scenes else np.zeros(0, np.int64)
    rows = {}
    for name, track_mask, example_mask in (("multiplier 1", tracks == 1, per_example == 1),
                                           ("repeated (curvy)", tracks > 1, per_example > 1)):
        chosen = tracks[track_mask]
        rows[name] = {"tracks": int(track_mask.sum()),
                      "min multiplier": int(chosen.min()) if chosen.size else 0,
                      "median multiplier": float(np.median(chosen)) if chosen.size else 0.0,
                      "max multiplier": int(chosen.max()) if chosen.size else 0,
                      "examples without": int(example_mask.sum()),
                      "examples with": int(per_example[example_mask].sum())}
    table = pd.DataFrame.from_dict(rows, orient="index").rename_axis("vehicle tracks")
    total = table["examples with"].sum()
    table["share with"] = table["examples with"] / total if total else 0.0
    return table


def plot_track_speeds(tracks: pd.DataFrame, high_speed: float = HIGH_SPEED_MPS, bins: int = 40,
                      top_quantile: float = 0.999) -> Figure:
    """Histogram of per-track maximum vehicle speed; stationary tracks (exactly
    0) in their own bar, the high-speed range shaded. The axis ends at the
    ``top_quantile`` of the moving tracks' speeds (a few tracks with a jump in
    their boxes would stretch it to tens of m/s): faster tracks are counted in
    the last bar, as the legend says."""
    fig, (ax,) = page_figure(1, panel_height_in=3.4)
    speeds = tracks["max_speed"].to_numpy()
    moving = speeds[speeds > 0]
    top = max(float(np.quantile(moving, top_quantile)) if len(moving) else 0.0, high_speed + 1.0)
    beyond = int((moving > top).sum())
    ax.hist(np.minimum(moving, top), bins=np.linspace(0.0, top, bins + 1), color="tab:blue",
            label="moving at some time" + (f" ({beyond} above {top:.0f} m/s in the last bar)" if beyond else ""))
    ax.bar([0.0], [(speeds == 0).sum()], width=top / bins, color="tab:gray", label="stationary (max speed 0)")
    ax.axvspan(high_speed, top, color="tab:red", alpha=0.12, label=f"> {high_speed:g} m/s")
    ax.set_xlabel("maximum speed over the track (m/s)")
    ax.set_ylabel("vehicle tracks")
    ax.legend(frameon=False)
    return fig


def map_layers(dataroot: str | Path, location: str, extent: tuple[float, float, float, float],
               resolution: float = 1.0) -> np.ndarray:
    """Whole-map raster [3, Y, X] (rows from the south) of road (drivable
    area, road segments, lanes), walkway and ped_crossing at ``resolution`` px/m
    over ``extent`` = (x_min, x_max, y_min, y_max) in the global frame."""
    from riskpred.data.maps import rasterise_scene
    from riskpred.data.nuscenes import load_map

    nusc_map = load_map(dataroot, location)
    box_min = np.array([extent[0], extent[2]])
    box_max = np.array([extent[1], extent[3]])
    _, pedestrian = rasterise_scene(nusc_map, box_min, box_max, resolution)  # [3, X, Y]: walkway, crossing, road
    walkway, crossing, road = pedestrian
    return np.stack([road, walkway, crossing]).swapaxes(1, 2)  # [3, Y, X]


def map_image(layers: np.ndarray) -> np.ndarray:
    """RGB image [Y, X, 3] in [0, 1] of ``map_layers``: road grey, walkway
    tan, crossings white, background dark."""
    road, walkway, crossing = (layers > 0)
    image = np.full(road.shape + (3,), 0.15)
    image[walkway] = (0.80, 0.72, 0.55)
    image[road] = (0.55, 0.55, 0.58)
    image[crossing] = (0.97, 0.97, 0.97)
    return image


def plot_maps(images: dict[str, np.ndarray], extents: dict[str, tuple[float, float, float, float]]) -> Figure:
    """The maps side by side, north up, in global metres."""
    fig, axes = page_figure(len(images), panel_height_in=3.2)
    for ax, (name, image) in zip(axes, sorted(images.items())):
        x0, x1, y0, y1 = extents[name]
        ax.imshow(image, origin="lower", extent=(x0, x1, y0, y1))
        ax.set_title(name)
        ax.grid(False)
        ax.set_xlabel("x east (m)")
        ax.set_ylabel("y north (m)")
    return fig
