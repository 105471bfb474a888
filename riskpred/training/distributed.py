r"""Data-parallel training over ranks (``torchrun --nproc_per_node=N``) that
equals single-process training on the same *global* batches.

How a global batch of G examples is split (the distributed sampler): every
rank draws the same plan (shuffled order and per-example rotations, from
the same seed, exactly as :func:`riskpred.data.examples.iterate_batches`)
and builds only its contiguous share of each global batch
(:func:`shard_rows`: sizes differ by at most one). Unlike
``torch.utils.data.DistributedSampler``, which shards the epoch's order
and pads it, this keeps the global batches, and so the optimisation steps,
those of a single process. A global batch with fewer than N examples (at
most the last of a node type) is skipped on every rank.

Why the loss needs more than DDP's gradient averaging: the weighted
log-likelihood divides by the global G (or the global sum of weights W),
and the KL with free bits and the InfoVAE mutual information are
non-linear functions of *batch means* (``latent.py``). On rank r with
B_r examples (weight sum W_r) the step therefore

* computes those batch means over all ranks (:func:`global_mean`: the value
  is all-reduced, the gradient flows through the local examples), and
* back-propagates :math:`s_r\,\mathcal L_r` with :math:`s_r = N D_r / D`
  (D_r, D = B_r, G for ``loss_normalisation="batch"``, W_r, W for
  "weights"), so that DDP's mean of the ranks' gradients is the gradient of
  the global batch's loss. Clipping by value runs after the all-reduce.

Each node type's :class:`NodeCVAE` is wrapped in its own
``DistributedDataParallel`` (batches hold one node type, so a single wrapper
would see the other types' parameters unused). The annealer step counters
and the learning-rate schedules advance on every rank at every global batch.
Only rank 0 writes files; every rank restores its own RNG state on resume.
"""
from __future__ import annotations

import os
from contextlib import contextmanager
from dataclasses import dataclass, fields, replace
from typing import Iterator, Optional, Sequence

import numpy as np
import torch
import torch.distributed as dist
from torch import nn

from riskpred.data.batch import Batch
from riskpred.data.config import DataConfig
from riskpred.data.examples import (
    Counted,
    ExampleBuilder,
    ExampleIndex,
    PlannedBatch,
    batch_plan,
    iterate_batches,
    prefetched,
    strided,
)
from riskpred.data.scenes import SceneArrays
from riskpred.model.trajectron import NodeCVAE, Trajectron

TORCHRUN_VARIABLES = ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT")


@dataclass(frozen=True)
class DistInfo:
    rank: int
    world_size: int
    local_rank: int
    backend: str  # "nccl" or "gloo"


# ------------------------------------------------------------ process group
def launched_by_torchrun() -> bool:
    """True when the torchrun variables say there is more than one rank."""
    return int(os.environ.get("WORLD_SIZE", "1")) > 1


def init_from_env(device: str = "cpu") -> DistInfo:
    """Join the process group described by torchrun's environment variables
    (NCCL for a CUDA ``device``, gloo otherwise); returns this rank's info and
    the device string to train on (``cuda:LOCAL_RANK`` for CUDA)."""
    missing = [v for v in TORCHRUN_VARIABLES if v not in os.environ]
    if missing:
        raise ValueError(f"distributed training: environment variables {missing} are not set "
                         f"(launch with torchrun --nproc_per_node=N)")
    local_rank = int(os.environ["LOCAL_RANK"])
    cuda = torch.device(device).type == "cuda"
    if cuda:
        if not torch.cuda.is_available():
            raise ValueError(f"device {device!r}: CUDA is not available")
        torch.cuda.set_device(local_rank)
    backend = "nccl" if cuda else "gloo"
    if not dist.is_initialized():
        dist.init_process_group(backend=backend)
    return DistInfo(dist.get_rank(), dist.get_world_size(), local_rank, dist.get_backend())


@contextmanager
def process_group(device: str) -> Iterator[tuple[DistInfo, str]]:
    """torchrun's process group for the block (``init_from_env``): yields this
    rank's info and the device it computes on (``rank_device``); shut down on
    leaving, also after an error."""
    info = init_from_env(device)
    try:
        yield info, rank_device(device, info)
    finally:
        shutdown()


