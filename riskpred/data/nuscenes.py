"""nuScenes-format dataroot -> scene arrays, with Trajectron++ (eccv2020) rules.

Reads through the official nuscenes-devkit. Scene frame = global minus
``origin`` = round(min over the scene's agents - 50 m). Input problems raise a
one-line ValueError / FileNotFoundError naming the path and what was expected.
"""
from __future__ import annotations

import contextlib
import io
import json
import re
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np
import pandas as pd
from tqdm import tqdm

from .config import NODE_TYPE_IDS, DataConfig
from .maps import rasterise_scene
from .scenes import (
    ROLE_MOVING_VEHICLE,
    ROLE_OTHER,
    ROLE_VRU,
    SceneArrays,
    contiguous_tracks,
    kept_observations,
    on_frame_grid,
)
from .smoothing import frozen_last_frames, track_states

TABLES = ("category", "attribute", "visibility", "instance", "sensor", "calibrated_sensor", "ego_pose",
          "log", "scene", "sample", "sample_data", "sample_annotation", "map")
OFFICIAL_VERSIONS = ("v1.0-mini", "v1.0-trainval", "v1.0-test")
EGO_SIZE = (4.0, 1.7, 1.5)  # length, width, height (m)
MIN_MAP_VERSION = "1.3"
NUSCENES_LOCATIONS = ("singapore-onenorth", "singapore-hollandvillage", "singapore-queenstown", "boston-seaport")
# The prediction challenge (nuscenes-devkit's eval/prediction): its split file under the dataroot,
# {scene name: ["<instance>_<sample>", ...]}; an agent needs 2 s of past and 6 s of future
# annotations at 2 Hz, and 6 s at 2 Hz are predicted.
PREDICTION_SPLIT_FILE = Path("maps") / "prediction" / "prediction_scenes.json"
CHALLENGE_PAST_S, CHALLENGE_FUTURE_S, CHALLENGE_HZ = 2, 6, 2


def check_dataroot(dataroot: str | Path, version: str) -> Path:
    """The table folder ``dataroot/version`` after checking it holds all 13 tables."""
    root = Path(dataroot)
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: nuScenes dataroot not found")
    tables = root / version
    if not tables.is_dir():
        if root.name == version:
            raise ValueError(f"{root}: dataroot ends with the version folder {version!r}; "
                             f"pass its parent {root.parent} as --dataroot")
        raise FileNotFoundError(f"{tables}: version folder not found (expected {version}/<table>.json)")
    for table in TABLES:
        if not (tables / f"{table}.json").is_file():
            raise FileNotFoundError(f"{tables / (table + '.json')}: table missing "
                                    f"(all of {', '.join(TABLES)} are required)")
    return tables


def _find_corrupt_table(tables: Path) -> Optional[str]:
    for table in TABLES:
        path = tables / f"{table}.json"
        try:
            with open(path) as handle:
                content = json.load(handle)
        except json.JSONDecodeError as error:
            return f"{path}: corrupt JSON ({error.msg} at line {error.lineno}); expected a JSON list of records"
        if not isinstance(content, list):
            return f"{path}: expected a JSON list of records, found {type(content).__name__}"
    return None


def dataroot_fingerprint(dataroot: Path, version: str) -> str:
    """Size and modification time of every table, split list and map
    expansion file: part of the scene-cache key, so that a rebuilt or
    changed dataroot is never served stale scene arrays."""
    import hashlib

    root = Path(dataroot)
    files = sorted((root / version).glob("*.json")) + sorted((root / "maps" / "expansion").glob("*.json"))
    digest = hashlib.sha256()
    for path in files:
        stat = path.stat()
        digest.update(f"{path.relative_to(root)}:{stat.st_size}:{stat.st_mtime_ns};".encode())
    return digest.hexdigest()[:16]


# the last dataroot opened, keyed by (dataroot, version, fingerprint): exporting and scoring a
# challenge split open the same tables up to four times in one process, seconds of JSON each
_OPENED: dict[tuple[str, str, str], object] = {}


