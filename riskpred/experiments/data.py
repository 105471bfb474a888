"""Dataset glue shared by every notebook: where the data are (a nuScenes
dataroot or the embedded sample city), which splits train and test, the
cached scene arrays of a split, each map's extent, and the location-risk
heatmaps of the training scenes.

Frames: scene arrays hold states in a per-scene frame; ``pos_raw``, the risk
tables and the heatmaps are in the map's global frame (metres, x east, y north).
"""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import pandas as pd

from riskpred.data.config import DataConfig, nuscenes_config
from riskpred.data.nuscenes import NuScenesReader
from riskpred.data.reader import SceneReader, cached_split
from riskpred.data.scenes import SceneArrays
from riskpred.experiments.config import DataSource
from riskpred.risk import HeatmapConfig, RiskHeatmap, build_heatmap, location_weights
from riskpred.runtime import paths
from riskpred.runtime.notices import describe, warn


def dataset_location(dataroot: str | None, version: str, seed: int = 0) -> tuple[Path, str]:
    """The dataroot and version to read: a given nuScenes-format dataroot
    (checked as ``riskpred preprocess`` checks it: it exists, is not the version
    folder itself, and holds the version's tables), or (``dataroot`` None) the
    embedded sample city, built or reused in the cache."""
    if dataroot:
        from riskpred.data.nuscenes import check_dataroot

        root = paths.resolve(dataroot)
        check_dataroot(root, version)
        return root, version
    from riskpred.data.sample_city import build_sample_city

    built = build_sample_city(paths.cache_dir() / "sample_city", seed=seed)
    return Path(built["dataroot"]), built["version"]


def load_scenes(dataroot: Path, version: str, split: str, config: DataConfig | None = None,
                cache_root: Path | None = None, progress: bool = False) -> tuple[list[SceneArrays], dict]:
    """Scene arrays of one split of a nuScenes-format dataroot (cached, keyed by
    the preprocessing config and the source: ``data.reader.cached_split``) and
    the report of what was loaded and dropped. No progress bar by default: a
    notebook's output must not depend on whether the cache was already there."""
    return cached_split(NuScenesReader(Path(dataroot), version), split, config or nuscenes_config(),
                        cache_root or paths.cache_dir() / "scenes", progress=progress)


def experiment_splits(dataroot: Path, version: str) -> tuple[str, str]:
    """(train split, test split) of a nuScenes-format dataroot when none is
    named (``NuScenesReader.default_splits``)."""
    return NuScenesReader(Path(dataroot), version).default_splits()


def check_splits(reader: SceneReader, splits: Mapping[str, str]) -> None:
    """Refuse a split none of whose scenes is in the dataset (a run on it
    would train or evaluate on nothing), in one line: which split, how many of
    its scenes are missing, which scenes the dataset has and which splits of
    the same lists have some of them. ``splits`` maps the option that chose
    each split (e.g. ``--test-split``) to the split's name."""
    lists, source = reader.splits()
    present = set(reader.scene_names())
    for option, split in splits.items():
        if split == "all":
            continue
        if split not in lists:
            raise ValueError(f"{option} {split}: no such split in {source}; available: {', '.join(sorted(lists))}")
        if present & set(lists[split]):
            continue
        missing = (f"all {len(lists[split])} of its scenes are missing from the dataroot" if lists[split]
                   else f"{source} lists no scene for it")
        usable = sorted(name for name, names in lists.items() if present & set(names))
        instead = f" ({', '.join(usable)})" if usable else ""
        raise ValueError(f"{option} {split}: {missing}; {reader.location()} has {len(present)} scene(s) "
                         f"({_first_names(present)}); pass {option} with a split that has some of them{instead}")


def checked_splits(dataroot: Path, version: str, train_split: str | None = None,
                   test_split: str | None = None) -> tuple[str, str]:
    """(train split, test split) of a nuScenes-format dataroot: the ones given,
    the others the reader's defaults, each with scenes in the dataroot
    (``check_splits``, one line otherwise)."""
    reader = NuScenesReader(Path(dataroot), version)
    if train_split is None or test_split is None:
        default_train, default_test = reader.default_splits()
        train_split, test_split = train_split or default_train, test_split or default_test
    check_splits(reader, {"--train-split": train_split, "--test-split": test_split})
    return train_split, test_split


@dataclass
class ExperimentData:
    """Where an experiment's scenes come from and the scenes of its two splits."""

    root: Path
    version: str
    train_split: str
    test_split: str
    train_scenes: list[SceneArrays]
    test_scenes: list[SceneArrays]

    @property
    def map_names(self) -> list[str]:
        """Every map of either split (the heatmaps get an extent for each)."""
        return sorted({s.map_name for s in self.train_scenes + self.test_scenes})


