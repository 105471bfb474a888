"""Build (or reuse) the SUMO sample city as a nuScenes dataroot.

Layout of ``out_dir`` (= the dataroot): ``<version>/*.json`` (13 tables +
splits.json), ``maps/expansion/<location>.json``, ``maps/<token>.png``
(semantic prior), ``maps/prediction/prediction_scenes.json`` (the
prediction-challenge agents of every scene, ``prediction_split.py``) and
``sample_city_manifest.json`` (seed, config hash, SUMO version, realism
figures, split sizes and challenge agents per split). The build runs in a
sibling temp folder that is renamed into place only when complete, under a
lock on ``.<name>.lock`` beside it: a second build of the same folder
meanwhile waits, then reuses the first's.
"""
from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import sumolib
from tqdm import tqdm

from riskpred.data.nuscenes import PREDICTION_SPLIT_FILE
from riskpred.runtime.locks import exclusive

from . import export, map_expansion
from .config import SampleCityConfig
from .demand import write_demand
from .network import build_network, resolve_binary
from .prediction_split import write_prediction_split
from .realism import location_figures, overall_figures
from .simulate import read_fcd, run_sumo, sumo_version
from .tracks import location_tracks

MANIFEST = "sample_city_manifest.json"
SCHEMA_VERSION = 2  # 2: maps/prediction/prediction_scenes.json (builds of 1 lack it and are rebuilt)


def _manifest_key(seed: int, cfg: SampleCityConfig, sumo: str) -> dict:
    return {"schema": SCHEMA_VERSION, "seed": seed, "config_hash": cfg.config_hash(), "sumo_version": sumo,
            "version": cfg.version}


def _reusable(out: Path, key: dict) -> dict | None:
    path = out / MANIFEST
    if not path.is_file():
        return None
    try:
        manifest = json.loads(path.read_text())
    except json.JSONDecodeError:
        return None
    if manifest.get("key") != key or not (out / key["version"] / "sample.json").is_file():
        return None
    if not (out / PREDICTION_SPLIT_FILE).is_file():
        return None
    return manifest


def _summary(out: Path, cfg: SampleCityConfig, manifest: dict, reused: bool, seconds: float) -> dict:
    return {"dataroot": str(out), "version": cfg.version, "locations": list(cfg.locations),
            "seed": manifest["key"]["seed"], "reused": reused, "build_seconds": round(seconds, 2),
            "realism": manifest["realism"], "realism_by_location": manifest["realism_by_location"]}


def build_sample_city(out_dir: str | os.PathLike, seed: int = 0, config: SampleCityConfig | None = None) -> dict:
    """Build the sample city into ``out_dir`` (reused when it holds the same build).

    Returns {dataroot, version, locations, seed, reused, build_seconds, realism,
    realism_by_location}. Raises ValueError for a bad config or seed and
    FileNotFoundError for a missing SUMO binary.
    """
    cfg = config or SampleCityConfig()
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"build_sample_city seed: expected a non-negative int, got {seed!r}")
    seed = int(seed)
    cfg.validate()
    resolve_binary(cfg.netconvert_binary)
    sumo = sumo_version(cfg.sumo_binary)
    out = Path(out_dir).resolve()
    key = _manifest_key(seed, cfg, sumo)
    start = time.perf_counter()
    manifest = _reusable(out, key)
    if manifest is not None:
        return _summary(out, cfg, manifest, True, time.perf_counter() - start)
    if out.exists() and (not out.is_dir() or (any(out.iterdir()) and not (out / MANIFEST).is_file())):
        raise ValueError(f"{out}: exists and is not a sample-city build (no {MANIFEST}); "
                         "expected a new, empty or previously built folder")
    with exclusive(out.parent / f".{out.name}.lock"):  # one build of ``out`` at a time
        manifest = _reusable(out, key)  # built while this one waited for the lock
        if manifest is not None:
            return _summary(out, cfg, manifest, True, time.perf_counter() - start)
        manifest = _build_in_place(out, seed, cfg, key)
    return _summary(out, cfg, manifest, False, time.perf_counter() - start)