def rank_device(device: str, info: DistInfo) -> str:
    """``cuda`` -> ``cuda:LOCAL_RANK`` (one GPU per rank); other devices unchanged."""
    return f"cuda:{info.local_rank}" if torch.device(device).type == "cuda" else device


def current() -> Optional[DistInfo]:
    """This rank's info when a process group of more than one rank is running, else None."""
    if not (dist.is_available() and dist.is_initialized()) or dist.get_world_size() < 2:
        return None
    local = int(os.environ.get("LOCAL_RANK", dist.get_rank()))
    return DistInfo(dist.get_rank(), dist.get_world_size(), local, dist.get_backend())


def is_rank_zero() -> bool:
    info = current()
    return info is None or info.rank == 0


def barrier() -> None:
    if current() is not None:
        dist.barrier()


def shutdown() -> None:
    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()


def gather_objects(obj) -> list:
    """Every rank's ``obj`` (picklable), in rank order; [obj] when single-process."""
    info = current()
    if info is None:
        return [obj]
    out: list = [None] * info.world_size
    dist.all_gather_object(out, obj)
    return out


# ----------------------------------------------------------- batch sharding
def shard_rows(rows: np.ndarray, rank: int, world_size: int) -> np.ndarray:
    """Rank ``rank``'s contiguous share of one global batch's rows [G] (shares
    differ in size by at most one, the first ranks taking the larger)."""
    if not 0 <= rank < world_size:
        raise ValueError(f"shard_rows: rank {rank} outside 0..{world_size - 1}")
    return np.array_split(np.asarray(rows), world_size)[rank]


def shard_batch(batch: Batch, rank: int, world_size: int) -> Batch:
    """Rank ``rank``'s share (as :func:`shard_rows`) of a built global batch:
    every tensor field, and every tensor of the neighbour dicts, sliced on
    its first (B) dim. Neighbour padding N stays that of the global batch."""
    rows = torch.as_tensor(shard_rows(np.arange(batch.size), rank, world_size))
    sliced = {}
    for f in fields(batch):
        value = getattr(batch, f.name)
        if isinstance(value, torch.Tensor):
            sliced[f.name] = value[rows]
        elif isinstance(value, dict):
            sliced[f.name] = {k: v[rows] for k, v in value.items()}
    return replace(batch, **sliced)


def sharded_batches(builder: ExampleBuilder, index: ExampleIndex, plan: list[PlannedBatch], rank: int,
                    world_size: int, prefetch: int = 0, skip: int = 0) -> Counted:
    """This rank's share of every planned global batch, built from its rows
    only (``prefetch`` of them ahead, as ``iterate_batches``); global batches
    of fewer than ``world_size`` examples are left out, and then the first
    ``skip`` of those that remain (a resumed epoch), unbuilt."""
    jobs = []
    for planned in plan:
        if planned.rows.size < world_size:
            continue
        share = shard_rows(np.arange(planned.rows.size), rank, world_size)
        angles = None if planned.rotation_deg is None else planned.rotation_deg[share]
        jobs.append(lambda rows=planned.rows[share], angles=angles: builder.build(index.take(rows), angles))
    return prefetched(jobs[skip:], prefetch)


def iterate_shard(builder: ExampleBuilder, rank: int, world_size: int, batch_size: int = 256,
                  shuffle: bool = False, seed: int = 0, augment: bool = False, frequency_multiplier: bool = False,
                  timestep_stride: int = 1, prefetch: int = 0, skip: int = 0) -> Counted:
    """``iterate_batches`` (same arguments, same global batches) for one rank."""
    if skip < 0:
        raise ValueError(f"skip: expected >= 0, got {skip}")
    index = strided(builder.index(None, None, frequency_multiplier), timestep_stride)
    plan = batch_plan(len(index), batch_size, shuffle, seed, augment, builder.config.augment_step_deg)
    return sharded_batches(builder, index, plan, rank, world_size, prefetch, skip)