def open_nuscenes(dataroot: str | Path, version: str):
    """``NuScenes(version, dataroot)`` with input errors turned into one-line
    messages. The devkit object is read only here, so the last one opened is
    kept and served again while the dataroot's files are unchanged
    (``dataroot_fingerprint``)."""
    from nuscenes.nuscenes import NuScenes

    tables = check_dataroot(dataroot, version)
    key = (str(Path(dataroot).resolve()), version, dataroot_fingerprint(Path(dataroot), version))
    if key in _OPENED:
        return _OPENED[key]
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            opened = NuScenes(version=version, dataroot=str(dataroot), verbose=False)
    except (json.JSONDecodeError, AttributeError, TypeError) as error:
        raise ValueError(_find_corrupt_table(tables) or f"{tables}: tables not readable ({error})") from None
    except (KeyError, IndexError, AssertionError, Exception) as error:
        detail = _find_corrupt_table(tables)
        raise ValueError(detail or f"{tables}: inconsistent nuScenes tables "
                                   f"({type(error).__name__}: {error})") from None
    _OPENED.clear()
    _OPENED[key] = opened
    return opened


def load_map(dataroot: str | Path, location: str):
    """NuScenesMap for ``location`` (custom names allowed), checked for version >= 1.3."""
    from nuscenes.map_expansion import map_api

    path = Path(dataroot) / "maps" / "expansion" / f"{location}.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: map expansion for location {location!r} not found "
                                f"(expected maps/expansion/<log.location>.json, version >= {MIN_MAP_VERSION})")
    if location not in map_api.locations:
        map_api.locations.append(location)
    try:
        return map_api.NuScenesMap(dataroot=str(dataroot), map_name=location)
    except json.JSONDecodeError as error:
        raise ValueError(f"{path}: corrupt JSON ({error.msg}); expected a map expansion") from None
    except KeyError as error:
        raise ValueError(f"{path}: map expansion lacks {error}; expected version >= {MIN_MAP_VERSION} "
                         "with arcline_path_3 and all layers") from None
    except Exception as error:  # the devkit raises bare Exception for outdated maps
        raise ValueError(f"{path}: {error}; expected map expansion >= {MIN_MAP_VERSION} with arcline_path_3") from None


def split_lists(dataroot: str | Path, version: str) -> tuple[dict[str, list[str]], str]:
    """Every split of ``version`` with its scene names, and where the lists come
    from: the devkit's lists for official versions, ``<version>/splits.json`` otherwise."""
    if version in OFFICIAL_VERSIONS:
        from nuscenes.utils.splits import create_splits_scenes

        return create_splits_scenes(), "nuscenes.utils.splits"
    path = Path(dataroot) / version / "splits.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: custom version {version!r} needs splits.json {{split: [scene names]}}")
    try:
        return json.loads(path.read_text()), str(path)
    except json.JSONDecodeError as error:
        raise ValueError(f"{path}: corrupt JSON ({error.msg}); expected {{split: [scene names]}}") from None


def split_scene_names(dataroot: str | Path, version: str, split: str) -> Optional[list[str]]:
    """Scene names of ``split`` (None for 'all'), from ``split_lists``."""
    if split == "all":
        return None
    splits, source = split_lists(dataroot, version)
    if split not in splits:
        raise ValueError(f"{source}: no split {split!r}; available: {', '.join(sorted(splits))}")
    return list(splits[split])


def scene_names(dataroot: str | Path, version: str) -> list[str]:
    """The names of the scenes in the dataroot's scene table, without the devkit."""
    path = Path(dataroot) / version / "scene.json"
    try:
        return [record["name"] for record in json.loads(path.read_text())]
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise ValueError(f"{path}: not a readable scene table ({type(error).__name__}: {error})") from None


