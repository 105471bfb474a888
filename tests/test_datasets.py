"""The dataset glue: split choice, per-map heatmaps from scene risk tables,
the constant-velocity reference, and result collection."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from riskpred.data.scenes import ROLE_MOVING_VEHICLE, ROLE_VRU, SceneArrays
from riskpred.experiments import data as datasets
from riskpred.schema.results import collect_results


def _scene(name: str, map_name: str, frame, xy, role, frames: int = 4) -> SceneArrays:
    return SceneArrays(
        name=name, map_name=map_name, dt=0.5, origin=np.zeros(2), agent_id=np.array(["a"]),
        agent_type=np.array([1], np.int8), is_robot=np.array([False]), first_frame=np.array([0]),
        last_frame=np.array([frames - 1]), stationary=np.array([False]), curvature=np.zeros(1),
        track_length=np.zeros(1), size=np.ones((1, 3)), state=np.zeros((1, frames, 8), np.float32),
        pos_raw=np.zeros((1, frames, 2)), risk_frame=np.asarray(frame, np.int32),
        risk_xy=np.asarray(xy, np.float64), risk_role=np.asarray(role, np.int8))


def test_splits_official_and_custom(tmp_path: Path):
    assert datasets.experiment_splits(tmp_path, "v1.0-mini") == ("mini_train", "mini_val")
    assert datasets.experiment_splits(tmp_path, "v1.0-trainval") == ("train", "val")
    (tmp_path / "v-x").mkdir()
    (tmp_path / "v-x" / "splits.json").write_text(json.dumps({"train": ["scene-1"], "val": ["scene-2"]}))
    assert datasets.experiment_splits(tmp_path, "v-x") == ("train", "val")
    (tmp_path / "v-x" / "splits.json").write_text(json.dumps({"train": [], "val": [], "test": []}))
    assert datasets.experiment_splits(tmp_path, "v-x") == ("train", "test")
    with pytest.raises(FileNotFoundError, match="splits.json"):
        datasets.experiment_splits(tmp_path, "v-missing")


def test_heatmaps_count_each_scene_frame_once_per_map():
    V, P = ROLE_MOVING_VEHICLE, ROLE_VRU
    # scene 1, frame 0: vehicle at (0, 0), pedestrians at (1, 0) [closest] and (5, 0)
    one = _scene("scene-1", "m", [0, 0, 0], [[0, 0], [1, 0], [5, 0]], [V, P, P])
    # scene 2 reuses frame index 0 on the same map: it must count as another sample
    two = _scene("scene-2", "m", [0, 0], [[9, 9], [9.5, 9]], [V, P])
    other = _scene("scene-3", "n", [1, 1], [[0, 0], [0, 1]], [V, P])
    extents = {"m": (0.0, 10.0, 0.0, 10.0), "n": (-5.0, 5.0, -5.0, 5.0)}
    heatmaps = datasets.location_heatmaps([one, two, other], extents)
    counts = heatmaps["m"].counts
    assert counts.sum() == 2
    assert counts[0, 10] == 1  # VRU at (1, 0): row y 0, column x 1 m / 0.1 m per cell
    assert counts[90, 95] == 1  # VRU at (9.5, 9)
    assert heatmaps["n"].counts.sum() == 1
    with pytest.raises(ValueError, match="no extent"):
        datasets.location_heatmaps([one], {})


def test_constant_velocity_by_hand():
    from riskpred.model.constant_velocity import constant_velocity

    class _B:
        hist = torch.tensor([[[0.0, 0, 0, 0, 0, 0], [1.0, 2.0, 2.0, -1.0, 0, 0]]])  # [B=1, H+1=2, D=6]

    cv = constant_velocity(_B, horizon=3, dt=0.5)
    expected = torch.tensor([[[2.0, 1.5], [3.0, 1.0], [4.0, 0.5]]])
    assert torch.allclose(cv, expected)


def test_collect_results_names_the_folder(tmp_path: Path):
    with pytest.raises(FileNotFoundError, match=str(tmp_path)):
        collect_results(tmp_path)


def test_fingerprint_changes_when_a_table_changes(tmp_path: Path):
    import os

    from riskpred.data.nuscenes import dataroot_fingerprint as nuscenes_fingerprint

    (tmp_path / "v-x").mkdir()
    table = tmp_path / "v-x" / "scene.json"
    table.write_text("[]")
    before = nuscenes_fingerprint(tmp_path, "v-x")
    assert before == nuscenes_fingerprint(tmp_path, "v-x")
    table.write_text("[{}]")
    os.utime(table, ns=(1, 2))
    assert nuscenes_fingerprint(tmp_path, "v-x") != before


def test_map_extents_are_cached_by_the_map_files_bytes(tmp_path: Path, monkeypatch, capsys):
    from nuscenes_fixture import map_expansion

    import riskpred.data.nuscenes as nuscenes_adapter

    root, cache = tmp_path / "root", tmp_path / "extents"
    (root / "maps" / "expansion").mkdir(parents=True)
    map_file = root / "maps" / "expansion" / "tiny-town.json"
    map_file.write_text(json.dumps(map_expansion()))
    computed = datasets.map_extents(root, ["tiny-town", "tiny-town"], cache_root=cache)
    assert computed == {"tiny-town": (20.5, 580.5, 190.5, 209.5)}
    assert len(list(cache.glob("tiny-town-*.json"))) == 1 and not list(cache.glob(".*"))

    def no_devkit(*_args, **_kwargs):
        raise AssertionError("the cached extent should not load the map")

    monkeypatch.setattr(nuscenes_adapter, "load_map", no_devkit)
    assert datasets.map_extents(root, ["tiny-town"], cache_root=cache) == computed
    # another map file under the same name: its own key, computed again
    wider = map_expansion()
    for node in wider["node"]:
        node["x"] = node["x"] - 10.0
    map_file.write_text(json.dumps(wider))
    with pytest.raises(AssertionError, match="should not load"):
        datasets.map_extents(root, ["tiny-town"], cache_root=cache)
    monkeypatch.undo()
    assert datasets.map_extents(root, ["tiny-town"], cache_root=cache) == {"tiny-town": (10.5, 570.5, 190.5, 209.5)}
    assert len(list(cache.glob("tiny-town-*.json"))) == 2
    # a damaged record is recomputed, with a warning naming its file
    record = sorted(cache.glob("tiny-town-*.json"), key=lambda p: p.stat().st_mtime_ns)[-1]
    record.write_text("{")
    assert datasets.map_extents(root, ["tiny-town"], cache_root=cache) == {"tiny-town": (10.5, 570.5, 190.5, 209.5)}
    assert record.name in capsys.readouterr().err
    with pytest.raises(FileNotFoundError, match="nowhere.json"):
        datasets.map_extents(root, ["nowhere"], cache_root=cache)