def load_experiment_data(source: DataSource = DataSource()) -> ExperimentData:
    """The one entry point to an experiment's data, for the study, the train
    command, the notebooks and the tests: the dataroot (checked; None: the
    sample city of ``source.city_seed``), the splits (``checked_splits``) and
    their cached scene arrays."""
    root, version = dataset_location(source.dataroot, source.version, seed=source.city_seed)
    train_split, test_split = checked_splits(root, version, source.train_split, source.test_split)
    return ExperimentData(root, version, train_split, test_split, load_scenes(root, version, train_split)[0],
                          load_scenes(root, version, test_split)[0])


def experiment_heatmaps(data: ExperimentData, config: HeatmapConfig | None = None,
                        path: Path | None = None) -> dict[str, RiskHeatmap]:
    """The location-risk heatmaps of an experiment: built from its training
    scenes on the extents of every map of either split. With ``path`` (a run's
    ``heatmaps.npz``) they are read from there, or built and written there; the
    file is derived data, so one that does not read back is rebuilt, with a
    one-line warning, to the same values."""
    from riskpred.risk import load_heatmaps, save_heatmaps

    if path is not None and Path(path).is_file():
        try:
            return load_heatmaps(path)
        except Exception as error:
            warn(f"{path} is unreadable ({describe(error)}); rebuilding it")
    heatmaps = location_heatmaps(data.train_scenes, map_extents(data.root, data.map_names), config)
    if path is not None:
        save_heatmaps(heatmaps, path)
    return heatmaps


def _first_names(names, shown: int = 4) -> str:
    ordered = sorted(names)
    return ", ".join(ordered[:shown]) + (", ..." if len(ordered) > shown else "") if ordered else "none"


EXTENT_CACHE_VERSION = 1  # bump when the extent computation below changes


def map_extents(dataroot: Path, locations: Sequence[str],
                cache_root: Path | None = None) -> dict[str, tuple[float, float, float, float]]:
    """(x_min, x_max, y_min, y_max) of each map's drivable area (global, m):
    the extent of its 100 x 100 risk grid.

    Each extent is cached under ``cache_root`` (default ``<cache>/map_extents``),
    keyed by the SHA-256 of the map expansion file's bytes: the devkit's map
    API and its imports take seconds per process, the hash a fraction of that.
    A cache record that does not read back is recomputed, with a one-line warning."""
    root = Path(cache_root) if cache_root is not None else paths.cache_dir() / "map_extents"
    extents = {}
    for location in sorted(set(locations)):
        map_file = Path(dataroot) / "maps" / "expansion" / f"{location}.json"
        digest = paths.file_sha256(map_file) if map_file.is_file() else None
        cached = root / f"{location}-{digest[:16]}.json" if digest else None
        if cached is not None and cached.is_file():
            try:
                extents[location] = _read_cached_extent(cached, digest)
                continue
            except ValueError as error:
                warn(f"{error}; recomputing it")
        extents[location] = _drivable_extent(dataroot, location)
        if cached is not None:
            _write_cached_extent(cached, location, digest, extents[location])
    return extents


def _drivable_extent(dataroot: Path, location: str) -> tuple[float, float, float, float]:
    from shapely.ops import unary_union

    from riskpred.data.nuscenes import load_map

    nusc_map = load_map(dataroot, location)
    polygons = [nusc_map.extract_polygon(token)
                for record in nusc_map.drivable_area for token in record["polygon_tokens"]]
    if not polygons:
        raise ValueError(f"{dataroot}/maps/expansion/{location}.json: no drivable_area polygon; "
                         "the risk grid spans the drivable area")
    x_min, y_min, x_max, y_max = unary_union(polygons).bounds
    return float(x_min), float(x_max), float(y_min), float(y_max)


def _read_cached_extent(path: Path, digest: str) -> tuple[float, float, float, float]:
    """The extent in a cache record; ValueError naming the file for any load error."""
    try:
        record = json.loads(path.read_text())
        extent = tuple(float(v) for v in record["extent"])
        ok = record["sha256"] == digest and record["version"] == EXTENT_CACHE_VERSION and len(extent) == 4
    except Exception as error:
        raise ValueError(f"{path}: not a map-extent cache record ({describe(error)})") from None
    if not ok:
        raise ValueError(f"{path}: records another map file or cache version than its name says")
    return extent  # type: ignore[return-value]


