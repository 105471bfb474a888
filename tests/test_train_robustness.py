"""Bad input to the commands is refused in one line (exit 2, no traceback)
before anything is written: a device this torch cannot use, bad numbers and
paths, a dataroot or split without scenes, a run with no example to train or
evaluate; and a failed run leaves no half-written output folder behind."""
from __future__ import annotations

import pandas as pd
import pytest
import torch

from riskpred import cli
from riskpred.commands import check_device

pytestmark = pytest.mark.usefixtures("one_thread")


def refusal(capsys) -> str:
    """The one line a refused command printed on stderr."""
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


# ------------------------------------------------------------------ device
@pytest.mark.skipif(torch.version.cuda is not None, reason="this torch is a CUDA build")
@pytest.mark.parametrize("command", [
    ["train", "--out", "{out}"],
    ["eth-ucy", "--scene", "zara1", "--out", "{out}"],
    ["evaluate", "--checkpoint", "{out}", "--eth-ucy", "zara1", "--out", "{out}"],
    ["diagnose-latent", "--run", "{out}", "--csv", "{out}/latent.csv"],
])
def test_cuda_on_a_cpu_build_is_refused_up_front(command, tmp_path, capsys):
    out = tmp_path / "out"
    assert cli.main([a.format(out=out) for a in command] + ["--device", "cuda"]) == 2
    line = refusal(capsys)
    assert line == (f"riskpred {command[0]}: error: this torch is a CPU build; use --device cpu, or install a "
                    f"CUDA build: pip install torch=={torch.__version__.split('+')[0]} "
                    "--index-url https://download.pytorch.org/whl/cu126")
    assert not out.exists()


def test_device_strings_torch_cannot_use(monkeypatch):
    check_device("cpu")
    with pytest.raises(ValueError, match="--device gpu: not a torch device"):
        check_device("gpu")
    monkeypatch.setattr(torch.version, "cuda", "12.6")  # a CUDA build ...
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 0)  # ... on a machine without a GPU
    with pytest.raises(ValueError, match="CUDA build but sees no GPU"):
        check_device("cuda")
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    check_device("cuda:1")
    with pytest.raises(ValueError, match=r"--device cuda:2: this machine shows 2 GPU\(s\), cuda:0 to cuda:1"):
        check_device("cuda:2")


# ------------------------------------------------------------- train input
@pytest.fixture(scope="module")
def dataroot(tmp_path_factory):
    from nuscenes_fixture import write_nuscenes_fixture
    from test_train_command import VERSION, _scene

    splits = {"train": ["scene-9101"], "test": ["scene-9102"], "empty": [], "elsewhere": ["scene-0001"]}
    return write_nuscenes_fixture(tmp_path_factory.mktemp("robust"), [_scene("scene-9101", 200),
                                                                      _scene("scene-9102", 260)], VERSION,
                                  splits=splits)


@pytest.fixture
def train_args(dataroot, tmp_path, monkeypatch):
    """``riskpred train`` on the fixture into ``tmp_path/run``, one short epoch."""
    from test_train_command import VERSION

    monkeypatch.setenv("RISKPRED_CACHE", str(tmp_path / "cache"))
    return ["train", "--dataroot", str(dataroot), "--version", VERSION, "--epochs", "1", "--kde-samples", "10",
            "--out", str(tmp_path / "run")]


@pytest.mark.parametrize("option,value", [("--batch-size", "-5"), ("--batch-size", "0"), ("--epochs", "0"),
                                          ("--kde-samples", "0"), ("--train-stride", "0"),
                                          ("--eval-stride", "-1"), ("--seed", "-1"), ("--seed", str(2**32)),
                                          ("--checkpoint-every", "-1")])
def test_bad_numbers_are_refused_before_anything_is_written(option, value, train_args, tmp_path, capsys):
    assert cli.main(train_args + [option, value]) == 2
    line = refusal(capsys)
    assert line.startswith(f"riskpred train: error: {option}: expected ") and line.endswith(f"got {value}")
    assert not (tmp_path / "run").exists() and not (tmp_path / "cache").exists()


def test_an_output_folder_the_run_cannot_use(train_args, tmp_path, capsys):
    (tmp_path / "run").write_text("a file")
    assert cli.main(train_args) == 2
    assert refusal(capsys).endswith("run: exists and is not a folder")
    (tmp_path / "run").unlink()
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "notes.txt").write_text("keep me")
    assert cli.main(train_args + ["--fresh"]) == 2
    assert "no run of riskpred train" in refusal(capsys) and (tmp_path / "run" / "notes.txt").is_file()