@dataclass(frozen=True)
class NuScenesReader:
    """A nuScenes-format ``dataroot`` and ``version`` as a ``data.reader.SceneReader``."""

    dataroot: Path
    version: str
    with_maps: bool = True

    def splits(self) -> tuple[dict[str, list[str]], str]:
        return split_lists(self.dataroot, self.version)

    def scene_names(self) -> list[str]:
        return scene_names(self.dataroot, self.version)

    def location(self) -> str:
        return str(Path(self.dataroot) / self.version)

    def default_splits(self) -> tuple[str, str]:
        """The official train split trains and the official val split tests, as
        in the paper (mini_train / mini_val for v1.0-mini); a custom
        ``splits.json`` tests on its ``test`` split if it has one, else ``val``."""
        if self.version == "v1.0-mini":
            return "mini_train", "mini_val"
        if self.version == "v1.0-trainval":
            return "train", "val"
        splits_file = Path(self.dataroot) / self.version / "splits.json"
        if not splits_file.is_file():
            raise FileNotFoundError(f"{splits_file}: a custom version needs splits.json with 'train' and 'test' "
                                    "or 'val'")
        splits = json.loads(splits_file.read_text())
        if "train" not in splits:
            raise ValueError(f"{splits_file}: no 'train' split; found {sorted(splits)}")
        return "train", ("test" if "test" in splits else "val")

    def source(self, split: str) -> dict:
        return {"dataset": "nuscenes", "dataroot": str(self.dataroot), "version": self.version, "scenes": split,
                "files": dataroot_fingerprint(self.dataroot, self.version)}

    def read(self, split: str, config: DataConfig, progress: bool = False) -> tuple[list[SceneArrays], dict]:
        return load_nuscenes(self.dataroot, self.version, split, config, with_maps=self.with_maps,
                             progress=progress)


def _yaw(rotation: np.ndarray) -> np.ndarray:
    """Yaw (rad) of [N, 4] quaternions (w, x, y, z), bit for bit pyquaternion's
    ``yaw_pitch_roll[0]`` as the original reads it: each quaternion is divided by
    its norm unless its squared norm is within 1e-14 of 1, and the numerator is
    ``2 (w z - x y)``, pyquaternion's own. The sign of a zero numerator matters:
    a heading of due west ([0, 0, 0, -1]) is -pi, not +pi."""
    q = np.array(rotation, dtype=np.float64).reshape(-1, 4)
    squares = ((q[:, 0] * q[:, 0] + q[:, 1] * q[:, 1]) + q[:, 2] * q[:, 2]) + q[:, 3] * q[:, 3]  # np.dot's order
    scale = (np.abs(1.0 - squares) >= 1e-14) & (squares > 0)
    q[scale] /= np.sqrt(squares[scale])[:, None]
    w, x, y, z = q.T
    return np.arctan2(2 * (w * z - x * y), 1 - 2 * (y ** 2 + z ** 2))


def _scene_number(name: str) -> Optional[int]:
    match = re.fullmatch(r"scene-(\d+)", name)
    return int(match.group(1)) if match else None


def annotation_table(nusc) -> pd.DataFrame:
    """One row per sample_annotation with category, first attribute and the
    moving / with-rider flags decided by attribute NAME."""
    ann = pd.DataFrame(nusc.sample_annotation)
    attr_name = {a["token"]: a["name"] for a in nusc.attribute}
    tokens = ann["attribute_tokens"]
    first = tokens.map(lambda t: attr_name.get(t[0]) if len(t) else None)
    exploded = tokens.explode().map(attr_name)
    flags = pd.DataFrame({"moving": exploded == "vehicle.moving", "rider": exploded == "cycle.with_rider"})
    flags = flags.groupby(level=0).any()
    return pd.DataFrame({
        "sample_token": ann["sample_token"], "instance_token": ann["instance_token"],
        "category": ann["category_name"], "attribute": first,
        "moving": flags["moving"].reindex(ann.index, fill_value=False),
        "rider": flags["rider"].reindex(ann.index, fill_value=False),
        "x": ann["translation"].str[0], "y": ann["translation"].str[1],
        "yaw": _yaw(np.array(ann["rotation"].tolist(), dtype=np.float64).reshape(-1, 4)),
        "width": ann["size"].str[0], "length": ann["size"].str[1], "height": ann["size"].str[2],
    })


