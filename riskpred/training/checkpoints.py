"""Checkpoints of the training loop: where they lie, what they hold, how a
run resumes from them, and how a model is loaded back.

Layout of a training folder ``out_dir``::

    config.json                     {"model": ModelConfig, "train": TrainConfig}
    train_log.json                  mean loss per epoch and node type; the training segments
    checkpoints/epoch_0001.pt ...   one per epoch (``save_checkpoint``); ``riskpred train``
                                    keeps them beside config.json instead (``epoch_folder``)
    checkpoints/partial_epoch.pt    the epoch in progress, where the loop saves it within
                                    epochs (``partial_file``); removed when the epoch's file is written

A checkpoint holds ``epoch``, ``model`` (state dict, with the per-type
annealer step counters), ``optimizers`` / ``schedulers`` (per node type),
``rng`` (python, numpy, torch CPU and CUDA states; ``rng_by_rank`` under
torchrun), ``history``, the config and ``segments``: which invocation trained
which epochs (first and last epoch, the wall-clock seconds its epochs took,
``train_seconds``, plus the caller's provenance, e.g. the commit and command),
so a run resumed across invocations says what ran where; imported weights,
and a checkpoint without segments, count their epochs as one segment with
``recorded: False``. When the caller
says what the batches are drawn from (``data``, e.g. the ETH/UCY split and
derivative), the checkpoint holds that too, and a resume on other data is
refused (``check_resumable``).

A partial checkpoint holds the same, taken after some batches of the next
epoch: ``epoch`` is the last finished one, and ``within`` says how far the
next has come (``loop.EpochProgress``: batches, loss sums and counts). Its
last segment is the interrupted invocation's, ending within that epoch
(``stop_batch``: after how many of its batches); the invocation that resumes
it begins there (``start_batch``). ``schema.runs.segment_epochs`` counts a segment's
epochs with those fractions.
"""
from __future__ import annotations

import json
import random
import warnings
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from riskpred.model.config import ModelConfig
from riskpred.model.trajectron import Trajectron
from riskpred.runtime import paths
from riskpred.runtime.notices import describe, warn
from riskpred.schema.runs import config_differences
from riskpred.training.config import TrainConfig


def resolved_config(model_cfg: ModelConfig, train_cfg: TrainConfig) -> dict:
    return {"model": json.loads(model_cfg.to_json()), "train": asdict(train_cfg)}


# TrainConfig fields a resume may change: how many epochs to train to, and whether
# the run logs to TensorBoard (logging is no part of what is computed)
NOT_COMPARED_ON_RESUME = ("epochs", "tensorboard")


def _compared(config: dict) -> dict:
    """``config`` without the fields of ``NOT_COMPARED_ON_RESUME``."""
    return {**config, "train": {k: v for k, v in config["train"].items() if k not in NOT_COMPARED_ON_RESUME}}


def epoch_file(folder: Path | str, epoch: int) -> Path:
    """The checkpoint of ``epoch`` in the folder of epoch files ``folder``."""
    return Path(folder) / f"epoch_{epoch:04d}.pt"


def epoch_number(path: Path | str) -> int:
    """The epoch of an epoch file, from its name (``epoch_file``'s)."""
    return int(Path(path).stem.split("_")[1])


def partial_file(folder: Path | str) -> Path:
    """The partial checkpoint (the epoch in progress) in the folder of epoch files ``folder``."""
    return Path(folder) / "partial_epoch.pt"


def checkpoint_path(out_dir: Path | str, epoch: int) -> Path:
    return epoch_file(Path(out_dir) / "checkpoints", epoch)


def epoch_files(folder: Path | str) -> list[Path]:
    """The ``epoch_*.pt`` files directly in ``folder``, oldest first."""
    folder = Path(folder)
    return sorted(folder.glob("epoch_*.pt")) if folder.is_dir() else []


def latest_checkpoint(out_dir: Path | str) -> Path | None:
    found = epoch_files(Path(out_dir) / "checkpoints")
    return found[-1] if found else None


def epoch_folder(directory: Path | str) -> Path:
    """Where the epoch files of a training folder are: its ``checkpoints/``
    when that holds any (``train``'s default layout: import-weights, eth-ucy,
    and riskpred train runs begun with it), else the folder itself (riskpred
    train keeps them beside its config.json). A run continues in its layout."""
    directory = Path(directory)
    return directory / "checkpoints" if epoch_files(directory / "checkpoints") else directory


def rng_state() -> dict:
    """Every random generator the training loop draws from (python, numpy, torch CPU and CUDA)."""
    return {
        "python": random.getstate(),
        "numpy": np.random.get_state(),
        "torch": torch.get_rng_state(),
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
    }


