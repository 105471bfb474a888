"""Training loop for :class:`~riskpred.model.trajectron.Trajectron` (eccv2020 recipe).

Per node type, as the original: an Adam optimizer (the map encoder at its own
learning rate 0.0008), an exponential learning-rate decay stepped every
batch of that type, and annealers stepped *before* every batch of that type.
Gradients are clipped by value (``clip_grad_value_``, 1.0).

Every epoch ends with a checkpoint (``riskpred.training.checkpoints`` says
what it holds and where it lies). ``train(..., resume=True)`` continues from
the newest checkpoint that reads back (a truncated newer one is passed over
with a one-line warning, and its epoch trained again); on CPU the result
equals an uninterrupted run when ``batches(epoch)`` yields the same batches
(or draws its shuffling from the restored RNGs).

A long epoch can be saved within, too: with ``partial_every=K``, after every
K batches the epoch so far goes to the partial checkpoint
(``checkpoints.partial_file``: the state after those batches, their loss
sums, how many there were), which the epoch's own file replaces. A resume
from it continues with the epoch's next batch, ``batches(epoch, start)``
giving the epoch's batches from its ``start``-th on (a collection is sliced),
and ends with what the uninterrupted run gives, under the same condition.

Under ``torchrun`` (a process group of more than one rank is initialised),
``batches`` yields this rank's share of every global batch
(``riskpred.training.distributed``) and the steps equal single-process steps
on the global batches; only rank 0 writes files, the checkpoint adds every
rank's RNG state (``rng_by_rank``) and every rank resumes from the same
checkpoint.

``train(..., tensorboard_dir=DIR)`` (or ``TrainConfig.tensorboard``: DIR =
``out_dir/tensorboard``) writes TensorBoard scalars of every optimisation step
(``ScalarLog``); logging is not part of what a run computes, so a resume may
turn it on or off or change DIR (``check_resumable`` leaves it out).
"""
from __future__ import annotations

import itertools
import random
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Sequence, Union

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from riskpred.data.batch import Batch
from riskpred.model.trajectron import Trajectron
from riskpred.runtime.paths import atomic_write_json
from riskpred.training import distributed
from riskpred.training.checkpoints import (
    check_resumable,
    checkpoint_segments,
    epoch_file,
    partial_file,
    resolved_config,
    resume_point,
    rng_state,
    save_checkpoint,
    set_rng_state,
)
from riskpred.training.config import TrainConfig

Batches = Union[Callable[[int], Iterable[Batch]], Iterable[Batch]]


@dataclass
class TrainResult:
    epoch_losses: list[dict[str, float]] = field(default_factory=list)  # per epoch: node type -> mean loss
    last_checkpoint: Path | None = None
    segments: list[dict] = field(default_factory=list)  # per invocation: first_epoch, last_epoch, provenance


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)  # seeds CUDA too


def make_optimizers(model: Trajectron, cfg: TrainConfig):
    """Per node type: Adam (map encoder in its own group) and ExponentialLR."""
    opts, scheds = {}, {}
    for nt, sub in model.node_models.items():
        rest = [p for n, p in sub.named_parameters() if not n.startswith("map_encoder.")]
        groups = [{"params": rest}]
        if sub.map_encoder is not None:
            groups.append({"params": list(sub.map_encoder.parameters()), "lr": cfg.map_encoder_learning_rate})
        opts[nt] = torch.optim.Adam(groups, lr=cfg.learning_rate)
        scheds[nt] = torch.optim.lr_scheduler.ExponentialLR(opts[nt], gamma=cfg.learning_decay_rate)
    return opts, scheds




def train_step(model: Trajectron, batch: Batch, opts, scheds, grad_clip: float | None,
               replicas: dict[str, nn.Module] | None = None) -> dict[str, torch.Tensor]:
    """One optimisation step on one batch (of one node type); with DDP
    ``replicas`` (``distributed.wrap_node_models``) ``batch`` is this rank's
    share of a global batch and the parts are the global batch's."""
    nt = batch.node_type
    model.step_annealers(nt)
    opts[nt].zero_grad(set_to_none=True)
    if replicas is None:
        loss, parts = model.loss(batch)
    else:
        loss, parts = distributed.replica_loss(replicas, model, batch)
    loss.backward()
    if grad_clip is not None:
        nn.utils.clip_grad_value_(model.node_model(nt).parameters(), grad_clip)
    opts[nt].step()
    scheds[nt].step()
    return parts