def classify(category: pd.Series, attribute: pd.Series) -> tuple[np.ndarray, Counter]:
    """Trajectron++ node type per annotation (-1 = ignored) and why ignored."""
    cat = category.astype(str)
    attr = attribute.fillna("").astype(str)
    has_attr = attribute.notna().to_numpy()
    ped = cat.str.contains("pedestrian") & ~cat.str.contains("stroller") & ~cat.str.contains("wheelchair")
    veh_cat = cat.str.contains("vehicle") & ~cat.str.contains("bicycle") & ~cat.str.contains("motorcycle")
    parked = attr.str.contains("vehicle.parked", regex=False)
    node_type = np.full(len(cat), -1, np.int8)
    node_type[(ped & has_attr).to_numpy()] = NODE_TYPE_IDS["PEDESTRIAN"]
    node_type[(veh_cat & ~parked & has_attr).to_numpy()] = NODE_TYPE_IDS["VEHICLE"]
    reasons = Counter({
        "annotation_without_attribute": int((~has_attr).sum()),
        "annotation_parked_vehicle": int((veh_cat & parked).sum()),
        "annotation_other_category": int((has_attr & ~ped.to_numpy() & ~veh_cat.to_numpy()).sum()),
    })
    return node_type, reasons


def risk_roles(category: pd.Series, moving: pd.Series, rider: pd.Series) -> np.ndarray:
    cat = category.astype(str)
    cycle = cat.isin(["vehicle.bicycle", "vehicle.motorcycle"])
    vehicle = cat.str.startswith("vehicle.") & ~cycle
    role = np.full(len(cat), ROLE_OTHER, np.int8)
    role[(vehicle & moving).to_numpy()] = ROLE_MOVING_VEHICLE
    role[(cat.str.startswith("human.pedestrian") | (cycle & rider)).to_numpy()] = ROLE_VRU
    return role


def scene_samples(nusc, scene: dict, last_keyframe: bool = True) -> list[dict]:
    """The scene's samples (keyframes) in time order; without ``last_keyframe`` all but
    the last, as the original's process_data reads them."""
    samples, token = [], scene["first_sample_token"]
    while token:
        sample = nusc.get("sample", token)
        samples.append(sample)
        token = sample["next"]
    return samples if last_keyframe else samples[:-1]


def _ego_rows(nusc, samples: list[dict], scene_name: str) -> pd.DataFrame:
    poses = []
    for sample in samples:
        if "CAM_FRONT" not in sample["data"]:
            raise ValueError(f"scene {scene_name}: sample {sample['token']} has no key-frame CAM_FRONT sample_data "
                             "(the ego pose is read from it)")
        poses.append(nusc.get("ego_pose", nusc.get("sample_data", sample["data"]["CAM_FRONT"])["ego_pose_token"]))
    trans = np.array([p["translation"] for p in poses], dtype=np.float64).reshape(-1, 3)
    rot = np.array([p["rotation"] for p in poses], dtype=np.float64).reshape(-1, 4)
    return pd.DataFrame({"frame": np.arange(len(poses)), "order": np.iinfo(np.int32).max,
                         "agent": "ego", "type": NODE_TYPE_IDS["VEHICLE"], "robot": True,
                         "x": trans[:, 0], "y": trans[:, 1], "yaw": _yaw(rot),
                         "length": EGO_SIZE[0], "width": EGO_SIZE[1], "height": EGO_SIZE[2]})


def original_row_order(rows: pd.DataFrame) -> pd.DataFrame:
    """``rows`` (one per annotation and ego pose, columns ``frame`` and
    ``order``) in the order the original's process_data.py leaves its table:
    appended sample by sample (annotations in the sample's list, the ego pose
    last), then sorted by frame with an unstable quicksort. That order fixes
    the agents' order (first appearance, as its ``pd.unique``) and so the
    order of every example's neighbour slots. numpy's argsort of an object
    array is the generic introsort that pandas 0.25 / numpy 1.16 ran on int64
    frames; numpy's own int64 quicksort now dispatches to SIMD kernels that
    order equal frames differently from CPU to CPU, so it is not used. The
    order is taken over both node types and the ego, as the original always
    builds them, so it does not depend on ``DataConfig.node_types``."""
    appended = rows.sort_values(["frame", "order"], kind="stable").reset_index(drop=True)
    return appended.iloc[np.argsort(appended["frame"].to_numpy(dtype=object), kind="quicksort")]


