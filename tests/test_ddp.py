"""Data-parallel training (2 gloo processes on CPU) equals single-process
training on the same global batches; only rank 0 writes; resume under 2
processes continues as an uninterrupted 2-process run.

Random draws (dropout masks, the decoder's sampled feedback in training)
come from each rank's own stream and cannot match one process's draws for
the whole batch, so the comparisons across process counts switch them off:
dropout by config, the decoder's noise by feeding it zeros (its means).
They run in float64: the prior's gradient (mutual information, ~1e-5) is
at float32 round-off, which Adam's normalised step would amplify."""
from __future__ import annotations

import dataclasses
import json
import os
import socket
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.multiprocessing as mp
from model_factory import make_batch
from test_data_examples import line, make_scene
from test_train import Interrupted, _interrupted_after

from riskpred.data.config import DataConfig
from riskpred.data.examples import ExampleBuilder, iterate_batches
from riskpred.model import decoder as decoder_module
from riskpred.model.config import ModelConfig
from riskpred.model.trajectron import Trajectron
from riskpred.training import distributed
from riskpred.training.checkpoints import load_checkpoint
from riskpred.training.config import TrainConfig
from riskpred.training.loop import train

pytestmark = pytest.mark.usefixtures("one_thread")
WORLD = 2


def _model_config(kind: str) -> ModelConfig:
    base = ModelConfig.int_ee_me(prediction_horizon=3, maximum_history_length=4)
    if kind == "dropout":
        return base
    # dropout draws differ between one and two processes: off where weights are compared across them
    node_types = tuple(dataclasses.replace(nt, map_encoder=dataclasses.replace(nt.map_encoder, dropout=0.0))
                       if nt.map_encoder is not None else nt for nt in base.node_types)
    no_dropout = dict(node_types=node_types, rnn_dropout_keep_prob=1.0, mlp_dropout_keep_prob=1.0,
                      use_z_logit_clipping=False)
    if kind == "batch":
        return ModelConfig.int_ee_me(prediction_horizon=3, maximum_history_length=4, **no_dropout)
    return ModelConfig.int_ee_me(prediction_horizon=3, maximum_history_length=4, loss_normalisation="weights",
                                 kl_min=0.0, **no_dropout)


def _float64(batch):
    cast = lambda t: t.double() if t.is_floating_point() else t  # noqa: E731
    changed = {}
    for f in dataclasses.fields(batch):
        value = getattr(batch, f.name)
        if isinstance(value, torch.Tensor):
            changed[f.name] = cast(value)
        elif isinstance(value, dict):
            changed[f.name] = {k: cast(v) for k, v in value.items()}
    return dataclasses.replace(batch, **changed)


def _global_batches(cfg: ModelConfig, kind: str):
    """Odd sizes (5 splits 3 + 2), both node types (VEHICLE has the map CNN), uneven weights."""
    g = torch.Generator().manual_seed(5)
    specs = [("PEDESTRIAN", 6, 1), ("PEDESTRIAN", 5, 2), ("VEHICLE", 4, 3)]
    batches = [make_batch(cfg, nt, B=b, seed=s).with_weight(0.5 + 1.5 * torch.rand(b, generator=g))
               for nt, b, s in specs]
    return batches if kind == "dropout" else [_float64(b) for b in batches]


class _TorchWithoutNoise:
    """``torch`` as the decoder module sees it, with ``randn_like`` giving zeros."""

    randn_like = staticmethod(torch.zeros_like)

    def __getattr__(self, name):
        return getattr(torch, name)


def _fresh_model(cfg: ModelConfig, kind: str) -> Trajectron:
    torch.manual_seed(123)
    model = Trajectron(cfg)
    return model if kind == "dropout" else model.double()


def _worker(rank: int, port: int, tmp: str, jobs: list) -> None:
    os.environ.update(RANK=str(rank), WORLD_SIZE=str(WORLD), LOCAL_RANK=str(rank), MASTER_ADDR="127.0.0.1",
                      MASTER_PORT=str(port))
    torch.set_num_threads(1)
    from riskpred.runtime import paths

    written: list[str] = []
    original_write = paths.atomic_write  # every file the training loop writes goes through it

    def recording_write(path, write):
        written.append(str(path))
        original_write(path, write)

    paths.atomic_write = recording_write
    distributed.init_from_env("cpu")
    try:
        for name, kind, epochs, *stop in jobs:  # stop: (steps after which both ranks stop), or (None,)
            cfg = _model_config(kind)
            decoder_module.torch = torch if kind == "dropout" else _TorchWithoutNoise()
            model = _fresh_model(cfg, kind)
            shares = [distributed.shard_batch(b, rank, WORLD) for b in _global_batches(cfg, kind)]
            written.clear()
            options = {"partial_every": 1} if stop else {}
            if stop:
                shares = _interrupted_after(shares, stop[0] if stop[0] is not None else 10**6)
            try:
                result = train(model, shares, TrainConfig(epochs=epochs, seed=7), Path(tmp) / name, progress=False,
                               **options)
            except Interrupted:
                continue
            torch.save({"state": model.state_dict(), "history": result.epoch_losses, "written": list(written),
                        "segments": result.segments},
                       Path(tmp) / f"{name}.rank{rank}.pt")
    finally:
        distributed.shutdown()


