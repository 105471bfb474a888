"""Test examples whose track jumps sideways: a lane change of a lane width in one step.

With SUMO's default instant lane change, about 0.7 % of a moving vehicle's
0.5 s steps moved more than 1 m across its heading, which no real vehicle does
and which the model's unicycle dynamics can only explain by extreme controls;
the sample city now spreads a lane change over 3 s, and such steps are rare
(a teleport, a lane change within a junction). Where they are and what they
do to a comparison is an experiment on any data: each test example is marked when a
step of its track within its history or its predicted future moves more than
``threshold_m`` across the heading (the mean of the two frames' headings, so
that a turn along an arc counts as 0, as ``riskpred sample-city`` measures
it), and a comparison is made on the examples with and without such a jump.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from riskpred.data.sample_city.realism import across_heading
from riskpred.data.scenes import SceneArrays

SIDEWAYS_THRESHOLD_M = 1.0  # m across the heading in one step: a lane change of a lane width in 0.5 s
HISTORY_STEPS = 8  # steps before the example's timestep (the model's history)
FUTURE_STEPS = 6  # steps after it (3 s, the horizon of the tables)


def sideways_step_m(scene: SceneArrays) -> np.ndarray:
    """[A, T - 1] metres each agent's raw position moves across its heading
    from frame k to k + 1 (NaN where it is absent from either frame or is no
    vehicle): the scene frame's heading (``state[..., 6]``) averaged over the two frames."""
    heading = scene.state[:, :, 6].astype(np.float64)
    step = np.diff(scene.pos_raw, axis=1)  # [A, T - 1, 2]; the scene frame is the global one shifted
    return across_heading(step[..., 0], step[..., 1], heading[:, :-1], heading[:, 1:])


def sideways_examples(scenes: Sequence[SceneArrays], examples: pd.DataFrame,
                      threshold_m: float = SIDEWAYS_THRESHOLD_M, history_steps: int = HISTORY_STEPS,
                      future_steps: int = FUTURE_STEPS) -> np.ndarray:
    """[len(examples)] True where the track of the example (columns scene, t,
    agent) moves more than ``threshold_m`` across its heading in a step
    between ``history_steps`` before its timestep and ``future_steps`` after it."""
    by_name = {s.name: s for s in scenes}
    out = np.zeros(len(examples), dtype=bool)
    for name, rows in examples.groupby("scene").indices.items():
        if name not in by_name:
            raise ValueError(f"sideways_examples: scene {name!r} of the examples is not among the "
                             f"{len(scenes)} scenes given")
        scene = by_name[name]
        jumps = np.nan_to_num(sideways_step_m(scene), nan=0.0) > threshold_m  # [A, T - 1]
        # jumps before each step index, so that a window's count is a difference of two entries
        before = np.concatenate([np.zeros((len(jumps), 1), int), np.cumsum(jumps, axis=1)], axis=1)  # [A, T]
        agent = {a: k for k, a in enumerate(scene.agent_id)}
        part = examples.iloc[rows]
        k = part["agent"].map(agent).to_numpy(int)
        t = part["t"].to_numpy(int)
        lo, hi = np.maximum(t - history_steps, 0), np.minimum(t + future_steps, jumps.shape[1])
        out[rows] = before[k, hi] > before[k, np.minimum(lo, hi)]
    return out


def versus_released_by_jump(released: pd.DataFrame, study: pd.DataFrame, scenes: Sequence[SceneArrays],
                            horizon_s: float = 3.0, config=None) -> pd.DataFrame:
    """``report.versus_released.released_versus_study`` of the vehicles, once
    on the test examples with a sideways jump (``sideways_examples``) and once
    on those without, in one frame with a ``sideways_jump`` column first."""
    from riskpred.report.versus_released import released_versus_study

    vehicles = released[released["node_type"] == "VEHICLE"]
    keys = vehicles[["scene", "t", "agent"]].drop_duplicates().reset_index(drop=True)
    keys["jump"] = sideways_examples(scenes, keys)
    marked = vehicles.merge(keys, on=["scene", "t", "agent"], how="left", validate="many_to_one")
    parts = []
    for jump in (True, False):
        chosen = marked[marked["jump"] == jump].drop(columns="jump")
        frame = released_versus_study(chosen, study, horizon_s, config)
        parts.append(frame.assign(sideways_jump="yes" if jump else "no"))
    frame = pd.concat(parts, ignore_index=True)
    return frame[["sideways_jump", *[c for c in frame.columns if c != "sideways_jump"]]]