def build_scene(nusc, scene: dict, ann: pd.DataFrame, nusc_map, config: DataConfig,
                counts: Counter) -> Optional[SceneArrays]:
    """One scene's arrays, or None (counted in ``counts``) if no agent survives.

    ``ann`` is this scene's slice of :func:`annotation_table` with ``frame``,
    ``order`` (position in the sample's annotation list) and ``type`` columns."""
    samples = scene_samples(nusc, scene, config.last_keyframe)
    num_frames = len(samples)
    kept = ann[(ann["type"] >= 0) & (ann["frame"] < num_frames)]
    rows = pd.DataFrame({"frame": kept["frame"], "order": kept["order"], "agent": kept["instance_token"],
                         "type": kept["type"], "robot": False, "x": kept["x"], "y": kept["y"],
                         "yaw": kept["yaw"], "length": kept["length"], "width": kept["width"],
                         "height": kept["height"]})
    rows = pd.concat([rows, _ego_rows(nusc, samples, scene["name"])], ignore_index=True)
    rows = original_row_order(rows)
    rows = rows[rows["type"].isin([NODE_TYPE_IDS[t] for t in config.node_types])].reset_index(drop=True)
    if rows.empty:
        counts["scene_without_agents"] += 1
        return None
    origin = np.round(np.array([rows["x"].min(), rows["y"].min()]) - config.map_margin)
    box_max = np.round(np.array([rows["x"].max(), rows["y"].max()]) + config.map_margin)

    codes, agent_keys = pd.factorize(rows["agent"])  # first-appearance order, as pd.unique
    frame = rows["frame"].to_numpy()
    num = len(agent_keys)
    first, last, keep = contiguous_tracks(codes, frame, num, num_frames, counts)
    if not keep.any():
        counts["scene_without_agents"] += 1
        return None
    row_keep, codes_k, num_k = kept_observations(codes, keep)
    frame_k, sub = frame[row_keep], rows[row_keep]
    xy = on_frame_grid(codes_k, frame_k, sub[["x", "y"]].to_numpy(), num_k, num_frames)
    heading = on_frame_grid(codes_k, frame_k, sub["yaw"].to_numpy(), num_k, num_frames)
    first_row = np.unique(codes_k, return_index=True)[1]
    agent_type = sub["type"].to_numpy()[first_row].astype(np.int8)
    is_robot = sub["robot"].to_numpy()[first_row].astype(bool)
    is_vehicle = agent_type == NODE_TYPE_IDS["VEHICLE"]
    first, last = first[keep], last[keep]
    state, stationary, curvature, track_len = track_states(
        xy - origin, heading, first, last, is_vehicle, is_vehicle & ~is_robot, config.dt,
        config.derivative, config.ekf_measurement_noise, config.stationary_path_length,
        config.freeze_to_scene_end)
    if config.freeze_to_scene_end:
        last = frozen_last_frames(first, last, stationary, num_frames)

    vehicle_map = pedestrian_map = None
    if nusc_map is not None:
        vehicle_map, pedestrian_map = rasterise_scene(nusc_map, origin, box_max, config.map_resolution)
    risk = ann  # every annotated road user, whatever its type or attribute
    log = nusc.get("log", scene["log_token"])
    return SceneArrays(
        name=scene["name"], map_name=log["location"], dt=config.dt, origin=origin,
        agent_id=np.asarray(agent_keys[keep], dtype=str), agent_type=agent_type, is_robot=is_robot,
        first_frame=first, last_frame=last, stationary=stationary, curvature=curvature,
        track_length=track_len, size=sub[["length", "width", "height"]].to_numpy()[first_row],
        state=state, pos_raw=xy, risk_frame=risk["frame"].to_numpy().astype(np.int32),
        risk_xy=risk[["x", "y"]].to_numpy(np.float64),
        risk_role=risk_roles(risk["category"], risk["moving"], risk["rider"]),
        map_resolution=config.map_resolution if nusc_map is not None else 0.0,
        map_vehicle=vehicle_map, map_pedestrian=pedestrian_map)


