"""Training loop: resume equals uninterrupted training; checkpoint layout."""
import json

import pytest
import torch
from model_factory import tiny_training

from riskpred.model.config import ModelConfig
from riskpred.schema.runs import segment_epochs
from riskpred.training.checkpoints import (
    checkpoint_path,
    latest_checkpoint,
    load_checkpoint,
    partial_file,
    resume_point,
)
from riskpred.training.config import TrainConfig
from riskpred.training.loop import train

pytestmark = pytest.mark.usefixtures("one_thread")



def test_resume_equals_uninterrupted(tmp_path):
    model_a, batches = tiny_training()
    res_a = train(model_a, batches, TrainConfig(epochs=3, seed=7), tmp_path / "a", progress=False)

    model_b, _ = tiny_training()
    train(model_b, batches, TrainConfig(epochs=1, seed=7), tmp_path / "b", progress=False)
    # a fresh process after the interruption: new model object, RNG elsewhere
    model_c, _ = tiny_training()
    torch.manual_seed(999)
    res_c = train(model_c, batches, TrainConfig(epochs=3, seed=7), tmp_path / "b", progress=False)
    assert res_c.epoch_losses == res_a.epoch_losses
    sa, sc = model_a.state_dict(), model_c.state_dict()
    assert sa.keys() == sc.keys()
    for n in sa:
        assert torch.equal(sa[n], sc[n]), n
    assert int(sc["node_models.PEDESTRIAN.annealer_step"]) == 6 and int(sc["node_models.VEHICLE.annealer_step"]) == 3


def test_checkpoint_layout_and_config(tmp_path):
    model, batches = tiny_training()
    tcfg = TrainConfig(epochs=2, seed=0)
    res = train(model, lambda epoch: batches[::-1] if epoch % 2 else batches, tcfg, tmp_path, progress=False)
    assert [p.name for p in sorted((tmp_path / "checkpoints").glob("*.pt"))] == ["epoch_0001.pt", "epoch_0002.pt"]
    assert res.last_checkpoint == latest_checkpoint(tmp_path)
    state = load_checkpoint(res.last_checkpoint)
    assert set(state) == {"epoch", "model", "optimizers", "schedulers", "rng", "history", "config", "segments"}
    assert state["segments"] == res.segments and len(res.segments) == 1
    assert {k: v for k, v in res.segments[0].items() if k != "train_seconds"} == {"first_epoch": 1, "last_epoch": 2}
    assert res.segments[0]["train_seconds"] > 0
    assert set(state["optimizers"]) == {"PEDESTRIAN", "VEHICLE"}
    assert set(state["rng"]) == {"python", "numpy", "torch", "cuda"}
    conf = json.loads((tmp_path / "config.json").read_text())
    assert ModelConfig.from_dict(conf["model"]) == model.cfg and conf["train"]["epochs"] == 2
    # lr decayed once per batch of the type (2 PED batches per epoch)
    lr = state["schedulers"]["PEDESTRIAN"]["_last_lr"][0]
    assert abs(lr - 0.003 * 0.9999**4) < 1e-12
    # the VEHICLE optimizer's map encoder group runs at its own rate
    groups = state["optimizers"]["VEHICLE"]["param_groups"]
    assert abs(groups[1]["lr"] - 0.0008 * 0.9999**2) < 1e-12
    log = json.loads((tmp_path / "train_log.json").read_text())
    assert log["segments"] == res.segments
    assert len(log["epoch_losses"]) == 2 and set(log["epoch_losses"][0]) == {"PEDESTRIAN", "VEHICLE"}
    # a different config in the same folder is refused
    with pytest.raises(ValueError, match=r"\n  train\.learning_rate: 0\.003 -> 0\.01\npass --fresh"):
        train(model, batches, TrainConfig(epochs=3, seed=0, learning_rate=0.01), tmp_path, progress=False)


def test_missing_checkpoint_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="checkpoint not found"):
        load_checkpoint(tmp_path / "nope.pt")


