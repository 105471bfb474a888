"""ETH/UCY text files (Trajectron++ leave-one-out splits) -> scene arrays.

Each ``.txt`` (tab-separated ``frame_id track_id x y``, metres) is one scene:
t = frame_id // 10 minus the file's smallest such value (dt 0.4 s), positions
minus the file's mean position (``origin``), pedestrians only, no map. Scene
names are ``<split>_<class>`` as the original (several files may share one).
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np
import pandas as pd

from .config import NODE_TYPE_IDS, DataConfig, eth_ucy_config
from .nuscenes import scene_report
from .scenes import SceneArrays, contiguous_tracks, kept_observations, on_frame_grid
from .smoothing import track_states

SPLITS = ("eth", "hotel", "univ", "zara1", "zara2")
DATA_CLASSES = ("train", "val", "test")


def read_eth_ucy_file(path: Path, name: str, config: DataConfig, counts: Counter) -> Optional[SceneArrays]:
    try:
        data = pd.read_csv(path, sep="\t", index_col=False, header=None)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as error:
        raise ValueError(f"{path}: not a tab-separated frame_id/track_id/x/y file ({error})") from None
    if data.shape[1] != 4:
        raise ValueError(f"{path}: {data.shape[1]} columns, expected 4 (frame_id, track_id, x, y)")
    data.columns = ["frame", "track", "x", "y"]
    try:
        frame = pd.to_numeric(data["frame"], downcast="integer").to_numpy()
        track = pd.to_numeric(data["track"], downcast="integer")
    except ValueError as error:
        raise ValueError(f"{path}: non-numeric frame or track id ({error})") from None
    frame = frame // 10
    frame = (frame - frame.min()).astype(np.int64)
    raw = data[["x", "y"]].to_numpy(np.float64)
    origin = raw.mean(axis=0)
    order = np.argsort(frame, kind="stable")
    frame, raw, track = frame[order], raw[order], track.astype(str).to_numpy()[order]
    codes, ids = pd.factorize(track)
    num, num_frames = len(ids), int(frame.max()) + 1
    first, last, keep = contiguous_tracks(codes, frame, num, num_frames, counts)
    if not keep.any():
        counts["scene_without_agents"] += 1
        return None
    rows, agent, k = kept_observations(codes, keep)
    pos_raw = on_frame_grid(agent, frame[rows], raw[rows], k, num_frames)
    no = np.zeros(k, bool)
    state, stationary, curvature, length = track_states(
        pos_raw - origin, np.where(np.isnan(pos_raw[..., 0]), np.nan, 0.0), first[keep], last[keep], no, no,
        config.dt, config.derivative)
    return SceneArrays(
        name=name, map_name="", dt=config.dt, origin=origin, agent_id=np.asarray(ids[keep], dtype=str),
        agent_type=np.full(k, NODE_TYPE_IDS["PEDESTRIAN"], np.int8), is_robot=no, first_frame=first[keep],
        last_frame=last[keep], stationary=stationary, curvature=curvature, track_length=length,
        size=np.zeros((k, 3)), state=state, pos_raw=pos_raw)


def load_eth_ucy(root: str | Path, split: str, data_class: str, config: Optional[DataConfig] = None
                 ) -> tuple[list[SceneArrays], dict]:
    """Scenes of ``root/<split>/<data_class>/*.txt`` (sorted by file name) and a report."""
    config = config or eth_ucy_config()
    if split not in SPLITS:
        raise ValueError(f"ETH/UCY split {split!r}; expected one of {SPLITS}")
    if data_class not in DATA_CLASSES:
        raise ValueError(f"ETH/UCY data class {data_class!r}; expected one of {DATA_CLASSES}")
    folder = Path(root) / split / data_class
    files = sorted(folder.glob("*.txt"))
    if not files:
        raise FileNotFoundError(f"{folder}: no .txt files (expected the Trajectron++ ETH/UCY layout; "
                                "`riskpred fetch-data --what eth_ucy` downloads it)")
    counts: Counter = Counter()
    scenes = [s for s in (read_eth_ucy_file(p, f"{split}_{data_class}", config, counts) for p in files) if s]
    return scenes, scene_report(scenes, counts)


@dataclass(frozen=True)
class EthUcyReader:
    """One leave-one-out ``scene`` (eth, hotel, univ, zara1, zara2) of the
    Trajectron++ ETH/UCY layout under ``root`` as a ``data.reader.SceneReader``:
    its data classes (train, val, test) are the splits."""

    root: Path
    scene: str

    def __post_init__(self) -> None:
        if self.scene not in SPLITS:
            raise ValueError(f"ETH/UCY split {self.scene!r}; expected one of {SPLITS}")

    def splits(self) -> tuple[dict[str, list[str]], str]:
        folder = Path(self.location())
        return ({data_class: [f"{self.scene}_{data_class}"] * len(list((folder / data_class).glob("*.txt")))
                 for data_class in DATA_CLASSES}, str(folder))

    def scene_names(self) -> list[str]:
        return [name for names in self.splits()[0].values() for name in names]

    def location(self) -> str:
        return str(Path(self.root) / self.scene)

    def default_splits(self) -> tuple[str, str]:
        return "train", "test"

    def source(self, split: str) -> dict:
        return {"dataset": "eth_ucy", "root": str(self.root), "split": self.scene, "class": split}

    def read(self, split: str, config: DataConfig, progress: bool = False) -> tuple[list[SceneArrays], dict]:
        return load_eth_ucy(self.root, self.scene, split, config)
