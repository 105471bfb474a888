"""Examples (scene, timestep, agent) -> one typed Batch, vectorised over the batch.

Follows Trajectron++ eccv2020 ``get_node_timestep_data`` / ``NodeTypeDataset``:
an example needs ``min_history`` past steps and ``prediction_horizon`` future
steps; neighbours are the agents whose dynamic edge value (edge addition /
removal filters over the adjacency history) exceeds 1e-2; rotation
augmentation turns each example's whole neighbourhood by a random multiple of
``augment_step_deg`` about the scene origin (the map patch stays unrotated, as
the original takes it from the non-augmented node).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Iterable, Iterator, Optional, Sequence

import numpy as np
import torch

from .batch import Batch
from .config import NODE_TYPE_IDS, STATE_DIMS, DataConfig
from .maps import MapAtlas, crop_patches
from .scenes import SceneArrays


@dataclass
class ExampleIndex:
    scene_index: np.ndarray  # [E]
    timestep: np.ndarray  # [E]
    agent_index: np.ndarray  # [E] agent row within its scene
    global_agent: np.ndarray  # [E] row in the dataset's agent table

    def __len__(self) -> int:
        return int(self.timestep.shape[0])

    def take(self, rows: np.ndarray) -> "ExampleIndex":
        return ExampleIndex(self.scene_index[rows], self.timestep[rows], self.agent_index[rows],
                            self.global_agent[rows])


def frequency_multipliers(scenes: Sequence[SceneArrays], config: DataConfig) -> list[np.ndarray]:
    """Per-agent node frequency multiplier: Trajectron++'s running counters over
    the non-robot vehicles in scene order (3 * floor(seen / seen_with_this_curvature)
    for curvature > 0.2, resp. > 0.1, of tracks longer than 1 m), else 1."""
    veh = NODE_TYPE_IDS["VEHICLE"]
    cand = [(s.agent_type == veh) & ~s.is_robot for s in scenes]
    curv = np.concatenate([s.curvature[c] for s, c in zip(scenes, cand)]) if scenes else np.zeros(0)
    length = np.concatenate([s.track_length[c] for s, c in zip(scenes, cand)]) if scenes else np.zeros(0)
    moving = length > config.stationary_path_length
    high = moving & (curv > config.curvature_high)
    medium = moving & ~high & (curv > config.curvature_medium)
    total = np.arange(1, curv.size + 1)
    mult = np.ones(curv.size, np.int64)
    mult[high] = 3 * (total[high] // np.cumsum(high)[high])
    mult[medium] = 3 * (total[medium] // np.cumsum(medium)[medium])
    out, start = [], 0
    for s, c in zip(scenes, cand):
        m = np.ones(s.num_agents, np.int64)
        m[c] = mult[start:start + int(c.sum())]
        start += int(c.sum())
        out.append(m)
    return out


def example_index(scenes: Sequence[SceneArrays], node_type: str, config: DataConfig,
                  min_history: Optional[int] = None, min_future: Optional[int] = None,
                  frequency_multiplier: bool = False) -> ExampleIndex:
    """``ExampleBuilder.index`` from the scenes' metadata alone (no tensors
    built): what a run would train or evaluate on, counted before it starts."""
    min_h = config.min_history if min_history is None else min_history
    min_f = config.prediction_horizon if min_future is None else min_future
    mults = frequency_multipliers(scenes, config) if frequency_multiplier else None
    parts = []
    for k, s in enumerate(scenes):
        agents = np.nonzero((s.agent_type == NODE_TYPE_IDS[node_type]) & (config.include_robot | ~s.is_robot))[0]
        start = s.first_frame[agents] + min_h
        # a frozen vehicle's last frame may lie past the scene's (DataConfig.freeze_to_scene_end)
        count = np.maximum(np.minimum(s.last_frame[agents] - min_f, s.num_frames - 1) - start + 1, 0)
        if mults is not None:
            reps = mults[k][agents]
            agents, start, count = (np.repeat(v, reps) for v in (agents, start, count))
        agent = np.repeat(agents, count)
        # t = start + position within the agent's run of examples
        within = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
        t = np.repeat(start, count) + within
        parts.append((np.full(agent.size, k), t, agent))
    if not parts:
        empty = np.zeros(0, np.int64)
        return ExampleIndex(empty, empty, empty, empty)
    scene, t, agent = (np.concatenate(p).astype(np.int64) for p in zip(*parts))
    order = np.lexsort((agent, t, scene))  # scene, then time, then agent (as get_timesteps_data)
    scene, t, agent = scene[order], t[order], agent[order]
    agent_offset = np.concatenate([[0], np.cumsum([sc.num_agents for sc in scenes])[:-1]]).astype(np.int64)
    return ExampleIndex(scene, t, agent, agent_offset[scene] + agent)


def strided(index: ExampleIndex, timestep_stride: int) -> ExampleIndex:
    """The examples of ``index`` whose current timestep is a multiple of ``timestep_stride``."""
    if timestep_stride < 1:
        raise ValueError(f"timestep_stride: expected >= 1, got {timestep_stride}")
    if timestep_stride == 1:
        return index
    return index.take(np.flatnonzero(np.asarray(index.timestep) % timestep_stride == 0))


class ExampleBuilder:
    """Dataset-level tensors of ``scenes`` for batched example assembly of one node type."""

    def __init__(self, scenes: Sequence[SceneArrays], node_type: str, config: DataConfig,
                 map_device: str | torch.device = "cpu"):
        """``map_device``: where the map rasters live and patches are cropped
        (a GPU keeps the crop, the costliest part of a VEHICLE batch, off the CPU)."""
        if node_type not in config.node_types:
            raise ValueError(f"node type {node_type!r} not in DataConfig.node_types {config.node_types}")
        self.scenes, self.node_type, self.config = list(scenes), node_type, config
        sizes = np.array([s.num_agents for s in self.scenes], np.int64)
        self.agent_offset = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
        t_max = max([s.num_frames for s in self.scenes], default=1)
        a_max = int(sizes.max()) if sizes.size else 1
        g = int(sizes.sum())
        state = np.full((g, t_max, 8), np.nan, np.float32)  # [G, T, 8]
        pos_raw = np.full((g, t_max, 2), np.nan)  # [G, T, 2]
        members = np.full((len(self.scenes), a_max), -1, np.int64)  # [S, A_max]
        for k, s in enumerate(self.scenes):
            rows = slice(self.agent_offset[k], self.agent_offset[k] + s.num_agents)
            state[rows, :s.num_frames] = s.state
            # a vehicle frozen past its scene's end (DataConfig.freeze_to_scene_end) stands where it is
            past = np.flatnonzero(s.last_frame >= s.num_frames) + self.agent_offset[k]
            state[past, s.num_frames:] = state[past, s.num_frames - 1:s.num_frames]
            pos_raw[rows, :s.num_frames] = s.pos_raw
            members[k, :s.num_agents] = np.arange(self.agent_offset[k], self.agent_offset[k] + s.num_agents)

        def cat(name):
            return np.concatenate([getattr(s, name) for s in self.scenes]) if self.scenes else np.zeros(0)

        self.state = torch.from_numpy(state)
        self.pos_raw = torch.from_numpy(pos_raw)
        self.members = torch.from_numpy(members)
        self.agent_type = torch.as_tensor(cat("agent_type").astype(np.int64))
        self.first = torch.as_tensor(cat("first_frame").astype(np.int64))
        self.last = torch.as_tensor(cat("last_frame").astype(np.int64))
        self.map_names = tuple(sorted({s.map_name for s in self.scenes}))
        self.scene_map_index = torch.as_tensor([self.map_names.index(s.map_name) for s in self.scenes],
                                               dtype=torch.long)
        self.resolution = torch.as_tensor([s.map_resolution for s in self.scenes], dtype=torch.float64)
        self.atlas: Optional[MapAtlas] = None
        if node_type in config.map_node_types:
            rasters = [s.map_for(node_type) for s in self.scenes]
            if any(r is None for r in rasters):
                missing = next(s.name for s, r in zip(self.scenes, rasters) if r is None)
                raise ValueError(f"scene {missing}: no {node_type} map raster, but DataConfig.map_node_types "
                                 f"asks for {node_type} map patches")
            atlas = MapAtlas.from_rasters(rasters)
            self.atlas = MapAtlas(*(v.to(map_device) for v in (atlas.pixels, atlas.offset, atlas.size_x, atlas.size_y)))

    # ------------------------------------------------------------------ index
    def index(self, min_history: Optional[int] = None, min_future: Optional[int] = None,
              frequency_multiplier: bool = False) -> ExampleIndex:
        """All (scene, t, agent) with at least ``min_history`` past and ``min_future``
        future steps (defaults: config.min_history, config.prediction_horizon)."""
        return example_index(self.scenes, self.node_type, self.config, min_history, min_future, frequency_multiplier)

    # ------------------------------------------------------------------ batch
    def _gather(self, agents: torch.Tensor, times: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """States [..., 8] and presence [...] of ``agents`` at ``times`` (same shape)."""
        safe_agent = agents.clamp(min=0)
        present = (agents >= 0) & (times >= self.first[safe_agent]) & (times <= self.last[safe_agent])
        values = self.state[safe_agent, times.clamp(0, self.state.shape[1] - 1)]
        return torch.where(present[..., None], values, torch.zeros_like(values)), present

    def build(self, examples: ExampleIndex, rotation_deg: Optional[np.ndarray] = None) -> Batch:
        """One Batch of ``examples``; ``rotation_deg`` [B] turns each example's
        neighbourhood about the scene origin (augmentation)."""
        cfg, node_type = self.config, self.node_type
        history, fut_steps = cfg.max_history, cfg.prediction_horizon
        dim = STATE_DIMS[node_type]
        g = torch.as_tensor(examples.global_agent)
        t = torch.as_tensor(examples.timestep)
        s = torch.as_tensor(examples.scene_index)
        batch = g.shape[0]
        degrees = torch.zeros(batch) if rotation_deg is None else torch.as_tensor(rotation_deg, dtype=torch.float32)
        alpha = degrees * (math.pi / 180)

        hist_t = t[:, None] + torch.arange(-history, 1)  # [B, H+1]
        hist_raw, hist_ok = self._gather(g[:, None].expand_as(hist_t), hist_t)  # [B, H+1, 8]
        hist = rotate_states(hist_raw, alpha[:, None], hist_ok)[..., :dim]
        current = hist[:, -1]  # [B, D]
        std = torch.as_tensor(cfg.standardisation.std(node_type), dtype=torch.float32)
        hist_std = std.clone()
        hist_std[:2] = cfg.radius(node_type, node_type)
        rel = torch.zeros_like(current)
        rel[:, :2] = current[:, :2]
        hist_st = torch.where(hist_ok[..., None], (hist - rel[:, None]) / hist_std, torch.zeros_like(hist))

        fut_t = t[:, None] + torch.arange(1, fut_steps + 1)  # [B, F]
        fut_raw, fut_ok = self._gather(g[:, None].expand_as(fut_t), fut_t)
        fut = rotate_states(fut_raw, alpha[:, None], fut_ok)[..., :2]  # [B, F, 2]
        fut_st = torch.where(fut_ok[..., None], (fut - current[:, None, :2]) / std[:2], torch.zeros_like(fut))
        fut_len = fut_ok.sum(dim=1)

        neigh_hist_st, neigh_mask, neigh_value, all_values = self._neighbours(g, t, s, hist_t, current, alpha)

        map_patch = self._map_patch(s, hist_raw, dim)

        speed = torch.linalg.norm(hist_raw[..., 2:4], dim=-1)  # [B, H+1]
        max_speed = torch.where(hist_ok, speed, torch.zeros_like(speed)).max(dim=1).values
        stationary = torch.where(hist_ok, speed == 0, torch.ones_like(hist_ok)).all(dim=1)
        path_t = torch.cat([hist_t, fut_t], dim=1)  # [B, H+1+F]
        path_pos, path_ok = self._gather(g[:, None].expand_as(path_t), path_t)
        step = torch.linalg.norm(path_pos[:, 1:, :2] - path_pos[:, :-1, :2], dim=-1)  # [B, H+F]
        path_length = torch.where(path_ok[:, 1:] & path_ok[:, :-1], step, torch.zeros_like(step)).sum(dim=1)
        pos_raw = self.pos_raw[g, t].float()

        return Batch(
            node_type=node_type, first_history_index=(history - (t - self.first[g])).clamp(min=0),
            hist=hist, hist_st=hist_st, fut=fut, fut_st=fut_st, fut_len=fut_len,
            neigh_hist_st=neigh_hist_st, neigh_mask=neigh_mask, neigh_edge_value=neigh_value,
            edge_mask_all_types=all_values.clamp(max=1.0), map_patch=map_patch,
            scene_index=s, timestep=t, agent_index=torch.as_tensor(examples.agent_index),
            map_index=self.scene_map_index[s], map_names=self.map_names, pos_raw=pos_raw,
            max_hist_speed=max_speed, stationary_hist=stationary, path_length=path_length,
            weight=torch.ones(batch), rotation_deg=degrees)

    def _neighbours(self, g: torch.Tensor, t: torch.Tensor, s: torch.Tensor, hist_t: torch.Tensor,
                    current: torch.Tensor, alpha: torch.Tensor):
        """Per edge type ``node_type->other``: the connected neighbours' standardised
        histories [B, N, H+1, D_other] (relative to the example's ``current`` state
        [B, D]; rotated by ``alpha`` [B] rad with ``config.rotate_neighbours``, else
        unrotated as the original takes them), their mask and edge values [B, N], and
        the sum of all connected edge values [B]; neighbours in scene order."""
        cfg, node_type, dim, batch = self.config, self.node_type, STATE_DIMS[self.node_type], g.shape[0]
        history = cfg.max_history
        neigh_hist_st, neigh_mask, neigh_value, all_values = {}, {}, {}, torch.zeros(batch)
        candidates = self.members[s]  # [B, A_max]
        for other in cfg.node_types:
            edge = f"{node_type}->{other}"
            value = self._edge_values(g, t, candidates, node_type, other)  # [B, A_max]
            connected = value > cfg.edge_connection_threshold
            all_values = all_values + (value * connected).sum(dim=1)
            order = torch.argsort((~connected).to(torch.int8), dim=1, stable=True)  # connected first, scene order
            count = int(connected.sum(dim=1).max()) if batch else 0
            order = order[:, :count]  # [B, N]
            nb = torch.gather(candidates, 1, order)
            mask = torch.gather(connected, 1, order)
            nb = torch.where(mask, nb, torch.full_like(nb, -1))
            nb_t = hist_t[:, None, :].expand(batch, count, history + 1)  # [B, N, H+1]
            nb_raw, nb_ok = self._gather(nb[..., None].expand_as(nb_t), nb_t)  # [B, N, H+1, 8]
            nb_dim = STATE_DIMS[other]
            turn = alpha if cfg.rotate_neighbours else torch.zeros_like(alpha)
            nb_state = rotate_states(nb_raw, turn[:, None, None], nb_ok)[..., :nb_dim]
            shared = min(nb_dim, dim)
            nb_rel = torch.zeros(batch, 1, 1, nb_dim)
            nb_rel[..., :shared] = current[:, None, None, :shared]
            nb_std = torch.as_tensor(cfg.standardisation.std(other), dtype=torch.float32).clone()
            nb_std[:2] = cfg.radius(node_type, other)
            nb_st = (nb_state - nb_rel) / nb_std  # absent steps were zero-padded before this, as the original
            neigh_hist_st[edge] = torch.where(mask[..., None, None], nb_st, torch.zeros_like(nb_st))
            neigh_mask[edge] = mask
            neigh_value[edge] = torch.where(mask, torch.gather(value, 1, order), torch.zeros(batch, count))
        return neigh_hist_st, neigh_mask, neigh_value, all_values

    def _map_patch(self, s: torch.Tensor, hist_raw: torch.Tensor, dim: int) -> Optional[torch.Tensor]:
        """Map patches around each example's unrotated current position (None without an atlas)."""
        if self.atlas is None:
            return None
        res = self.resolution[s]
        centre = torch.floor(hist_raw[:, -1, :2].double() * res[:, None])  # unrotated, as the original
        heading = hist_raw[:, -1, 6].double() if dim == 8 else torch.zeros(len(s), dtype=torch.float64)
        device = self.atlas.pixels.device
        return crop_patches(self.atlas, s.to(device), centre.to(device), heading.to(device), self.config.map_patch)

    def _edge_values(self, g, t, candidates, node_type: str, other: str) -> torch.Tensor:
        """Dynamic edge value [B, A_max] at t of every candidate of type ``other``."""
        add = torch.as_tensor(self.config.edge_addition_filter, dtype=torch.float32)
        rem = torch.as_tensor(self.config.edge_removal_filter, dtype=torch.float32)
        lags = len(add) + len(rem) - 1
        times = t[:, None] - torch.arange(lags)  # [B, L] lag 0 = t
        own, own_ok = self._gather(g[:, None].expand_as(times), times)  # [B, L, 8]
        nb_times = times[:, None, :].expand(-1, candidates.shape[1], -1)  # [B, A, L]
        nb, nb_ok = self._gather(candidates[..., None].expand_as(nb_times), nb_times)  # [B, A, L, 8]
        dist = torch.linalg.norm(nb[..., :2] - own[:, None, :, :2], dim=-1)  # [B, A, L]
        right_type = (self.agent_type[candidates.clamp(min=0)] == NODE_TYPE_IDS[other]) & (candidates >= 0)
        not_self = candidates != g[:, None]
        near = (own_ok[:, None] & nb_ok & (dist <= self.config.radius(node_type, other))
                & (right_type & not_self)[..., None]).float()  # [B, A, L]
        adj = near * self.config.adjacency_value(other)  # the original's adjacency cube
        n_new = len(rem)
        new = torch.stack([torch.clamp((adj[..., lag:lag + len(add)] * add).sum(-1), max=1.0) * near[..., lag]
                           for lag in range(n_new)], dim=-1)  # [B, A, len(rem)] new-edge values at lags 0..
        return torch.clamp((new * rem).sum(-1), max=1.0)