def train(
    model: Trajectron,
    batches: Batches,
    cfg: TrainConfig,
    out_dir: Path | str,
    device: str | torch.device = "cpu",
    resume: bool = True,
    progress: bool = True,
    provenance: dict | None = None,
    data: dict | None = None,
    checkpoint_dir: Path | str | None = None,
    tensorboard_dir: Path | str | None = None,
    partial_every: int | None = None,
) -> TrainResult:
    """Train ``model`` for ``cfg.epochs`` epochs, checkpointing every epoch.

    ``batches`` is either a function ``epoch (1-based) -> iterable of Batch``
    or a re-iterable collection of batches (the same every epoch). Batches may
    mix node types; each uses its node type's optimizer and annealers.
    Under torchrun each rank passes its shares of the global batches (see
    the module docstring). ``provenance`` (JSON values) is stored with the
    epochs this call trains, in every checkpoint's ``segments``. ``data``
    (plain picklable values, compared with ``==``) names what the batches
    are drawn from (e.g. the ETH/UCY split), which the configs do not: it is
    stored in every checkpoint, and resuming from a checkpoint that recorded
    other ``data`` is an error. The epoch files go to ``checkpoint_dir``
    (default ``out_dir/checkpoints``), and a resume reads them there.
    ``tensorboard_dir`` (default ``out_dir/tensorboard`` when
    ``cfg.tensorboard``, else no logging) receives the TensorBoard scalars of
    the steps this call trains (``ScalarLog``), from rank 0 only.
    ``partial_every`` K saves the epoch in progress after every K of its
    batches (see the module docstring); a resume continues from such a
    checkpoint whether or not this call writes them."""
    if partial_every is not None and partial_every < 1:
        raise ValueError(f"partial_every: expected >= 1 batches, got {partial_every}")
    out_dir = Path(out_dir)
    checkpoint_dir = Path(checkpoint_dir) if checkpoint_dir is not None else out_dir / "checkpoints"
    device = torch.device(device)
    dist_info = distributed.current()
    config = resolved_config(model.cfg, cfg)
    model.to(device)
    opts, scheds = make_optimizers(model, cfg)
    found = resume_point(checkpoint_dir, device, cfg.epochs) if resume else None
    history, segments, start_epoch, within = _restore(found, model, opts, scheds, cfg, config, data, dist_info)
    replicas = distributed.wrap_node_models(model, device) if dist_info else None
    writer_rank = dist_info is None or dist_info.rank == 0
    if writer_rank:
        atomic_write_json(out_dir / "config.json", config)
    if tensorboard_dir is None and cfg.tensorboard:
        tensorboard_dir = out_dir / "tensorboard"
    log = None  # opened only where there are steps to log: a finished run resumed adds no event file
    if tensorboard_dir is not None and writer_rank and start_epoch <= cfg.epochs:
        log = ScalarLog.open(tensorboard_dir, model)
    last = found[0] if found else None
    model.train()
    # where this call starts (within its first epoch when it resumes a partial checkpoint), from now
    first = {"first_epoch": start_epoch, **(within.segment_end("start_batch") if within else {})}
    session = _Session(model, opts, scheds, history, segments, config, data, out_dir, checkpoint_dir, dist_info,
                       writer_rank, provenance, first, started=time.perf_counter())
    try:
        for epoch in range(start_epoch, cfg.epochs + 1):
            resumed = within if epoch == start_epoch else None
            epoch_batches = _epoch_batches(batches, epoch, resumed.batches if resumed else 0)
            history.append(_train_epoch(model, epoch_batches, opts, scheds, cfg, device, replicas, log,
                                        progress and writer_rank, f"epoch {epoch}",
                                        resumed or EpochProgress(), partial_every,
                                        lambda so_far, epoch=epoch: session.save_partial(epoch, so_far)))
            last, segment = epoch_file(checkpoint_dir, epoch), session.segment(epoch)
            session.save(last, epoch, segment)
    finally:  # the steps logged so far reach the event file, also when training fails
        if log is not None:
            log.close()
    if start_epoch <= cfg.epochs:
        segments.append(segment)
    return TrainResult(epoch_losses=history, last_checkpoint=last, segments=segments)