def test_segments_say_which_invocation_trained_which_epochs(tmp_path):
    model, batches = tiny_training()
    train(model, batches, TrainConfig(epochs=2, seed=0), tmp_path, progress=False, provenance={"commit": "a"})
    model, _ = tiny_training()
    res = train(model, batches, TrainConfig(epochs=4, seed=0), tmp_path, progress=False, provenance={"commit": "b"})
    expected = [{"first_epoch": 1, "last_epoch": 2, "commit": "a"}, {"first_epoch": 3, "last_epoch": 4, "commit": "b"}]

    def untimed(segments):
        assert all(s["train_seconds"] > 0 for s in segments)
        return [{k: v for k, v in s.items() if k != "train_seconds"} for s in segments]

    assert untimed(res.segments) == expected
    assert load_checkpoint(checkpoint_path(tmp_path, 4))["segments"] == res.segments
    third = load_checkpoint(checkpoint_path(tmp_path, 3))["segments"]
    assert untimed(third) == [expected[0], {**expected[1], "last_epoch": 3}]
    assert third[1]["train_seconds"] <= res.segments[1]["train_seconds"]  # one epoch of this call's two
    # nothing left to train: the segments are those of the checkpoint, none added
    model, _ = tiny_training()
    assert train(model, batches, TrainConfig(epochs=4, seed=0), tmp_path, progress=False,
                 provenance={"commit": "c"}).segments == res.segments


def test_a_checkpoint_from_before_segments_counts_as_one_unrecorded_segment(tmp_path):
    model, batches = tiny_training()
    train(model, batches, TrainConfig(epochs=2, seed=0), tmp_path, progress=False)
    path = checkpoint_path(tmp_path, 2)
    state = load_checkpoint(path)
    del state["segments"]  # as written before segments were recorded
    torch.save(state, path)
    model, _ = tiny_training()
    res = train(model, batches, TrainConfig(epochs=3, seed=0), tmp_path, progress=False, provenance={"commit": "b"})
    assert res.segments[0] == {"first_epoch": 1, "last_epoch": 2, "recorded": False}
    assert res.segments[1].pop("train_seconds") > 0
    assert res.segments[1] == {"first_epoch": 3, "last_epoch": 3, "commit": "b"}


def test_a_resume_on_other_data_is_refused_and_one_on_the_same_data_continues(tmp_path):
    zara1 = {"dataset": "eth_ucy", "scene": "zara1", "derivative": "central"}
    model, batches = tiny_training()
    train(model, batches, TrainConfig(epochs=1, seed=0), tmp_path, progress=False, data=zara1)
    assert load_checkpoint(checkpoint_path(tmp_path, 1))["data"] == zara1
    model, _ = tiny_training()
    refused = r"epoch_0001\.pt: trained with other settings .*\n  scene: 'zara1' -> 'hotel'\n"
    with pytest.raises(ValueError, match=refused):
        train(model, batches, TrainConfig(epochs=2, seed=0), tmp_path, progress=False,
              data={**zara1, "scene": "hotel"})
    assert latest_checkpoint(tmp_path) == checkpoint_path(tmp_path, 1)  # the refused call trained nothing
    res = train(model, batches, TrainConfig(epochs=2, seed=0), tmp_path, progress=False, data=zara1)
    assert [s["first_epoch"] for s in res.segments] == [1, 2]
    assert load_checkpoint(res.last_checkpoint)["data"] == zara1


def test_a_checkpoint_without_recorded_data_resumes_with_a_warning(tmp_path):
    model, batches = tiny_training()
    train(model, batches, TrainConfig(epochs=1, seed=0), tmp_path, progress=False)  # no data, as older runs
    assert "data" not in load_checkpoint(checkpoint_path(tmp_path, 1))
    model, _ = tiny_training()
    with pytest.warns(UserWarning, match="does not record which data"):
        res = train(model, batches, TrainConfig(epochs=2, seed=0), tmp_path, progress=False,
                    data={"scene": "eth"})
    assert load_checkpoint(res.last_checkpoint)["data"] == {"scene": "eth"}


class Interrupted(Exception):
    """The process ending in the middle of an epoch."""


def _interrupted_after(batches, count):
    """``batches`` as a function ``(epoch, start)`` that ends the run after ``count`` batches in all."""
    done = []

    def epoch_batches(epoch, start=0):
        for batch in batches[start:]:
            if len(done) == count:
                raise Interrupted
            done.append((epoch, start))
            yield batch

    return epoch_batches