@pytest.mark.parametrize("extra,expected", [
    (["--train-stride", "50"], "--train-split train: 0 VEHICLE training examples in its 1 scene(s) at "
                               "--train-stride 50 (18 at stride 1); pass a smaller --train-stride"),
    (["--eval-stride", "50"], "--test-split test: 0 test examples in its 1 scene(s) at --eval-stride 50 "
                              "(20 at stride 1); pass a smaller --eval-stride"),
])
def test_a_run_with_nothing_to_train_or_evaluate_is_refused(extra, expected, train_args, tmp_path, capsys):
    assert cli.main(train_args + extra) == 2
    assert refusal(capsys) == f"riskpred train: error: {expected}"
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("extra,expected", [
    (["--train-split", "empty"], "--train-split empty: {root}/splits.json lists no scene for it; {root} has 2 "
                                 "scene(s) (scene-9101, scene-9102); pass --train-split with a split that has some "
                                 "of them (test, train)"),
    (["--test-split", "elsewhere"], "--test-split elsewhere: all 1 of its scenes are missing from the dataroot; "
                                    "{root} has 2 scene(s) (scene-9101, scene-9102); pass --test-split with a split "
                                    "that has some of them (test, train)"),
    (["--test-split", "nope"], "--test-split nope: no such split in {root}/splits.json; available: elsewhere, "
                               "empty, test, train"),
])
def test_a_split_without_scenes_in_the_dataroot_is_refused(extra, expected, dataroot, train_args, tmp_path,
                                                          capsys):
    from test_train_command import VERSION

    assert cli.main(train_args + extra) == 2
    assert refusal(capsys) == f"riskpred train: error: {expected.format(root=dataroot / VERSION)}"
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("where", ["missing", "version folder", "unknown version"])
def test_train_checks_the_dataroot_as_preprocess_does(where, dataroot, tmp_path, capsys):
    from test_train_command import VERSION

    root, version = {"missing": (tmp_path / "nowhere", VERSION), "version folder": (dataroot / VERSION, VERSION),
                     "unknown version": (dataroot, "v9.9-unknown")}[where]
    common = ["--dataroot", str(root), "--version", version]
    assert cli.main(["preprocess", *common, "--out", str(tmp_path / "scenes")]) == 2
    by_preprocess = refusal(capsys).split(": error: ", 1)[1]
    assert cli.main(["train", *common, "--out", str(tmp_path / "run")]) == 2
    assert refusal(capsys).split(": error: ", 1)[1] == by_preprocess
    assert not (tmp_path / "run").exists() and not (tmp_path / "scenes").exists()


# ------------------------------------------------------------- failed runs
def test_a_failed_run_removes_the_folder_it_created_unless_an_epoch_finished(train_args, tmp_path, monkeypatch,
                                                                             capsys):
    import riskpred.experiments.study as experiment

    def broken(*_args, **_kwargs):
        raise RuntimeError("injected")

    out = tmp_path / "run"
    with monkeypatch.context() as patch:  # fails after heatmaps.npz, before any epoch
        patch.setattr(experiment, "train_scheme", broken)
        assert cli.main(train_args) == 2
    assert refusal(capsys) == "riskpred train: error: injected" and not out.exists()
    with monkeypatch.context() as patch:  # fails after training: the finished epoch stays, to be resumed
        patch.setattr(experiment, "evaluate", broken)
        assert cli.main(train_args) == 2
    assert list(out.rglob("epoch_0001.pt")) and not (out / "metrics.json").exists()
    capsys.readouterr()
    assert cli.main(train_args) == 0 and (out / "metrics.json").is_file()
    before = sorted(p.relative_to(out) for p in out.rglob("*"))
    with monkeypatch.context() as patch:  # the folder of an earlier run is never removed
        patch.setattr(experiment, "evaluate", broken)
        assert cli.main(train_args + ["--epochs", "2"]) == 2
    assert set(before) <= {p.relative_to(out) for p in out.rglob("*")}


def test_a_run_stopped_within_an_epoch_resumes_there_to_the_uninterrupted_result(train_args, tmp_path, monkeypatch,
                                                                                  capsys):
    """Batches of 2 (several per epoch), a partial checkpoint after each: the
    run fails after its third step; the folder stays (its partial checkpoint),
    and the same command ends with the uninterrupted run's checkpoint and errors."""
    import riskpred.training.loop as loop
    from riskpred.training.checkpoints import load_checkpoint, partial_file

    uninterrupted = [a if a != str(tmp_path / "run") else str(tmp_path / "whole") for a in train_args]
    assert cli.main(uninterrupted + ["--batch-size", "2"]) == 0
    step, steps = loop.train_step, []

    def failing_after_three(*args, **kwargs):
        if len(steps) == 3:
            raise RuntimeError("stopped")
        steps.append(1)
        return step(*args, **kwargs)

    args = train_args + ["--batch-size", "2", "--checkpoint-every", "1"]
    with monkeypatch.context() as patch:
        patch.setattr(loop, "train_step", failing_after_three)
        assert cli.main(args) == 2
    out = tmp_path / "run"
    partial = partial_file(out / "checkpoints")
    assert capsys.readouterr().err.strip().splitlines()[-1] == "riskpred train: error: stopped"  # after the bar
    assert partial.is_file()
    assert load_checkpoint(partial)["within"]["batches"] == 3 and not list(out.rglob("epoch_*.pt"))
    assert cli.main(args) == 0 and not partial.exists()
    whole, resumed = (load_checkpoint(tmp_path / name / "checkpoints" / "epoch_0001.pt") for name in ("whole", "run"))
    for name, value in whole["model"].items():
        assert torch.equal(value, resumed["model"][name]), name
    assert resumed["history"] == whole["history"]
    assert [s.get("start_batch") for s in resumed["segments"]] == [None, 3]
    tables = [pd.read_csv(tmp_path / name / "per_example.csv.gz") for name in ("whole", "run")]
    pd.testing.assert_frame_equal(*tables)