def _write_cached_extent(path: Path, location: str, digest: str,
                         extent: tuple[float, float, float, float]) -> None:
    record = {"location": location, "sha256": digest, "version": EXTENT_CACHE_VERSION,
              "extent": list(extent), "units": "m, global frame: x_min, x_max, y_min, y_max"}
    paths.atomic_write(path, lambda handle: handle.write(json.dumps(record, indent=2).encode()))


def location_heatmaps(scenes: Sequence[SceneArrays], extents: dict[str, tuple[float, float, float, float]],
                      config: HeatmapConfig | None = None) -> dict[str, RiskHeatmap]:
    """One heatmap per map from the closest moving-vehicle / VRU pair of every
    sample of ``scenes`` (the training scenes)."""
    config = config or HeatmapConfig()
    by_map: dict[str, list[SceneArrays]] = {}
    for scene in scenes:
        by_map.setdefault(scene.map_name, []).append(scene)
    heatmaps = {}
    for map_name, group in sorted(by_map.items()):
        if map_name not in extents:
            raise ValueError(f"map {map_name!r} of scene {group[0].name} has no extent; known: {sorted(extents)}")
        # a frame id unique over the scenes of this map: scene offset + frame
        offsets = np.cumsum([0] + [s.record_frames for s in group[:-1]])
        frame_id = np.concatenate([s.risk_frame.astype(np.int64) + o for s, o in zip(group, offsets)])
        xy = np.concatenate([s.risk_xy for s in group])  # [M, 2] global
        role = np.concatenate([s.risk_role for s in group])
        heatmaps[map_name] = build_heatmap(map_name, frame_id, xy, role, extents[map_name], config)
    return heatmaps




def example_metadata(scenes: Sequence[SceneArrays], node_type: str, heatmaps: dict[str, RiskHeatmap],
                     config: DataConfig | None = None, min_future: int | None = None,
                     batch_size: int = 4096) -> pd.DataFrame:
    """One row per example of ``node_type``: where it is (scene, t, agent,
    map, raw global x/y), how it moves (path length, maximum history speed,
    stationary history) and its location weight (1 outside every heatmap)."""
    from riskpred.data.examples import iterate_batches

    config = dataclasses.replace(config or nuscenes_config(), map_node_types=())  # no map patches needed
    frames = []
    for batch in iterate_batches(scenes, node_type, config, batch_size=batch_size, min_future=min_future):
        columns = batch_metadata(batch, scenes, heatmaps)
        columns["stationary_hist"] = batch.stationary_hist.cpu().numpy()
        frames.append(pd.DataFrame(columns))
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def batch_metadata(batch, scenes: Sequence[SceneArrays], heatmaps: dict[str, RiskHeatmap]) -> dict[str, np.ndarray]:
    """Per-example columns [B] of a batch: where it is (node type, scene, t,
    agent, map, raw global x/y), how it moves (path length, maximum history
    speed) and its location weight (1 on maps without a heatmap)."""
    scene_index = batch.scene_index.cpu().numpy()
    agent_index = batch.agent_index.cpu().numpy()
    map_names = np.asarray(batch.map_names, dtype=object)[batch.map_index.cpu().numpy()]
    pos = batch.pos_raw.cpu().numpy()
    known = np.isin(map_names, list(heatmaps))
    weight = np.ones(batch.size)
    if known.any():
        weight[known] = location_weights(list(map_names[known]), pos[known], heatmaps)
    return {
        "node_type": np.full(batch.size, batch.node_type, dtype=object),
        "scene": np.asarray([scenes[i].name for i in scene_index], dtype=object),
        "t": batch.timestep.cpu().numpy(),
        "agent": np.asarray([scenes[s].agent_id[a] for s, a in zip(scene_index, agent_index)], dtype=object),
        "map_name": map_names,
        "x": pos[:, 0],
        "y": pos[:, 1],
        "path_length": batch.path_length.cpu().numpy(),
        "max_hist_speed": batch.max_hist_speed.cpu().numpy(),
        "location_weight": weight,
    }


def run_data(run_dir: str | Path) -> tuple[Path, str, str]:
    """(dataroot, version, test split) that a run of ``riskpred train`` (or
    ``run_experiment``) was evaluated on, from its ``metrics.json``."""
    path = Path(run_dir) / "metrics.json"
    try:
        metrics = json.loads(path.read_text())
        return paths.from_portable(metrics["dataroot"]), metrics["version"], metrics["test_split"]
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise ValueError(f"{path}: expected the metrics.json of a riskpred train run with dataroot, version and "
                         f"test_split ({type(error).__name__}: {error})") from None