def set_rng_state(state: dict) -> None:
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])
    if state.get("cuda") and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def save_checkpoint(path: Path, epoch: int, model: Trajectron, opts, scheds, history, config: dict,
                    rng_by_rank: list | None = None, segments: list[dict] | None = None,
                    data: dict | None = None, within: dict | None = None) -> None:
    """Write the checkpoint of ``epoch`` finished epochs to ``path`` (atomically);
    ``within``: a partial checkpoint, that far into the next epoch."""
    state = {
        "epoch": epoch,
        "model": model.state_dict(),
        "optimizers": {k: o.state_dict() for k, o in opts.items()},
        "schedulers": {k: s.state_dict() for k, s in scheds.items()},
        "rng": rng_state(),
        "history": history,
        "config": config,
        "segments": segments if segments is not None else _unrecorded(epoch),
    }
    if rng_by_rank is not None:
        state["rng_by_rank"] = rng_by_rank
    if data is not None:
        state["data"] = data
    if within is not None:
        state["within"] = within
    paths.atomic_write(path, lambda f: torch.save(state, f))


def _unrecorded(epoch: int) -> list[dict]:
    """Epochs 1..``epoch`` as one segment whose invocation is unknown (imported
    weights, a checkpoint without segments)."""
    return [{"first_epoch": 1, "last_epoch": int(epoch), "recorded": False}]


def checkpoint_segments(state: dict) -> list[dict]:
    """The training segments of a loaded checkpoint (see the module docstring)."""
    return [dict(seg) for seg in state["segments"]] if "segments" in state else _unrecorded(state["epoch"])


def check_resumable(path: Path, state: dict, config: dict, data: dict | None) -> None:
    """Refuse to resume a run under other settings (configs other than the
    epochs and the TensorBoard switch, or other data) than its checkpoint was
    trained with: one line per differing field, then how to start over instead."""
    saved = state.get("data")
    differing = config_differences(_compared(state["config"]), _compared(config))
    if data is not None and saved is None:
        warnings.warn(f"{path}: the checkpoint does not record which data it was trained on (written before "
                      f"'data' was recorded); resuming it on {data}")
    elif data is not None:
        differing += config_differences(saved, data)
    if differing:
        raise ValueError("\n".join([f"{path}: trained with other settings than this run asks for "
                                     "(field: saved -> requested):", *(f"  {line}" for line in differing),
                                     "pass --fresh to discard the folder's run and start over, "
                                     "or write to another output folder"]))


class UnreadableCheckpoint(ValueError):
    """A checkpoint file that ``torch.load`` cannot read (truncated, bit-flipped, not a checkpoint)."""

    def __init__(self, path: Path, reason: str):
        super().__init__(f"{path}: not a readable checkpoint ({reason}); restore it from a copy, or delete it "
                         "(a resumed run then continues from the epoch before)")
        self.path, self.reason = path, reason


def load_checkpoint(path: Path | str, map_location="cpu") -> dict:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    try:
        return torch.load(path, map_location=map_location, weights_only=False)
    except Exception as error:
        raise UnreadableCheckpoint(path, describe(error)) from None


def resume_point(folder: Path, device, epochs: int | None = None) -> tuple[Path, dict] | None:
    """The newest readable checkpoint in ``folder`` and its state (None when it
    holds none): the partial checkpoint where it continues the newest epoch
    file (a stale one, from before that epoch was finished, is passed over, and
    so is one within an epoch beyond ``epochs``, the last a run trains); an
    unreadable newer one is passed over with a one-line warning."""
    found = epoch_files(folder)
    partial = partial_file(folder)
    if partial.is_file():
        try:
            state = load_checkpoint(partial, map_location=device)
        except UnreadableCheckpoint as error:
            warn(f"{partial}: not a readable checkpoint ({error.reason}); resuming from the newest epoch file")
        else:
            newest = epoch_number(found[-1]) if found else 0
            if state["epoch"] >= newest and (epochs is None or state["epoch"] < epochs):
                return partial, state
    for path in reversed(found):
        try:
            return path, load_checkpoint(path, map_location=device)
        except UnreadableCheckpoint as error:
            warn(f"{path}: not a readable checkpoint ({error.reason}); resuming from the one before it")
    if found:
        raise ValueError(f"{folder}: none of its {len(found)} checkpoints is readable; pass --fresh to start over")
    return None


def load_model(directory: Path | str, epoch: int = 0, device: str = "cpu") -> tuple[Trajectron, Path]:
    """The model of a training folder and its checkpoint file: ``directory`` may
    be the folder of epoch files itself (``riskpred import-weights``) or the run
    folder above it (``riskpred train`` / ``eth-ucy``), in either layout of
    ``epoch_folder``; ``epoch`` 0 = the newest."""
    directory = Path(directory)
    for folder in (epoch_folder(directory), epoch_folder(directory / "checkpoints")):
        found = epoch_files(folder)
        path = epoch_file(folder, epoch) if epoch else (found[-1] if found else None)
        if path is not None and path.is_file():
            state = load_checkpoint(path, map_location=device)
            model = Trajectron(ModelConfig.from_dict(state["config"]["model"]))
            model.load_state_dict(state["model"])
            return model.to(device), path
    which = f"epoch_{epoch:04d}.pt" if epoch else "epoch_*.pt"
    raise FileNotFoundError(f"{directory}: no checkpoint {which} in it or in its checkpoints/ folder "
                            "(expected the epoch files of riskpred train, eth-ucy or import-weights)")