@pytest.mark.parametrize("stop_after", [4, 5, 7])
def test_a_resume_within_an_epoch_equals_uninterrupted(tmp_path, stop_after):
    """Three batches an epoch, a partial checkpoint after every one: a run that
    ends after ``stop_after`` batches (within epoch 2 or 3) resumes from the
    batch after its last partial checkpoint, and ends where the uninterrupted run does."""
    model_a, batches = tiny_training()
    res_a = train(model_a, batches, TrainConfig(epochs=3, seed=7), tmp_path / "a", progress=False)

    model_b, _ = tiny_training()
    with pytest.raises(Interrupted):
        train(model_b, _interrupted_after(batches, stop_after), TrainConfig(epochs=3, seed=7), tmp_path / "b",
              progress=False, partial_every=1, provenance={"commit": "x"})
    partial = partial_file(tmp_path / "b" / "checkpoints")
    state = load_checkpoint(partial)
    assert state["epoch"] == (stop_after - 1) // 3 and state["within"]["batches"] == (stop_after - 1) % 3 + 1
    model_c, _ = tiny_training()
    torch.manual_seed(999)
    res_c = train(model_c, _interrupted_after(batches, 100), TrainConfig(epochs=3, seed=7), tmp_path / "b",
                  progress=False, partial_every=1, provenance={"commit": "y"})
    assert res_c.epoch_losses == res_a.epoch_losses
    sa, sc = model_a.state_dict(), model_c.state_dict()
    for n in sa:
        assert torch.equal(sa[n], sc[n]), n
    assert not partial.exists()  # the last epoch's file replaced it
    # the interrupted invocation's segment stops within its epoch, the resuming one starts there
    first, second = res_c.segments
    resumed_in = (stop_after - 1) // 3 + 1
    assert (first["commit"], first["first_epoch"], first["last_epoch"], first["stop_batch"]) == (
        "x", 1, resumed_in, state["within"]["batches"])
    assert (second["commit"], second["first_epoch"], second["start_batch"], second["last_epoch"]) == (
        "y", resumed_in, state["within"]["batches"], 3)
    assert sum(segment_epochs(s) for s in res_c.segments) == 3.0  # no batch counts: whole epochs


def test_a_partial_checkpoint_older_than_the_newest_epoch_is_passed_over(tmp_path, capsys):
    model, batches = tiny_training()
    train(model, batches, TrainConfig(epochs=1, seed=0), tmp_path, progress=False, partial_every=1)
    folder = tmp_path / "checkpoints"
    assert not partial_file(folder).exists()
    stale = load_checkpoint(folder / "epoch_0001.pt")
    stale.update(epoch=0, within={"batches": 2, "loss_sums": {"PEDESTRIAN": 1.0}, "loss_counts": {"PEDESTRIAN": 2}})
    torch.save(stale, partial_file(folder))  # as left by a crash between the epoch file and the removal
    path, state = resume_point(folder, "cpu")
    assert path.name == "epoch_0001.pt" and "within" not in state
    partial_file(folder).write_bytes(b"not a checkpoint")
    assert resume_point(folder, "cpu")[0].name == "epoch_0001.pt"
    assert "partial_epoch.pt: not a readable checkpoint" in capsys.readouterr().err


def test_a_partial_checkpoint_beyond_the_epochs_asked_for_is_passed_over(tmp_path):
    """Stopped within epoch 2, then asked for 1 epoch: the run is its epoch 1."""
    model, batches = tiny_training()
    with pytest.raises(Interrupted):
        train(model, _interrupted_after(batches, 4), TrainConfig(epochs=2, seed=0), tmp_path, progress=False,
              partial_every=1)
    folder = tmp_path / "checkpoints"
    assert load_checkpoint(partial_file(folder))["epoch"] == 1
    assert resume_point(folder, "cpu", epochs=1)[0].name == "epoch_0001.pt"
    assert resume_point(folder, "cpu", epochs=2)[0] == partial_file(folder)
    model, _ = tiny_training()
    res = train(model, batches, TrainConfig(epochs=1, seed=0), tmp_path, progress=False)
    assert len(res.epoch_losses) == 1 and all("stop_batch" not in s for s in res.segments)


def test_partial_every_must_be_a_positive_number_of_batches(tmp_path):
    model, batches = tiny_training()
    with pytest.raises(ValueError, match="partial_every: expected >= 1 batches, got 0"):
        train(model, batches, TrainConfig(epochs=1, seed=0), tmp_path, progress=False, partial_every=0)
    assert not tmp_path.joinpath("checkpoints").exists()