def load_nuscenes(dataroot: str | Path, version: str, scenes: str = "all", config: Optional[DataConfig] = None,
                  with_maps: bool = True, progress: bool = True, nusc=None) -> tuple[list[SceneArrays], dict]:
    """Scenes of ``version`` under ``dataroot`` (``scenes`` = 'all' or a split
    name) and a report of counts (scenes, agents per type, stationary vehicles,
    dropped per reason). ``nusc``: an already opened NuScenes of that dataroot."""
    config = config or DataConfig()
    nusc = nusc or open_nuscenes(dataroot, version)
    names = split_scene_names(dataroot, version, scenes)
    records = nusc.scene if names is None else [s for s in nusc.scene if s["name"] in set(names)]
    counts: Counter = Counter()
    if names is not None:
        counts["split_scene_not_in_dataset"] = len(set(names) - {s["name"] for s in nusc.scene})
    blacklist = set(config.scene_blacklist)
    selected = []
    for record in records:
        if _scene_number(record["name"]) in blacklist:
            counts["scene_blacklisted"] += 1
        else:
            selected.append(record)
    maps = {}
    if with_maps:  # fail on a bad map before any scene is built
        for location in sorted({nusc.get("log", s["log_token"])["location"] for s in selected}):
            maps[location] = load_map(dataroot, location)

    ann = annotation_table(nusc)
    sample_frame, sample_scene, ann_order = {}, {}, {}
    for index, record in enumerate(selected):
        for frame, sample in enumerate(scene_samples(nusc, record)):
            sample_frame[sample["token"]] = frame
            sample_scene[sample["token"]] = index
            for order, token in enumerate(sample["anns"]):
                ann_order[token] = order  # position within its sample's annotation list
    tokens = pd.Series([a["token"] for a in nusc.sample_annotation], index=ann.index)
    ann["scene"] = ann["sample_token"].map(sample_scene)
    ann = ann[ann["scene"].notna()].copy()
    ann["scene"] = ann["scene"].astype(np.int64)
    ann["frame"] = ann["sample_token"].map(sample_frame).astype(np.int64)
    ann["order"] = tokens[ann.index].map(ann_order).astype(np.int64)
    ann["type"], reasons = classify(ann["category"], ann["attribute"])
    counts.update(reasons)

    out = []
    groups = dict(tuple(ann.groupby("scene")))
    empty = ann.iloc[:0]
    for index, record in enumerate(tqdm(selected, desc="nuScenes scenes", disable=not progress)):
        location = nusc.get("log", record["log_token"])["location"]
        scene = build_scene(nusc, record, groups.get(index, empty), maps.get(location), config, counts)
        if scene is not None:
            out.append(scene)
    return out, scene_report(out, counts)


def scene_report(scenes: list[SceneArrays], dropped: Counter) -> dict:
    """Counts of a preprocessing run: scenes, agents per type (ego included),
    stationary vehicles, dropped per reason."""
    agents = Counter()
    for scene in scenes:
        for name, code in NODE_TYPE_IDS.items():
            agents[name] += int((scene.agent_type == code).sum())
    return {
        "scenes": len(scenes),
        "frames": int(sum(s.num_frames for s in scenes)),
        "agents": dict(agents),
        "robot_nodes": int(sum(int(s.is_robot.sum()) for s in scenes)),
        "stationary_vehicles": int(sum(int(s.stationary.sum()) for s in scenes)),
        "dropped": {k: int(v) for k, v in sorted(dropped.items())},
    }
