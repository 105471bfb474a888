"""Corrupt files: derived data (the scene cache, a run's heatmaps, the map-extent
cache) is rebuilt with a one-line warning naming the file; a corrupt input
(released weights, a checkpoint) is refused in one line naming the file and
what to do; a corrupt latest checkpoint is passed over when resuming."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from model_factory import make_batch
from nuscenes_fixture import write_nuscenes_fixture
from test_train_command import VERSION, _scene

from riskpred import cli
from riskpred.experiments import data as datasets
from riskpred.experiments.config import DataSource
from riskpred.model.config import ModelConfig
from riskpred.model.trajectron import Trajectron
from riskpred.training.checkpoints import checkpoint_path, load_checkpoint
from riskpred.training.config import TrainConfig
from riskpred.training.loop import train

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def dataroot(tmp_path_factory):
    return write_nuscenes_fixture(tmp_path_factory.mktemp("healfix"), [_scene("scene-9101", 200)], VERSION,
                                  splits={"train": ["scene-9101"], "test": []})


def truncate(path: Path) -> None:
    """Cut a file to half its bytes, as an interrupted copy leaves it."""
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def warnings_in(err: str) -> list[str]:
    return [line for line in err.splitlines() if line]


def test_a_truncated_scene_cache_is_rebuilt_with_one_warning(dataroot, tmp_path, capsys):
    cache = tmp_path / "scenes"
    scenes, _ = datasets.load_scenes(dataroot, VERSION, "train", cache_root=cache)
    [scene_file] = cache.glob("*/scenes/*.npz")
    truncate(scene_file)
    capsys.readouterr()
    again, _ = datasets.load_scenes(dataroot, VERSION, "train", cache_root=cache)
    [line] = warnings_in(capsys.readouterr().err)
    assert line.startswith("riskpred: warning: scene cache ") and str(scene_file) in line and "rebuilding" in line
    assert np.array_equal(again[0].state, scenes[0].state, equal_nan=True)
    datasets.load_scenes(dataroot, VERSION, "train", cache_root=cache)  # the rebuilt cache reads back
    assert capsys.readouterr().err == ""
    assert not list(cache.glob(".*"))  # no temporary folder left beside it


def test_unreadable_heatmaps_of_a_run_are_rebuilt_to_the_same_values(dataroot, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("RISKPRED_CACHE", str(tmp_path / "cache"))
    data = datasets.load_experiment_data(DataSource(str(dataroot), VERSION, train_split="train", test_split="train"))
    path = tmp_path / "run" / "heatmaps.npz"
    built = datasets.experiment_heatmaps(data, path=path)
    truncate(path)
    capsys.readouterr()
    rebuilt = datasets.experiment_heatmaps(data, path=path)
    [line] = warnings_in(capsys.readouterr().err)
    assert str(path) in line and "rebuilding" in line
    for name, heatmap in built.items():
        assert np.array_equal(rebuilt[name].weights, heatmap.weights)
    assert datasets.experiment_heatmaps(data, path=path)[name].weights.tolist() == heatmap.weights.tolist()
    assert capsys.readouterr().err == ""


def test_a_corrupt_map_extent_record_is_recomputed(dataroot, tmp_path, capsys):
    cache = tmp_path / "extents"
    extent = datasets.map_extents(dataroot, ["tiny-town"], cache_root=cache)
    [record] = cache.glob("*.json")
    record.write_text('{"extent": [1, 2')
    capsys.readouterr()
    assert datasets.map_extents(dataroot, ["tiny-town"], cache_root=cache) == extent
    [line] = warnings_in(capsys.readouterr().err)
    assert str(record) in line and "recomputing" in line
    assert json.loads(record.read_text())["extent"] == list(extent["tiny-town"])


def test_truncated_released_weights_are_refused_in_one_line(shared_data, tmp_path, capsys):
    config = shared_data / "trajectron_weights" / "eth_ucy" / "zara1_attention_radius_3.config.json"
    if not config.is_file():
        pytest.skip(f"released weights not found at {config.parent}")
    weights = tmp_path / "zara1_attention_radius_3-100.npz"
    np.savez(weights, a=np.zeros(1000))
    truncate(weights)
    out = tmp_path / "imported"
    assert cli.main(["import-weights", "--weights", str(weights), "--config", str(config), "--out", str(out)]) == 2
    [line] = warnings_in(capsys.readouterr().err)
    assert line.startswith(f"riskpred import-weights: error: {weights}: not a readable") and "copy it again" in line
    assert not out.exists()


def _model_and_batches():
    cfg = ModelConfig.int_ee_me(prediction_horizon=3, maximum_history_length=4)
    torch.manual_seed(123)
    return Trajectron(cfg), [make_batch(cfg, "PEDESTRIAN", B=4, seed=1), make_batch(cfg, "VEHICLE", B=4, seed=3)]


def test_a_truncated_checkpoint_is_refused_in_one_line(tmp_path, capsys):
    model, batches = _model_and_batches()
    train(model, batches, TrainConfig(epochs=1), tmp_path / "run", progress=False)
    path = checkpoint_path(tmp_path / "run", 1)
    truncate(path)
    assert cli.main(["evaluate", "--checkpoint", str(tmp_path / "run"), "--eth-ucy", "zara1",
                     "--out", str(tmp_path / "eval")]) == 2
    [line] = warnings_in(capsys.readouterr().err)
    assert line.startswith(f"riskpred evaluate: error: {path}: not a readable checkpoint") and "delete it" in line
    assert not (tmp_path / "eval").exists()


def test_a_corrupt_latest_checkpoint_falls_back_to_the_one_before(tmp_path, capsys):
    model, batches = _model_and_batches()
    whole = train(model, batches, TrainConfig(epochs=3, seed=7), tmp_path / "whole", progress=False)
    model, _ = _model_and_batches()
    train(model, batches, TrainConfig(epochs=2, seed=7), tmp_path / "cut", progress=False)
    truncate(checkpoint_path(tmp_path / "cut", 2))
    capsys.readouterr()
    model, _ = _model_and_batches()
    resumed = train(model, batches, TrainConfig(epochs=3, seed=7), tmp_path / "cut", progress=False)
    [line] = warnings_in(capsys.readouterr().err)
    assert str(checkpoint_path(tmp_path / "cut", 2)) in line and "resuming from the one before" in line
    assert resumed.epoch_losses == whole.epoch_losses  # epoch 2 retrained exactly, then epoch 3
    assert [(s["first_epoch"], s["last_epoch"]) for s in resumed.segments] == [(1, 1), (2, 3)]
    load_checkpoint(checkpoint_path(tmp_path / "cut", 2))  # rewritten whole
    truncate(checkpoint_path(tmp_path / "cut", 1))
    for epoch in (2, 3):
        truncate(checkpoint_path(tmp_path / "cut", epoch))
    with pytest.raises(ValueError, match="none of its 3 checkpoints is readable; pass --fresh"):
        train(model, batches, TrainConfig(epochs=4, seed=7), tmp_path / "cut", progress=False)
