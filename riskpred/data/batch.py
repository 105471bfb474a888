"""One typed batch: everything a training or evaluation step needs.

Shape legend used across riskpred: S samples, B batch, T time, H history
steps, F future steps, N neighbours, K latent values or mixture components,
C channels, D state dimensions.

State layout (dim D): PEDESTRIAN [x, y, vx, vy, ax, ay] (D=6); VEHICLE
[x, y, vx, vy, ax, ay, heading, heading_rate] (D=8), heading in radians
(yaw, counter-clockwise from +x), heading_rate in rad/s.

A batch holds examples of ONE node type (Trajectron++ keeps a separate set of
modules per node type, so it trains and predicts each type on its own batches).

The fields follow Trajectron++ (eccv2020) ``get_node_timestep_data`` exactly,
with padded tensors instead of Python lists so that no step loops over
examples:

* ``hist`` is the unstandardised state history ``x_t`` in the scene frame
  (metres, m/s, m/s^2, rad, rad/s); rows before ``first_history_index`` are
  padding (zeros) and must never be read.
* ``hist_st`` is ``x_st_t``: the history standardised with the node type's
  state mean/std, except that the mean of the position dims is the agent's
  own current position (``hist[:, -1, :2]``; the other dims keep mean 0, as the
  original's ``rel_state[0:2]``) and the position std is the same-type
  attention radius.
* ``fut`` / ``fut_st`` are ``y_t`` / ``y_st_t``: future positions [B, F, 2]
  in the scene frame, and the same relative to the current position and
  scaled by the prediction-state std. Rows past ``fut_len`` are padding.
* ``neigh_hist_st[edge]`` is [B, N, H+1, D_nb]: each neighbour's state history
  (zero-padded where absent, before standardising, as the original) minus the
  ego agent's current state on the shared dims, divided by the neighbour
  type's std with the position std set to the edge's attention radius.
  ``neigh_mask[edge]`` [B, N] marks real neighbours, ``neigh_edge_value[edge]``
  [B, N] is the dynamic-edge value (edge addition/removal filters) at the
  current step. Edge keys are ``"VEHICLE->PEDESTRIAN"`` etc. (source -> target
  as Trajectron++ names them: the first type is the agent, the second the
  neighbour).
* ``map_patch`` [B, C, 100, 100] (float in [0, 1]) is the map crop around the
  agent rotated to its heading, or ``None`` for types without a map encoder.
* Metadata (never fed to the network): ``scene_index``, ``timestep``,
  ``agent_index`` locate the example; ``map_index`` indexes ``map_names``;
  ``pos_raw`` [B, 2] is the raw (unsmoothed) current position in the scene's
  global map frame (metres), used by the location-risk weight;
  ``max_hist_speed`` [B] (m/s) over the observed history; ``stationary_hist``
  [B] is True when the whole observed history has zero velocity (the vehicle
  stationary rule); ``path_length`` [B] (m) from the first history to the last
  future step; ``weight`` [B] multiplies each example's log-likelihood term.

Added by the data path (riskpred.data.examples):

* Note on ``hist_st``: as the original code does (``rel_state[0:2] =
  x[-1, 0:2]``), only the POSITION dims are taken relative to the current
  state; velocity, acceleration and heading keep mean 0. The neighbours'
  states are relative to the agent's current state on all shared dims.

* ``edge_mask_all_types`` [B] is ``clamp(sum of the edge values of ALL the
  agent's neighbours, whatever their type, max=1)``: the value the original
  multiplies into every edge type's encoding (its ``neighbors_edge_value``
  holds the scaling of all connected nodes under each edge key).
* ``rotation_deg`` [B] is the augmentation rotation (degrees, about the scene
  origin) applied to ``hist``, ``fut`` and the neighbours; 0 without
  augmentation. Map patches and ``pos_raw`` are never rotated.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Optional

import torch

NODE_TYPES = ("PEDESTRIAN", "VEHICLE")


@dataclass
class Batch:
    node_type: str
    first_history_index: torch.Tensor  # [B] long
    hist: torch.Tensor  # [B, H+1, D]
    hist_st: torch.Tensor  # [B, H+1, D]
    fut: torch.Tensor  # [B, F, 2]
    fut_st: torch.Tensor  # [B, F, 2]
    fut_len: torch.Tensor  # [B] long, number of valid future steps
    neigh_hist_st: dict[str, torch.Tensor] = field(default_factory=dict)  # edge -> [B, N, H+1, D_nb]
    neigh_mask: dict[str, torch.Tensor] = field(default_factory=dict)  # edge -> [B, N] bool
    neigh_edge_value: dict[str, torch.Tensor] = field(default_factory=dict)  # edge -> [B, N]
    map_patch: Optional[torch.Tensor] = None  # [B, C, 100, 100]
    # metadata
    scene_index: Optional[torch.Tensor] = None  # [B] long
    timestep: Optional[torch.Tensor] = None  # [B] long
    agent_index: Optional[torch.Tensor] = None  # [B] long
    map_index: Optional[torch.Tensor] = None  # [B] long into map_names
    map_names: tuple[str, ...] = ()
    pos_raw: Optional[torch.Tensor] = None  # [B, 2] metres, global frame
    max_hist_speed: Optional[torch.Tensor] = None  # [B] m/s
    stationary_hist: Optional[torch.Tensor] = None  # [B] bool
    path_length: Optional[torch.Tensor] = None  # [B] metres
    weight: Optional[torch.Tensor] = None  # [B]
    # additions (see the docstring)
    edge_mask_all_types: Optional[torch.Tensor] = None  # [B]
    rotation_deg: Optional[torch.Tensor] = None  # [B] degrees

    @property
    def size(self) -> int:
        return int(self.first_history_index.shape[0])

    def to(self, device: torch.device | str) -> "Batch":
        """A copy with every tensor on ``device`` (dicts of tensors included)."""
        moved = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, torch.Tensor):
                moved[f.name] = value.to(device)
            elif isinstance(value, dict):
                moved[f.name] = {k: v.to(device) for k, v in value.items()}
        return replace(self, **moved)

    def history_max_speed(self) -> torch.Tensor:
        """The largest speed over the observed history, [B] (m/s):
        ``max_hist_speed`` where the data path recorded it, else the largest
        norm of ``hist``'s velocity columns (a batch built by hand)."""
        if self.max_hist_speed is not None:
            return self.max_hist_speed
        return torch.linalg.norm(self.hist[..., 2:4], dim=-1).amax(dim=1)

    def with_weight(self, weight: torch.Tensor) -> "Batch":
        return replace(self, weight=weight)
