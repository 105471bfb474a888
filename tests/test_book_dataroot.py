"""The whole book on a user's own nuScenes-format dataroot: a custom version, custom split names.

The dataroot is the project's hand-made fixture (tests/nuscenes_fixture.py)
under version ``v9.9-custom`` with splits ``fit`` and ``holdout`` that no
devkit list knows; every notebook of the ci book runs on it with the options
``riskpred book`` passes (``--version``, ``--train-split``, ``--test-split``).
A split without scenes in the dataroot is refused before any notebook runs.
"""
from __future__ import annotations

import dataclasses
import json

import pytest
from nuscenes_fixture import write_nuscenes_fixture
from test_train_command import _scene

from riskpred.book import runner as book
from riskpred.cli import main

VERSION = "v9.9-custom"
SPLITS = {"fit": ["scene-7001", "scene-7002"], "holdout": ["scene-7003"], "elsewhere": ["scene-0001"]}


@pytest.fixture(scope="module")
def dataroot(tmp_path_factory):
    root = tmp_path_factory.mktemp("userdata")
    scenes = [_scene("scene-7001", 200), _scene("scene-7002", 230), _scene("scene-7003", 260)]
    return write_nuscenes_fixture(root, scenes, VERSION, splits=SPLITS)


def test_a_split_without_scenes_fails_before_any_notebook(dataroot, tmp_path, capsys):
    out = tmp_path / "book"
    code = main(["book", "--profile", "ci", "--dataroot", str(dataroot), "--version", VERSION,
                 "--train-split", "fit", "--test-split", "elsewhere", "--out", str(out)])
    printed = capsys.readouterr().out.strip()
    assert code == 2 and "\n" not in printed
    assert "--test-split elsewhere" in printed and "1 of its scenes" in printed and "scene-7001" in printed
    assert not out.exists()


def test_an_unknown_version_fails_before_any_notebook(dataroot, tmp_path, capsys):
    code = main(["book", "--profile", "ci", "--dataroot", str(dataroot), "--version", "v1.0-mini",
                 "--out", str(tmp_path / "book")])
    printed = capsys.readouterr().out.strip()
    assert code == 2 and "\n" not in printed and "v1.0-mini" in printed
    assert not (tmp_path / "book").exists()


def test_the_whole_book_runs_on_a_custom_version_and_splits(dataroot, tmp_path, monkeypatch, shared_data):
    monkeypatch.setenv("RISKPRED_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("RISKPRED_SHARED_DATA", str(shared_data))
    ci = book.load_profile("ci")
    notebooks = {**ci.notebooks, "05_released_models": {**ci.notebooks.get("05_released_models", {}),
                                                         "eth_ucy_scenes": ["eth"], "eval_stride": 1,
                                                         "models_dir": str(tmp_path / "released")}}
    # the fixture's three short scenes hold 42 vehicle examples: every timestep's (the ci stride, 24, leaves none)
    parameters = {**ci.parameters, "results_dir": str(tmp_path / "runs"), "train_stride": 1, "eval_stride": 1}
    profile = dataclasses.replace(ci, parameters=parameters, notebooks=notebooks)
    extra = {"dataroot": str(dataroot), "version": VERSION, "train_split": "fit", "test_split": "holdout"}
    book.preflight({**profile.parameters, **extra})
    out = tmp_path / "book"
    summary = book.execute_book(profile, out_dir=out, extra_parameters=extra, log=lambda *_: None)
    assert [status for _, status, _ in summary] == ["ran"] * len(book.book_plan(profile))
    metrics = json.loads((tmp_path / "runs" / "baseline" / "seed0" / "metrics.json").read_text())
    assert (metrics["version"], metrics["train_split"], metrics["test_split"]) == (VERSION, "fit", "holdout")
    analysis = (out / "01_data_analysis.ipynb").read_text()
    assert "train split 'fit', test split 'holdout'" in analysis