@dataclass
class _Session:
    """What one call of ``train`` writes as it goes: its training segment (from
    ``first`` on, with the wall-clock seconds and ``provenance``) and the
    checkpoints and training log, on rank 0."""

    model: Trajectron
    opts: dict
    scheds: dict
    history: list[dict[str, float]]  # the epoch losses so far (appended to by the loop)
    segments: list[dict]  # the earlier calls' segments
    config: dict
    data: dict | None
    out_dir: Path
    checkpoint_dir: Path
    dist_info: object  # distributed.current(): None outside torchrun
    writer_rank: bool  # this process writes the files (rank 0, or no torchrun)
    provenance: dict | None
    first: dict  # where this call starts: within its first epoch when it resumes a partial checkpoint
    started: float  # time.perf_counter() when its steps began: the segment's seconds count from here

    def segment(self, epoch: int, stopped: dict | None = None) -> dict:
        """This call's segment up to now, with its wall-clock seconds (batches built, steps taken, partial
        checkpoints saved); ``stopped``: it is within ``epoch``, after that many of its batches."""
        return {**self.first, "last_epoch": epoch, **(stopped or {}),
                "train_seconds": round(time.perf_counter() - self.started, 3), **(self.provenance or {})}

    def save(self, path: Path, finished: int, segment: dict, within_next: "EpochProgress | None" = None) -> None:
        """The checkpoint of ``finished`` epochs (with ``within_next``: the
        partial one, that far into the next) and the training log, on rank 0;
        an epoch's file replaces the partial checkpoint. Every rank waits for it."""
        rng_by_rank = distributed.gather_objects(rng_state()) if self.dist_info else None
        if self.writer_rank:
            save_checkpoint(path, finished, self.model, self.opts, self.scheds, self.history, self.config,
                            rng_by_rank, self.segments + [segment], self.data,
                            within=within_next.state() if within_next else None)
            if within_next is None:
                partial_file(self.checkpoint_dir).unlink(missing_ok=True)
            atomic_write_json(self.out_dir / "train_log.json",
                              {"epoch_losses": self.history, "segments": self.segments + [segment]})
        distributed.barrier()  # the checkpoint exists for every rank before the next epoch or a resume

    def save_partial(self, epoch: int, so_far: "EpochProgress") -> None:
        self.save(partial_file(self.checkpoint_dir), epoch - 1,
                  self.segment(epoch, so_far.segment_end("stop_batch")), so_far)


@dataclass
class EpochProgress:
    """How far an epoch has come: ``batches`` of its ``epoch_batches`` (None:
    not known) trained, and the sums and counts of their losses per node type
    (so that a resumed epoch's mean is the uninterrupted one's, summed in the
    same order)."""
    batches: int = 0
    loss_sums: dict[str, float] = field(default_factory=dict)
    loss_counts: dict[str, int] = field(default_factory=dict)
    epoch_batches: int | None = None

    def add(self, node_type: str, loss: float) -> None:
        self.batches += 1
        self.loss_sums[node_type] = self.loss_sums.get(node_type, 0.0) + loss
        self.loss_counts[node_type] = self.loss_counts.get(node_type, 0) + 1

    def means(self) -> dict[str, float]:
        return {nt: self.loss_sums[nt] / self.loss_counts[nt] for nt in self.loss_sums}

    def state(self) -> dict:
        return {"batches": self.batches, "loss_sums": dict(self.loss_sums), "loss_counts": dict(self.loss_counts),
                "epoch_batches": self.epoch_batches}

    @classmethod
    def from_state(cls, state: dict) -> "EpochProgress":
        return cls(int(state["batches"]), dict(state["loss_sums"]), dict(state["loss_counts"]),
                   state.get("epoch_batches"))

    def segment_end(self, key: str) -> dict:
        """A segment's record that it starts (``start_batch``) or stops (``stop_batch``) here."""
        known = {} if self.epoch_batches is None else {"epoch_batches": self.epoch_batches}
        return {key: self.batches, **known}


def _epoch_batches(batches: Batches, epoch: int, start: int) -> Iterable[Batch]:
    """``epoch``'s batches from its ``start``-th on (see ``train``)."""
    if callable(batches):
        return batches(epoch, start) if start else batches(epoch)
    if not start:
        return batches
    return batches[start:] if isinstance(batches, Sequence) else itertools.islice(batches, start, None)


def _restore(found: tuple[Path, dict] | None, model: Trajectron, opts, scheds, cfg: TrainConfig, config: dict,
             data: dict | None, dist_info) -> tuple[list[dict], list[dict], int, EpochProgress | None]:
    """Load a resume point into the model, optimizers, schedulers and RNGs (or
    seed them for a fresh run); returns the loss history, the segments so far,
    the first epoch to train and, for a partial checkpoint, how far that epoch
    had come."""
    if found is None:
        seed_everything(cfg.seed + (dist_info.rank if dist_info else 0))  # dropout differs per rank
        return [], [], 1, None
    path, state = found
    check_resumable(path, state, config, data)
    model.load_state_dict(state["model"])
    for k, o in opts.items():
        o.load_state_dict(state["optimizers"][k])
        scheds[k].load_state_dict(state["schedulers"][k])
    start_epoch = state["epoch"] + 1
    if dist_info is None:
        set_rng_state(state["rng"])
    elif len(state.get("rng_by_rank", ())) == dist_info.world_size:
        set_rng_state(state["rng_by_rank"][dist_info.rank])
    else:
        warnings.warn(f"{path}: saved without RNG states for {dist_info.world_size} ranks; "
                      f"each rank reseeds from (seed, epoch, rank)")
        seed_everything(cfg.seed + 1000 * start_epoch + dist_info.rank)
    within = EpochProgress.from_state(state["within"]) if "within" in state else None
    return list(state["history"]), checkpoint_segments(state), start_epoch, within