def _build_in_place(out: Path, seed: int, cfg: SampleCityConfig, key: dict) -> dict:
    """Build into a sibling temp folder, then rename it to ``out`` (replacing an older build)."""
    tmp = out.parent / f".{out.name}.building-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    try:
        manifest = _build_into(tmp, seed, cfg, key)
        old = out.parent / f".{out.name}.old-{os.getpid()}"
        if out.exists():
            out.rename(old)
        tmp.rename(out)
        if old.exists():
            shutil.rmtree(old)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return manifest


def _build_into(root: Path, seed: int, cfg: SampleCityConfig, key: dict) -> dict:
    version_dir = root / cfg.version
    expansion_dir = root / "maps" / "expansion"
    work = root / "_sumo"
    for d in (version_dir, expansion_dir, work):
        d.mkdir(parents=True, exist_ok=True)
    tables: dict[str, list[pd.DataFrame]] = {}
    map_rows, splits = [], {"train": [], "val": [], "test": []}
    figures, all_anns, scene_offset = {}, [], 0
    for index, name in enumerate(tqdm(cfg.locations, desc="sample city", unit="location")):
        loc = cfg.location(name)
        net_path = build_network(loc, work, cfg.netconvert_binary)
        net = sumolib.net.readNet(str(net_path), withInternal=True, withPedestrianConnections=True)
        routes = work / f"{name}.rou.xml"
        demand = write_demand(loc, cfg, net, seed, routes)
        fcd = work / f"{name}.fcd.csv"
        run_sumo(cfg, cfg.sim_end_s(loc), net_path, routes, seed, fcd)
        tracks = location_tracks(read_fcd(fcd, cfg.warmup_s), cfg, name, demand.ego_ids, noise_seed=seed * 100 + index)
        expansion, drivable = map_expansion.build_map_expansion(net, name)
        export.write_json(expansion, expansion_dir / f"{name}.json")
        map_token = export.name_token(cfg.version, "map", name)
        mask_name = f"maps/{map_token}.png"
        if not cv2.imwrite(str(root / mask_name), map_expansion.semantic_prior(drivable, expansion["canvas_edge"])):
            raise RuntimeError(f"could not write {root / mask_name}")
        figures[name] = location_figures(tracks, drivable.bounds)
        figures[name].update(simulated_vehicles=demand.n_vehicles, simulated_parked=demand.n_parked,
                             simulated_pedestrians=demand.n_pedestrians)
        all_anns.append(tracks.anns)
        part = export.export_location(tracks, cfg, index, scene_offset, demand.ego_ids)
        scene_offset += len(part.tables["scene"])
        for table, frame in part.tables.items():
            tables.setdefault(table, []).append(frame)
        map_rows.append({"token": map_token, "filename": mask_name, "category": "semantic_prior",
                         "log_tokens": part.log_tokens})
        order = np.random.default_rng([seed, index]).permutation(len(part.scene_names_by_log))
        n_train, n_val, _ = cfg.split_counts(len(order))
        for rank, log in enumerate(order):
            split = "train" if rank < n_train else "val" if rank < n_train + n_val else "test"
            splits[split].extend(part.scene_names_by_log[log])
    for table, frame in export.static_tables(cfg.version).items():
        tables[table] = [frame]
    tables["map"] = [pd.DataFrame(map_rows)]
    for table, frames in tables.items():
        export.write_records(pd.concat(frames, ignore_index=True), version_dir / f"{table}.json")
    export.write_json({k: sorted(v) for k, v in splits.items()}, version_dir / "splits.json")
    shutil.rmtree(work)
    agents = write_prediction_split(root, cfg.version)  # reads the tables just written, with the devkit
    realism = overall_figures(figures, all_anns)
    manifest = {"key": key, "config": cfg.to_json(), "realism": realism, "realism_by_location": figures,
                "split_sizes": {k: len(v) for k, v in splits.items()},
                "prediction_challenge_agents": {k: sum(agents[name] for name in v) for k, v in splits.items()}}
    export.write_json(manifest, root / MANIFEST)
    return manifest