def rotate_states(states: torch.Tensor, alpha: torch.Tensor, present: torch.Tensor) -> torch.Tensor:
    """Rotate [..., 8] states by ``alpha`` (rad, broadcast to states[..., 0]):
    the (x, y) pairs of position, velocity and acceleration, and heading +
    alpha wrapped to [-pi, pi) (heading rate unchanged); absent rows stay 0."""
    if not bool((alpha != 0).any()):
        return states
    cos, sin = torch.cos(alpha), torch.sin(alpha)
    out = states.clone()
    for i in (0, 2, 4):
        x, y = states[..., i], states[..., i + 1]
        out[..., i] = cos * x - sin * y
        out[..., i + 1] = sin * x + cos * y
    heading = torch.remainder(states[..., 6] + alpha + math.pi, 2 * math.pi) - math.pi
    out[..., 6] = torch.where(present, heading, torch.zeros_like(heading))
    return out


def iterate_batches(scenes: Sequence[SceneArrays], node_type: str, config: DataConfig, batch_size: int = 256,
                    shuffle: bool = False, seed: int = 0, augment: bool = False,
                    frequency_multiplier: bool = False, min_history: Optional[int] = None,
                    min_future: Optional[int] = None, builder: Optional[ExampleBuilder] = None,
                    prefetch: int = 0, timestep_stride: int = 1, batch_stride: int = 1,
                    skip: int = 0) -> "Counted":
    """Batches of ``node_type`` examples over ``scenes`` (one pass). ``augment``
    draws a rotation k * config.augment_step_deg per example; ``frequency_multiplier``
    repeats curvy vehicle tracks (Trajectron++ node_freq_mult_train). With
    ``prefetch`` > 0 a background thread builds up to that many batches ahead
    (torch releases the GIL, so assembly overlaps the training step).
    ``timestep_stride`` > 1 keeps only examples whose current timestep is a
    multiple of it (a smaller, still diverse training set for quick runs).
    ``batch_stride`` k > 1 yields only batches 0, k, 2k, ... of the pass, each
    exactly as the whole pass builds it, without building the others (an audit).
    ``skip`` leaves out the first ``skip`` of those batches without building
    them (a training epoch resumed from a mid-epoch checkpoint); the rest are
    those of the whole pass. The batches are built as the iteration reaches
    them; ``len`` is their number."""
    if timestep_stride < 1:
        raise ValueError(f"timestep_stride: expected >= 1, got {timestep_stride}")
    if batch_stride < 1:
        raise ValueError(f"batch_stride: expected >= 1, got {batch_stride}")
    if skip < 0:
        raise ValueError(f"skip: expected >= 0, got {skip}")
    builder = builder or ExampleBuilder(scenes, node_type, config)
    index = strided(builder.index(min_history, min_future, frequency_multiplier), timestep_stride)
    # drawn up front, so that prefetching does not change the random stream
    plan = batch_plan(len(index), batch_size, shuffle, seed, augment, config.augment_step_deg)[::batch_stride]
    jobs = [(lambda p=p: builder.build(index.take(p.rows), p.rotation_deg)) for p in plan[skip:]]
    return prefetched(jobs, prefetch)


