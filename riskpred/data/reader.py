"""A dataset as riskpred reads it: the ``SceneReader`` interface that the
nuScenes reader (``data.nuscenes.NuScenesReader``) and the ETH/UCY reader
(``data.eth_ucy.EthUcyReader``) implement, after trajdata's raw datasets: a
dataset names its splits and their scenes, says which split trains and which
tests when none is asked for, names what a split's scene arrays derive from,
and turns a split into scene arrays. ``cached_split`` serves every reader's
splits from the content-keyed scene cache."""
from __future__ import annotations

from pathlib import Path
from typing import Protocol

from riskpred.data.cache import cached_scene_set
from riskpred.data.config import DataConfig
from riskpred.data.scenes import SceneArrays


class SceneReader(Protocol):
    def splits(self) -> tuple[dict[str, list[str]], str]:
        """Every split with the names of its scenes, and where the lists come from (for messages)."""

    def scene_names(self) -> list[str]:
        """The scenes the dataset's files hold."""

    def location(self) -> str:
        """Where the files are, for messages."""

    def default_splits(self) -> tuple[str, str]:
        """(train split, test split) of an experiment that names neither."""

    def source(self, split: str) -> dict:
        """What the split's scene arrays derive from (JSON values): the scene cache's key."""

    def read(self, split: str, config: DataConfig, progress: bool = False) -> tuple[list[SceneArrays], dict]:
        """The split's scene arrays and the report of what was loaded and dropped."""


def cached_split(reader: SceneReader, split: str, config: DataConfig, cache_root: Path,
                 progress: bool = False) -> tuple[list[SceneArrays], dict]:
    """``reader.read(split)`` through the scene cache under ``cache_root``,
    keyed by the preprocessing config and ``reader.source(split)``."""
    scenes, report, _ = cached_scene_set(cache_root, config, reader.source(split),
                                         lambda: reader.read(split, config, progress=progress))
    return scenes, report