def training_batches(scenes: Sequence[SceneArrays], node_type: str, config: DataConfig, builder: ExampleBuilder,
                     **options) -> Counted:
    """One epoch's training batches of ``node_type`` for this process: every
    batch of ``iterate_batches(scenes, node_type, config, builder=builder,
    **options)`` in a single process, this rank's share of each under torchrun
    (``iterate_shard``, same options)."""
    info = current()
    if info is None:
        return iterate_batches(scenes, node_type, config, builder=builder, **options)
    return iterate_shard(builder, info.rank, info.world_size, **options)


# ------------------------------------------------------------------ the loss
def global_mean(x: torch.Tensor, total: int, grad_scale: float) -> torch.Tensor:
    """Mean over the examples of all ranks of ``x`` [B_r, ...] -> [...]: the
    value is all-reduced; the gradient is ``grad_scale`` times that of the
    local sum (see the module docstring for the scale)."""
    local = x.sum(dim=0)  # [...]
    total_sum = local.detach().clone()
    dist.all_reduce(total_sum)
    return total_sum / total + grad_scale * (local - local.detach())


class _LossOf(nn.Module):
    """DDP needs ``forward``: this one is the node model's loss."""

    def __init__(self, node_model: NodeCVAE) -> None:
        super().__init__()
        self.node_model = node_model

    def forward(self, batch: Batch, mean=None):
        return self.node_model.loss(batch) if mean is None else self.node_model.loss(batch, mean)


def wrap_node_models(model: Trajectron, device: torch.device) -> dict[str, nn.Module]:
    """One DDP replica per node type (parameters shared with ``model``); the
    wrap broadcasts rank 0's parameters, so every rank starts equal."""
    from torch.nn.parallel import DistributedDataParallel

    ids = [device.index] if device.type == "cuda" else None
    # find_unused_parameters: the decoder's mixture-weight head is unused with one GMM component
    return {nt: DistributedDataParallel(_LossOf(sub), device_ids=ids, find_unused_parameters=True)
            for nt, sub in model.node_models.items()}


def replica_loss(replicas: dict[str, nn.Module], model: Trajectron, batch: Batch
                 ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """(loss to back-propagate on this rank, parts of the *global* batch's loss).

    After ``backward`` DDP holds on every rank the gradient that a single
    process gets from the global batch (the union of the ranks' batches)."""
    info = current()
    if info is None:
        raise ValueError("replica_loss: no process group of more than one rank is running")
    if batch.size < 1:
        raise ValueError(f"rank {info.rank}: empty batch (a global batch needs at least one example per rank)")
    nt = batch.node_type
    node_types = list(model.node_models)
    weight = batch.weight if batch.weight is not None else torch.ones(batch.size)
    mine = torch.tensor([float(batch.size), float(weight.double().sum()), float(node_types.index(nt))],
                        dtype=torch.float64, device=batch.hist.device)
    every = [torch.zeros_like(mine) for _ in range(info.world_size)]
    dist.all_gather(every, mine)
    every = torch.stack(every).cpu()  # [R, 3]
    if bool((every[:, 2] != every[info.rank, 2]).any()):
        got = [node_types[int(i)] for i in every[:, 2]]
        raise ValueError(f"ranks hold batches of different node types {got}: every rank must see the same "
                         f"global batch plan")
    total = int(every[:, 0].sum())
    if model.cfg.loss_normalisation == "batch":
        d_local, d_total = float(batch.size), float(total)
    else:
        d_local, d_total = max(float(every[info.rank, 1]), 1e-12), max(float(every[:, 1].sum()), 1e-12)
    scale = info.world_size * d_local / d_total  # s_r
    grad_scale = d_total / (total * d_local)  # k_r = D / (G D_r)
    loss, parts = replicas[nt](batch, mean=lambda x: global_mean(x, total, grad_scale))
    shares = torch.stack([parts["loss"], parts["log_likelihood"]]).to(torch.float64) * scale
    dist.all_reduce(shares)
    shares = shares / info.world_size  # sum_r (D_r / D) * term_r
    parts = {**parts, "loss": shares[0].to(parts["loss"].dtype),
             "log_likelihood": shares[1].to(parts["log_likelihood"].dtype)}
    return loss * scale, parts
