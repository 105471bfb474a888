"""Foreseen near misses: does a vehicle's prediction come close to a vulnerable road user
where the truth does?

A near miss is a moving vehicle whose true future comes within ``ENCOUNTER_M`` of a
vulnerable road user's (VRU: pedestrian, or rider of a bicycle or motorcycle; the scene's
risk rows, ``SceneArrays.risk_*``, every annotated road user) true position at the same
key frame. For each VEHICLE example and horizon the result table gets:

  vru_encounter    1 where the true future comes within ``ENCOUNTER_M`` of a VRU at the
                   same step up to the horizon, 0 where it stays apart although a VRU is
                   within ``CANDIDATE_RADIUS_M`` now, NaN where none is (nothing to miss)
                   and for pedestrians
  vru_foreseen     share of the samples that come within ``ENCOUNTER_M`` of a VRU's true
                   position at the same step (of an encounter: the encounter foreseen; of
                   a pair that stays apart: a false alarm)
  vru_foreseen_ml  the same, 0 or 1, for the most-likely path
  vru_foreseen_cv  the same for the constant-velocity path

Distances are to every VRU present at that key frame, whichever it is; the VRU's own
motion is its annotated one, not predicted.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import torch

from riskpred.data.scenes import ROLE_VRU, SceneArrays

ENCOUNTER_M = 2.0  # a vehicle and a VRU this close at the same time: a near miss
CANDIDATE_RADIUS_M = 20.0  # a VRU this close now could be met (Trajectron++'s VEHICLE-PEDESTRIAN radius)
NEAR_MISS_NODE_TYPE = "VEHICLE"  # the examples whose paths are tested; pedestrians get NaN
SAMPLE_CHUNK = 100  # samples per distance block: [chunk, B, T, V, 2] floats at a time
NEAR_MISS_COLUMNS = ("vru_encounter", "vru_foreseen", "vru_foreseen_ml", "vru_foreseen_cv")


class VruPositions:
    """Per scene the VRUs' positions at every key frame: [F, V, 2] (scene frame, m; NaN
    where a frame has fewer than V), built on first use and kept."""

    def __init__(self, scenes: Sequence[SceneArrays]) -> None:
        self.scenes = scenes
        self._by_scene: dict[int, torch.Tensor] = {}

    def scene(self, index: int) -> torch.Tensor:
        if index not in self._by_scene:
            s = self.scenes[index]
            vru = s.risk_role == ROLE_VRU
            frames, xy = s.risk_frame[vru].astype(np.int64), s.risk_xy[vru] - s.origin
            per_frame = np.bincount(frames, minlength=s.record_frames)
            out = np.full((s.record_frames, max(int(per_frame.max(initial=0)), 1), 2), np.nan)
            order = np.argsort(frames, kind="stable")
            slot = np.arange(len(order)) - np.repeat(np.cumsum(per_frame) - per_frame, per_frame)
            out[frames[order], slot] = xy[order]
            self._by_scene[index] = torch.from_numpy(out)
        return self._by_scene[index]

    def at(self, scene_index: torch.Tensor, frames: torch.Tensor) -> torch.Tensor:
        """[B, T, V, 2] VRU positions (float32, NaN padded) of example b's scene at
        ``frames`` [B, T] (a frame past the scene's records: none)."""
        index = scene_index.cpu().numpy()
        per = {int(s): self.scene(int(s)) for s in np.unique(index)}
        width = max(p.shape[1] for p in per.values()) if per else 1
        out = torch.full((*frames.shape, width, 2), float("nan"))
        for s, positions in per.items():
            rows = torch.from_numpy(np.flatnonzero(index == s))
            f = frames[rows].cpu()
            inside = (f >= 0) & (f < positions.shape[0])
            picked = positions[f.clamp(0, positions.shape[0] - 1)].float()  # [R, T, V_s, 2]
            picked[~inside] = float("nan")
            out[rows, :, : positions.shape[1]] = picked
        return out


def _close(paths: torch.Tensor, vru: torch.Tensor, tolerance: float) -> torch.Tensor:
    """[..., B, T] whether each path [..., B, T, 2] comes within ``tolerance`` of some VRU
    of ``vru`` [B, T, V, 2] at that step (NaN positions never do)."""
    gap = torch.linalg.norm(paths[..., None, :] - vru, dim=-1)  # [..., B, T, V]
    return (gap < tolerance).any(dim=-1)


def step_hits(ml: torch.Tensor, samples: torch.Tensor, truth: torch.Tensor, cv: torch.Tensor,
              current: torch.Tensor, scene_index: torch.Tensor, timestep: torch.Tensor,
              vrus: VruPositions) -> dict[str, torch.Tensor]:
    """Per step of the future, which paths are within ``ENCOUNTER_M`` of a VRU:
    ``truth`` / ``ml`` / ``cv`` [B, T] bool, ``samples`` [S, B, T] bool, and
    ``candidate`` [B] (a VRU within ``CANDIDATE_RADIUS_M`` of the example's
    ``current`` position [B, 2] at its key frame ``timestep`` [B]). Paths
    [..., B, T, 2] and positions in the scene frame (m)."""
    steps = truth.shape[1]
    frames = timestep.cpu()[:, None] + torch.arange(1, steps + 1)  # [B, T]
    future = vrus.at(scene_index, frames)  # [B, T, V, 2]
    now = vrus.at(scene_index, timestep.cpu()[:, None])[:, 0]  # [B, V, 2]
    truth, ml, cv = truth.float().cpu(), ml.float().cpu(), cv.float().cpu()
    candidate = (torch.linalg.norm(current.float().cpu()[:, None] - now, dim=-1) < CANDIDATE_RADIUS_M).any(dim=-1)
    hits = torch.cat([_close(chunk.float().cpu(), future, ENCOUNTER_M)
                      for chunk in samples.split(SAMPLE_CHUNK, dim=0)], dim=0)  # [S, B, T]
    return {"truth": _close(truth, future, ENCOUNTER_M), "ml": _close(ml, future, ENCOUNTER_M),
            "cv": _close(cv, future, ENCOUNTER_M), "samples": hits, "candidate": candidate}


def near_miss_columns(hits: dict[str, torch.Tensor], h: int) -> dict[str, np.ndarray]:
    """The ``NEAR_MISS_COLUMNS`` [B] up to step ``h`` from ``step_hits``."""
    encounter = hits["truth"][:, :h].any(dim=1)
    known = encounter | hits["candidate"]
    return {
        "vru_encounter": torch.where(known, encounter.double(), torch.tensor(float("nan"))).numpy(),
        "vru_foreseen": hits["samples"][:, :, :h].any(dim=2).double().mean(dim=0).numpy(),
        "vru_foreseen_ml": hits["ml"][:, :h].any(dim=1).double().numpy(),
        "vru_foreseen_cv": hits["cv"][:, :h].any(dim=1).double().numpy(),
    }


def no_near_miss_columns(size: int) -> dict[str, np.ndarray]:
    """NaN columns for examples that are not vehicles."""
    return {name: np.full(size, np.nan) for name in NEAR_MISS_COLUMNS}