def _spawn(tmp: Path, jobs: list) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    mp.spawn(_worker, args=(port, str(tmp), jobs), nprocs=WORLD, join=True)


def _result(tmp: Path, name: str, rank: int) -> dict:
    return torch.load(tmp / f"{name}.rank{rank}.pt", weights_only=False)


def _max_abs_diff(a: dict, b: dict) -> float:
    assert a.keys() == b.keys()
    return max(float((a[k].double() - b[k].double()).abs().max()) for k in a)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """2-process runs: the no-dropout comparisons, a 3-epoch dropout run, and a
    1-epoch run resumed to 3 epochs by a fresh pair of processes."""
    tmp = tmp_path_factory.mktemp("ddp")
    _spawn(tmp, [("batch", "batch", 2), ("weights", "weights", 2), ("full", "dropout", 3), ("resumed", "dropout", 1),
                 ("partial", "dropout", 3, 4)])
    _spawn(tmp, [("resumed", "dropout", 3), ("partial", "dropout", 3, None)])
    return tmp


@pytest.mark.parametrize("kind", ["batch", "weights"])
def test_two_processes_equal_one_on_the_global_batches(runs, tmp_path, monkeypatch, kind):
    monkeypatch.setattr(decoder_module, "torch", _TorchWithoutNoise())
    cfg = _model_config(kind)
    single = _fresh_model(cfg, kind)
    res = train(single, _global_batches(cfg, kind), TrainConfig(epochs=2, seed=7), tmp_path, progress=False)
    ranks = [_result(runs, kind, r) for r in range(WORLD)]
    for r in ranks:
        assert _max_abs_diff(r["state"], single.state_dict()) < 1e-5
        for got, want in zip(r["history"], res.epoch_losses):  # logged losses are the global batch's
            assert got.keys() == want.keys()
            assert all(abs(got[k] - want[k]) < 1e-4 * max(1.0, abs(want[k])) for k in want)
    assert int(ranks[1]["state"]["node_models.PEDESTRIAN.annealer_step"]) == 4
    assert int(ranks[1]["state"]["node_models.VEHICLE.annealer_step"]) == 2
    # the steps moved the weights well beyond the tolerance
    weights = lambda m: {k: v for k, v in m.state_dict().items() if v.is_floating_point()}  # noqa: E731
    assert _max_abs_diff(weights(single), weights(_fresh_model(cfg, kind))) > 1e-3


def test_only_rank_zero_writes_and_checkpoint_has_every_rank_rng(runs):
    assert _result(runs, "full", 1)["written"] == []
    names = sorted(Path(p).relative_to(runs / "full").as_posix() for p in _result(runs, "full", 0)["written"])
    assert names == sorted(["config.json"] + [f"checkpoints/epoch_000{e}.pt" for e in (1, 2, 3)]
                           + ["train_log.json"] * 3)
    state = load_checkpoint(runs / "full" / "checkpoints" / "epoch_0003.pt")
    assert len(state["rng_by_rank"]) == WORLD
    assert not torch.equal(state["rng_by_rank"][0]["torch"], state["rng_by_rank"][1]["torch"])  # own dropout
    log = json.loads((runs / "full" / "train_log.json").read_text())
    assert log["epoch_losses"] == _result(runs, "full", 0)["history"]


@pytest.mark.parametrize("name", ["resumed", "partial"])
def test_resume_under_two_processes_continues_identically(runs, name):
    """From the epoch file of epoch 1, and from the partial checkpoint after
    the first batch of epoch 2 (every rank's random state restored)."""
    for rank in range(WORLD):
        full, resumed = _result(runs, "full", rank), _result(runs, name, rank)
        assert resumed["history"] == full["history"]
        for k, v in full["state"].items():
            assert torch.equal(v, resumed["state"][k]), k
        # where the resuming pair began: after epoch 1, or after the 4th batch (the 1st of epoch 2)
        assert resumed["segments"][-1].get("start_batch") == (1 if name == "partial" else None)
    assert torch.equal(_result(runs, "full", 0)["state"]["node_models.VEHICLE.annealer_step"],
                       torch.tensor(3))


