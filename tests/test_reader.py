"""Both datasets behind one reader interface (``data.reader.SceneReader``):
their splits, the defaults an experiment takes, and their splits through the
scene cache."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from nuscenes_fixture import FixtureAgent, FixtureScene, straight, write_nuscenes_fixture

from riskpred.data.config import eth_ucy_config, nuscenes_config
from riskpred.data.eth_ucy import EthUcyReader
from riskpred.data.nuscenes import NuScenesReader
from riskpred.data.reader import SceneReader, cached_split

T = 12


def _nuscenes(root: Path) -> NuScenesReader:
    scenes = [FixtureScene(name, T, straight(x0, 200, 5, 0, T),
                           agents=[FixtureAgent("vehicle.car", range(T), straight(x0 + 10, 196, 6, 0, T))])
              for name, x0 in (("scene-9301", 200), ("scene-9302", 260))]
    write_nuscenes_fixture(root, scenes, "v0.1-reader", splits={"train": ["scene-9301"], "test": ["scene-9302"]})
    return NuScenesReader(root, "v0.1-reader")


def _eth_ucy(root: Path) -> EthUcyReader:
    rng = np.random.default_rng(0)
    for data_class in ("train", "val", "test"):
        folder = root / "zara1" / data_class
        folder.mkdir(parents=True)
        rows = [f"{10 * t}\t{track}\t{0.5 * t + rng.normal(0, 0.01):.3f}\t{track + 0.1 * t:.3f}"
                for track in range(3) for t in range(20)]
        (folder / f"crowd_{data_class}.txt").write_text("\n".join(rows) + "\n")
    return EthUcyReader(root, "zara1")


@pytest.mark.parametrize("make, config", [(_nuscenes, nuscenes_config), (_eth_ucy, eth_ucy_config)])
def test_each_reader_names_its_splits_and_reads_them_through_the_cache(tmp_path, make, config):
    reader: SceneReader = make(tmp_path / "data")
    lists, where = reader.splits()
    train, test = reader.default_splits()
    assert {train, test} <= set(lists) and where
    assert set(lists[train]) <= set(reader.scene_names())
    scenes, report = cached_split(reader, train, config(), tmp_path / "cache")
    assert scenes and report["scenes"] == len(scenes)
    again, _ = cached_split(reader, train, config(), tmp_path / "cache")  # read back from the cache
    assert [s.name for s in again] == [s.name for s in scenes]
    np.testing.assert_array_equal(again[0].state, scenes[0].state)
    assert len(list((tmp_path / "cache").iterdir())) == 1  # one set, keyed by config and source
    assert reader.source(train)["dataset"] in ("nuscenes", "eth_ucy")


def test_an_unknown_eth_ucy_scene_is_refused_in_one_line(tmp_path):
    with pytest.raises(ValueError, match="expected one of"):
        EthUcyReader(tmp_path, "zara9")
