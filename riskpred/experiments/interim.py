"""How far has a run of ``riskpred train`` got? Its newest epoch file against
constant velocity, before the run is finished.

A run of the study trains for hours, and the first question of its result,
does the model beat constant velocity (``report.constant_velocity``), need not
wait for the last epoch and the 2000-sample evaluation. ``interim_check``
runs an epoch file (the newest, or any the folder keeps: how the model moves
from epoch to epoch) on test batches 0, k, 2k, ... of each node type
(``evaluate``'s ``batch_stride``: the same batches, and so the same most-likely
errors, as the full evaluation's) and pairs its most-likely FDE with constant
velocity's. The evaluation settings are the run's own: ``riskpred interim``
reads them back from the command line recorded in the epoch file's training
segments. Nothing is written: the run folder stays the run's.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from riskpred.experiments.audit import most_likely_only
from riskpred.experiments.config import ExperimentConfig
from riskpred.experiments.data import ExperimentData
from riskpred.experiments.study import evaluate
from riskpred.report.constant_velocity import versus_constant_velocity
from riskpred.risk import load_heatmaps
from riskpred.training.checkpoints import (
    checkpoint_segments,
    epoch_file,
    epoch_files,
    epoch_folder,
    epoch_number,
    load_checkpoint,
    load_model,
)


@dataclass(frozen=True)
class EpochFile:
    """One epoch file of a run and the command line that trained it."""

    path: Path
    epoch: int  # epochs trained
    command: str


def run_epoch(run_dir: str | Path, epoch: int | None = None) -> EpochFile:
    """Epoch file ``epoch`` of a ``riskpred train`` run folder (finished or
    not), or its newest with ``epoch`` None; a FileNotFoundError names the
    epochs the folder keeps when it has no such file."""
    run_dir = Path(run_dir)
    folder = epoch_folder(run_dir / "checkpoints")
    found = epoch_files(folder)
    if not found:
        raise FileNotFoundError(f"{run_dir}: no epoch_*.pt under checkpoints/; expected a riskpred train run "
                                "that has finished an epoch")
    path = found[-1] if epoch is None else epoch_file(folder, epoch)
    if not path.is_file():
        raise FileNotFoundError(f"{run_dir}: no {path.name} under checkpoints/; expected one of the epochs it "
                                f"keeps: {', '.join(str(epoch_number(f)) for f in found)}")
    state = load_checkpoint(path, map_location="cpu")
    command = checkpoint_segments(state)[-1].get("command")
    if not command:
        raise ValueError(f"{path}: records no training command; expected an epoch file of riskpred train")
    return EpochFile(path, int(state["epoch"]), command)


def kept_epochs(run_dir: str | Path) -> list[int]:
    """The epochs whose files a run folder keeps, oldest first (a committed
    study run keeps only its newest; a training folder may keep each)."""
    return [epoch_number(f) for f in epoch_files(epoch_folder(Path(run_dir) / "checkpoints"))]


def interim_check(run_dir: str | Path, epoch: int, cfg: ExperimentConfig, data: ExperimentData,
                  batch_stride: int, horizon_s: float = 3.0, progress: bool = False) -> pd.DataFrame:
    """Epoch ``epoch`` of ``run_dir`` against constant velocity at
    ``horizon_s`` on every ``batch_stride``-th test batch of ``data``:
    ``report.constant_velocity.CV_COLUMNS`` rows, one per node type. ``cfg``
    is the run's experiment configuration (its device may differ)."""
    if batch_stride < 1:
        raise ValueError(f"batch stride (--batch-stride): expected >= 1, got {batch_stride}")
    run_dir = Path(run_dir)
    heatmap_path = run_dir / "heatmaps.npz"
    if not heatmap_path.is_file():
        raise FileNotFoundError(f"{heatmap_path}: missing; expected the folder of a riskpred train run")
    model, _ = load_model(run_dir, epoch=epoch, device=cfg.device)
    cfg = most_likely_only(cfg)
    table = evaluate(model, data.test_scenes, load_heatmaps(heatmap_path), cfg, progress=progress,
                     batch_stride=batch_stride)
    return versus_constant_velocity(table, horizon_s)
