"""`riskpred preprocess` end to end on a fixture dataroot; atomic scene sets; cache keys."""
from __future__ import annotations

import argparse
import json

import pytest
from nuscenes_fixture import FixtureAgent, FixtureScene, straight, write_nuscenes_fixture

from riskpred.commands import preprocess
from riskpred.data.cache import cache_key, cached_scene_set, read_scene_set
from riskpred.data.config import DataConfig, nuscenes_config

VERSION = "city-v1"


def parse(argv):
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    preprocess.register(sub)
    return parser.parse_args(["preprocess", *argv])


@pytest.fixture(scope="module")
def dataroot(tmp_path_factory):
    scenes = [
        FixtureScene("scene-0001", 10, straight(200, 200, 5, 0, 10), agents=[
            FixtureAgent("vehicle.car", range(10), straight(210, 196, 8, 0, 10)),
            FixtureAgent("human.pedestrian.adult", range(10), straight(220, 214, 1, 0, 10),
                         attribute="pedestrian.moving"),
            FixtureAgent("vehicle.car", range(10), straight(240, 204, 0.01, 0, 10), attribute="vehicle.stopped")]),
        FixtureScene("scene-0002", 8, straight(300, 200, 4, 0, 8)),
        FixtureScene("scene-0003", 1, straight(300, 200, 4, 0, 1)),  # no usable agent: counted skip
    ]
    splits = {"train": ["scene-0001", "scene-0003"], "val": ["scene-0002"], "test": []}
    return write_nuscenes_fixture(tmp_path_factory.mktemp("city"), scenes, VERSION, location="sumo-town",
                                  splits=splits)


def test_preprocess_writes_scenes_and_report(dataroot, tmp_path, capsys):
    out = tmp_path / "out"
    args = parse(["--dataroot", str(dataroot), "--version", VERSION, "--out", str(out), "--quiet"])
    assert args.func(args) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["scenes"] == 2
    assert report["agents"] == {"VEHICLE": 4, "PEDESTRIAN": 1}  # 2 egos, car, stopped car; ped
    assert report["stationary_vehicles"] == 1
    assert report["dropped"]["scene_without_agents"] == 1
    # examples: min 1 history + 6 future; each scene's last key frame dropped, as the original.
    # scene 1 (9 frames): 3 vehicles x 2 + ped 2; scene 2 (7 frames): none
    assert report["examples"] == {"VEHICLE": 6, "PEDESTRIAN": 2}
    scenes, again, config = read_scene_set(out)
    assert [s.name for s in scenes] == ["scene-0001", "scene-0002"] and scenes[0].map_name == "sumo-town"
    assert config == nuscenes_config() and again == report
    assert json.loads(capsys.readouterr().out)["examples"] == report["examples"]


def test_preprocess_split_and_error_leaves_nothing(dataroot, tmp_path):
    out = tmp_path / "val"
    args = parse(["--dataroot", str(dataroot), "--version", VERSION, "--scenes", "val", "--out", str(out), "--quiet"])
    args.func(args)
    assert json.loads((out / "report.json").read_text())["scenes"] == 1
    bad = parse(["--dataroot", str(dataroot / VERSION), "--version", VERSION, "--out", str(tmp_path / "x")])
    with pytest.raises(ValueError, match="ends with the version folder"):
        bad.func(bad)
    assert not (tmp_path / "x").exists()
    none = parse(["--dataroot", str(dataroot), "--version", VERSION, "--scenes", "test", "--out", str(tmp_path / "y")])
    with pytest.raises(ValueError, match="no usable scene"):
        none.func(none)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["val"]  # no temp folders left


def test_cache_keyed_by_config(tmp_path):
    calls = []

    def build():
        calls.append(1)
        return [], {"scenes": 0, "agents": {}, "stationary_vehicles": 0, "dropped": {}}

    source = {"dataset": "x"}
    cached_scene_set(tmp_path, DataConfig(), source, build)
    cached_scene_set(tmp_path, DataConfig(), source, build)
    assert len(calls) == 1
    assert cache_key(DataConfig(), source) != cache_key(DataConfig(derivative="causal"), source)
    # batching fields do not change the arrays
    assert cache_key(DataConfig(), source) == cache_key(DataConfig(max_history=4), source)


def test_eth_ucy_through_cli(tmp_path):
    from test_data_eth_ucy import ETH_UCY
    if not ETH_UCY.is_dir():
        pytest.skip(f"ETH/UCY data not found at {ETH_UCY} (set RISKPRED_SHARED_DATA)")
    out = tmp_path / "zara1"
    args = parse(["--dataroot", str(ETH_UCY), "--eth-ucy", "zara1", "--scenes", "train", "--out", str(out)])
    assert args.func(args) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["examples"] == {"PEDESTRIAN": 35875} and report["scenes"] == 7