@dataclass
class PlannedBatch:
    rows: np.ndarray  # [G] rows of the example index
    rotation_deg: Optional[np.ndarray]  # [G] augmentation angles, None without augmentation


def batch_plan(num_examples: int, batch_size: int, shuffle: bool, seed: int, augment: bool,
               augment_step_deg: float) -> list[PlannedBatch]:
    """The batches of one pass: one numpy Generator draws the permutation, then
    each batch's rotations (multiples of ``augment_step_deg``); a torchrun rank
    builds its share of the same plan (``distributed.sharded_batches``)."""
    if batch_size < 1:
        raise ValueError(f"batch_size: expected >= 1, got {batch_size}")
    rng = np.random.default_rng(seed)
    order = rng.permutation(num_examples) if shuffle else np.arange(num_examples)
    steps = int(round(360.0 / augment_step_deg))
    plan = []
    for start in range(0, num_examples, batch_size):
        rows = order[start:start + batch_size]
        angles = rng.integers(0, steps, rows.size) * augment_step_deg if augment else None
        plan.append(PlannedBatch(rows, angles))
    return plan


@dataclass
class Counted:
    """An iterator over a known number of items (a batch stream, consumed
    once, as the generator it wraps): a progress bar over it shows the total
    and the time left, and ``next`` takes one item, as of any iterator."""
    items: Iterable
    count: int
    _iterator: Optional[Iterator] = field(default=None, init=False, repr=False)

    def __len__(self) -> int:
        return self.count

    def __iter__(self) -> Iterator:
        return self

    def __next__(self):
        if self._iterator is None:
            self._iterator = iter(self.items)
        return next(self._iterator)


def prefetched(jobs: Sequence[Callable[[], Batch]], depth: int) -> Counted:
    """The batches ``job()`` of ``jobs`` in order, each built when the
    iteration reaches it; with ``depth`` > 0 a background thread builds up to
    ``depth`` of them ahead of the consumer."""
    return Counted(_built(jobs, depth), len(jobs))


def _built(jobs: Sequence[Callable[[], Batch]], depth: int) -> Iterator[Batch]:
    if depth <= 0:
        for job in jobs:
            yield job()
        return
    import queue
    import threading

    results: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def work() -> None:
        try:
            for job in jobs:
                if stop.is_set():
                    return
                results.put(job())
        except BaseException as error:  # handed to the consumer
            results.put(error)
        results.put(None)

    thread = threading.Thread(target=work, daemon=True)
    thread.start()
    try:
        while (item := results.get()) is not None:
            if isinstance(item, BaseException):
                raise item
            yield item
    finally:
        stop.set()
        while thread.is_alive():  # drain so the worker can finish
            try:
                results.get(timeout=0.1)
            except queue.Empty:
                pass