def _train_epoch(model: Trajectron, batches: Iterable[Batch], opts, scheds, cfg: TrainConfig, device,
                 replicas, log: "ScalarLog | None", progress: bool, label: str, so_far: EpochProgress,
                 partial_every: int | None, save_partial: Callable[[EpochProgress], None]) -> dict[str, float]:
    """The rest of an epoch: ``batches`` after the ``so_far.batches`` already
    trained; ``save_partial(so_far)`` after every ``partial_every``-th batch
    of the epoch. Returns the epoch's mean loss per node type."""
    total = so_far.batches + len(batches) if hasattr(batches, "__len__") else None
    so_far.epoch_batches = total
    bar = tqdm(batches, desc=label, disable=not progress, leave=False, initial=so_far.batches, total=total)
    for batch in bar:
        nt = batch.node_type
        lrs = [group["lr"] for group in opts[nt].param_groups] if log is not None else []  # this step's rates
        parts = train_step(model, batch.to(device), opts, scheds, cfg.grad_clip, replicas)
        loss = float(parts["loss"])
        so_far.add(nt, loss)
        bar.set_postfix_str(f"{nt} L={loss:.2f}")
        if log is not None:
            log.step_done(model, nt, parts, lrs)
        if partial_every and so_far.batches % partial_every == 0 and so_far.batches != total:
            save_partial(so_far)
    return so_far.means()


def optimisation_steps(model: Trajectron) -> int:
    """The optimisation steps ``model`` has been trained for, all node types
    together: its annealer counters (one step each per batch of their type,
    saved in every checkpoint), so a resumed run continues the count."""
    return sum(int(sub.annealer_step) for sub in model.node_models.values())


class ScalarLog:
    """TensorBoard scalars of every optimisation step, tagged
    ``<node type>/<name>``: ``loss`` and the other scalar parts of the loss
    (``log_likelihood``, ``kl``, ``mutual_info_p``, ``kl_weight``: those of
    ``NodeCVAE.loss``), the annealed ``temperature`` (and ``z_logit_clip``
    where clipping is on) of ``model.annealed``, and the learning rate the
    step used (``lr``; ``lr_map_encoder`` for the map encoder's Adam group).
    The step is the run's optimisation step count (``optimisation_steps``,
    1 at the first step). Opening writes a purge mark at the next step, so
    steps that an interrupted run logged after its last checkpoint, and that
    the resumed run trains again, are shown once, as trained again."""

    def __init__(self, writer, step: int):
        self.writer, self.step = writer, step

    @classmethod
    def open(cls, log_dir: Path | str, model: Trajectron) -> "ScalarLog":
        writer_class = summary_writer_class()
        step = optimisation_steps(model)
        return cls(writer_class(log_dir=str(log_dir), purge_step=step + 1), step)

    def step_done(self, model: Trajectron, node_type: str, parts: dict[str, torch.Tensor],
                  lrs: list[float]) -> None:
        """Log the step just taken on a batch of ``node_type`` (``parts``: what
        ``train_step`` returned; ``lrs``: the Adam groups' rates it used)."""
        self.step += 1
        scalars = {name: float(value) for name, value in parts.items() if value.ndim == 0}
        annealed = model.annealed(node_type)  # the values this step's loss used
        scalars["kl_weight"] = annealed.kl_weight
        scalars["temperature"] = annealed.temperature
        if annealed.z_logit_clip is not None:
            scalars["z_logit_clip"] = annealed.z_logit_clip
        for name, lr in zip(("lr", "lr_map_encoder"), lrs):
            scalars[name] = lr
        for name, value in scalars.items():
            self.writer.add_scalar(f"{node_type}/{name}", value, self.step)

    def close(self) -> None:
        self.writer.close()  # flushes


def summary_writer_class():
    """``torch.utils.tensorboard.SummaryWriter``; a RuntimeError naming the fix when tensorboard is not installed."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError as error:
        raise RuntimeError(f"TensorBoard logging needs the tensorboard package ({error}); install the pinned "
                           "requirements: pip install -r requirements.txt") from None
    return SummaryWriter
