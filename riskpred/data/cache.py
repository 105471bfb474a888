"""On-disk scene sets: ``DIR/scenes/*.npz`` + ``config.json`` + ``report.json``,
written into a temporary sibling folder and renamed into place, so a failed
run never leaves a half-written set. A cache folder is keyed by the config's
preprocessing hash and the source."""
from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import tempfile
from pathlib import Path
from typing import Callable, Optional, Sequence

from riskpred.runtime.notices import describe, warn
from riskpred.runtime.paths import atomic_write_json

from .config import DataConfig
from .examples import example_index
from .scenes import SCHEMA_VERSION, SceneArrays, load_scene, save_scene


def count_examples(scenes: Sequence[SceneArrays], config: DataConfig, min_history: Optional[int] = None,
                   min_future: Optional[int] = None) -> dict:
    """Examples per node type (no frequency multiplier), as ExampleBuilder.index."""
    return {node_type: len(example_index(scenes, node_type, config, min_history, min_future))
            for node_type in config.node_types}


def write_scene_set(out_dir: str | Path, scenes: Sequence[SceneArrays], report: dict, config: DataConfig,
                    source: Optional[dict] = None) -> Path:
    """Write ``scenes`` and ``report`` (with ``examples`` per node type added) to ``out_dir``, atomically."""
    out_dir = Path(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out_dir.parent, prefix=f".{out_dir.name}.tmp-"))
    try:
        (tmp / "scenes").mkdir()
        files = []
        for k, scene in enumerate(scenes):
            file = f"{k:05d}_{re.sub(r'[^A-Za-z0-9_.-]+', '_', scene.name)}.npz"
            save_scene(scene, tmp / "scenes" / file)
            files.append(file)
        report = dict(report)
        report["examples"] = count_examples(scenes, config)
        report["schema_version"] = SCHEMA_VERSION
        report["config_hash"] = config.preprocessing_hash()
        if source:
            report["source"] = source
        atomic_write_json(tmp / "config.json", config.to_dict())
        atomic_write_json(tmp / "index.json", {"schema_version": SCHEMA_VERSION, "scenes": files})
        atomic_write_json(tmp / "report.json", report)
        old = None
        if out_dir.exists():
            if not (out_dir / "index.json").is_file() and any(out_dir.iterdir()):
                raise ValueError(f"{out_dir}: exists and is not a scene set (no index.json); refusing to replace it")
            old = out_dir.with_name(f".{out_dir.name}.old-{os.getpid()}")
            os.replace(out_dir, old)
        os.replace(tmp, out_dir)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out_dir


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as error:  # missing, unreadable, not UTF-8 or not JSON
        raise ValueError(f"{path}: not a readable JSON file ({describe(error)})") from None


def read_scene_set(folder: str | Path) -> tuple[list[SceneArrays], dict, DataConfig]:
    folder = Path(folder)
    index_path = folder / "index.json"
    if not index_path.is_file():
        raise FileNotFoundError(f"{index_path}: not a scene set (run `riskpred preprocess` first)")
    index = _read_json(index_path)
    if index.get("schema_version") != SCHEMA_VERSION:
        raise ValueError(f"{index_path}: schema version {index.get('schema_version')}, expected {SCHEMA_VERSION}")
    scenes = [load_scene(folder / "scenes" / f) for f in index["scenes"]]
    report = _read_json(folder / "report.json")
    config = DataConfig.from_dict(_read_json(folder / "config.json"))
    return scenes, report, config


def cache_key(config: DataConfig, source: dict) -> str:
    payload = json.dumps({"config": config.preprocessing_hash(), "source": source,
                          "schema": SCHEMA_VERSION}, sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


def cached_scene_set(cache_root: str | Path, config: DataConfig, source: dict,
                     build: Callable[[], tuple[list[SceneArrays], dict]]
                     ) -> tuple[list[SceneArrays], dict, DataConfig]:
    """Read ``cache_root/<key>`` or build it with ``build()`` and write it first.
    A cached set that does not read back (a truncated or bit-flipped file, any
    load error) is derived data: it is rebuilt, with a one-line warning."""
    folder = Path(cache_root) / cache_key(config, source)
    if (folder / "report.json").is_file():
        try:
            return read_scene_set(folder)
        except Exception as error:
            warn(f"scene cache {folder} is unreadable ({describe(error)}); rebuilding it")
            scenes, report = build()
            shutil.rmtree(folder, ignore_errors=True)  # replaced whole, whatever of it is left
    else:
        scenes, report = build()
    if not (folder / "report.json").is_file():  # not written meanwhile by another process
        write_scene_set(folder, scenes, report, config, source)
    return read_scene_set(folder)