def test_shards_partition_the_single_process_batches():
    scene = make_scene([(0, line(0, 0, 1, 0)), (0, line(0, 3, 1, 0)), (2, line(3, 0, 0, 1, 10)),
                        (1, line(5, 5, -1, 0, 11))], ["PEDESTRIAN"] * 4)
    cfg = DataConfig(node_types=("PEDESTRIAN",), map_node_types=())
    builder = ExampleBuilder([scene], "PEDESTRIAN", cfg)
    kwargs = dict(batch_size=5, shuffle=True, seed=11, augment=True)
    whole = list(iterate_batches([scene], "PEDESTRIAN", cfg, builder=builder, **kwargs))
    assert [b.size for b in whole] == [5, 5, 5, 2]
    one = list(distributed.iterate_shard(builder, 0, 1, **kwargs))
    parts = [list(distributed.iterate_shard(builder, r, WORLD, **kwargs)) for r in range(WORLD)]
    assert len(one) == len(whole) and all(len(p) == len(whole) for p in parts)
    for b, a, (s0, s1) in zip(whole, one, zip(*parts)):
        torch.testing.assert_close(a.hist_st, b.hist_st)
        assert (s0.size, s1.size) == ((b.size + 1) // 2, b.size // 2)
        for field in ("agent_index", "timestep", "rotation_deg"):
            torch.testing.assert_close(torch.cat([getattr(s0, field), getattr(s1, field)]), getattr(b, field))
        torch.testing.assert_close(torch.cat([s0.hist_st, s1.hist_st]), b.hist_st)
    # a global batch smaller than the world is skipped on every rank
    small = [list(distributed.iterate_shard(builder, r, 4, **kwargs)) for r in range(4)]
    assert all(len(p) == len(whole) - 1 for p in small)


def test_shard_rows_and_torchrun_variables(monkeypatch):
    assert [distributed.shard_rows(np.arange(5), r, 2).tolist() for r in range(2)] == [[0, 1, 2], [3, 4]]
    with pytest.raises(ValueError, match="rank 2"):
        distributed.shard_rows(np.arange(5), 2, 2)
    for name in distributed.TORCHRUN_VARIABLES:
        monkeypatch.delenv(name, raising=False)
    assert not distributed.launched_by_torchrun() and distributed.current() is None
    with pytest.raises(ValueError, match="torchrun"):
        distributed.init_from_env("cpu")


def test_riskpred_train_under_torchrun(tmp_path):
    """``torchrun --nproc_per_node=2 -m riskpred train``: trains on both ranks,
    rank 0 alone evaluates, reports and writes the result files."""
    import subprocess
    import sys

    from nuscenes_fixture import write_nuscenes_fixture
    from test_train_command import VERSION, _scene

    root = write_nuscenes_fixture(tmp_path / "root", [_scene("scene-9101", 200), _scene("scene-9102", 260)],
                                  VERSION, splits={"train": ["scene-9101"], "test": ["scene-9102"]})
    out = tmp_path / "run"
    env = {**os.environ, "RISKPRED_CACHE": str(tmp_path / "cache"), "OMP_NUM_THREADS": "1"}
    for name in distributed.TORCHRUN_VARIABLES:
        env.pop(name, None)
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={WORLD}",
               "-m", "riskpred", "train", "--dataroot", str(root), "--version", VERSION, "--epochs", "1",
               "--batch-size", "8", "--kde-samples", "10", "--out", str(out), "--tensorboard", str(tmp_path / "tb")]
    run = subprocess.run(command, env=env, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    reports = [line for line in run.stdout.splitlines() if line.startswith("{")]
    assert len(reports) == 1 and json.loads(reports[0])["out"] == str(out)
    metrics = json.loads((out / "metrics.json").read_text())
    assert len(metrics["epoch_losses"]) == 1 and set(metrics["by_node_type"]) == {"VEHICLE", "PEDESTRIAN"}
    state = load_checkpoint(out / "checkpoints" / "epoch_0001.pt")
    assert len(state["rng_by_rank"]) == WORLD
    # the epoch is recorded as trained by one invocation of two processes
    assert [(seg["first_epoch"], seg["last_epoch"], seg["world_size"]) for seg in state["segments"]] == [(1, 1, 2)]
    assert sorted(p.name for p in (out / "checkpoints").glob("epoch_*.pt")) == ["epoch_0001.pt"]
    # rank 0 alone logs to TensorBoard: one event file, the global batches' losses
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    assert len(list((tmp_path / "tb").glob("events.out.tfevents.*"))) == 1
    events = EventAccumulator(str(tmp_path / "tb"), size_guidance={"scalars": 0})
    events.Reload()
    for node_type, mean in metrics["epoch_losses"][0].items():
        losses = [e.value for e in events.Scalars(f"{node_type}/loss")]
        assert sum(losses) / len(losses) == pytest.approx(mean, rel=1e-6)
