"""Predicted trajectories of chosen test examples, for the prediction figures.

``pick_examples`` chooses the cases from a per-example result table by the
examples' metadata only (never by a model's error), so every scheme and every
released model is drawn on the same examples; ``predict_examples`` runs a model
on them and keeps what ``riskpred.report.figures.plot_predictions`` draws
(``PredictedExample``).
All positions are in the scene frame (metres, the frame of the map raster).
"""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import pandas as pd
import torch

from riskpred.data.batch import Batch
from riskpred.data.config import DataConfig, nuscenes_config
from riskpred.data.examples import ExampleBuilder, ExampleIndex
from riskpred.data.scenes import SceneArrays
from riskpred.experiments.config import ExperimentConfig
from riskpred.experiments.data import load_scenes, run_data
from riskpred.experiments.sampling import seeded_draws
from riskpred.model.trajectron import Trajectron
from riskpred.report.figures import PredictedExample
from riskpred.report.slices import SliceConfig, location_category
from riskpred.schema.results import RESULT_FILE, read_results
from riskpred.training.checkpoints import load_model

# case -> (node type, moving: path length at least the stationary threshold); each case is drawn at the
# riskiest location category that has such an example (H, else M, else L)
CASES = {
    "moving vehicle": ("VEHICLE", True),
    "stationary vehicle": ("VEHICLE", False),
    "pedestrian": ("PEDESTRIAN", True),
}
CATEGORY_NAMES = {"H": "high-risk", "M": "medium-risk", "L": "low-risk"}
PICK_COLUMNS = ("case", "node_type", "scene", "t", "agent", "location_weight")  # case names the category


def pick_examples(results: pd.DataFrame, config: SliceConfig | None = None,
                  cases: Mapping[str, tuple[str, bool]] = CASES) -> pd.DataFrame:
    """One example per case (columns ``PICK_COLUMNS``): among the examples of
    the case's node type and motion at the riskiest location category that
    has any (H, else M, else L), the one whose path length is nearest the
    median of them (a typical member, not a chosen success or failure); the
    case is named with its category, e.g. "moving vehicle, high-risk
    location"; a case without any example is left out. Several seeds or
    schemes in ``results`` do not change the pick."""
    config = config or SliceConfig()
    first = results[np.isclose(results["horizon_s"], results["horizon_s"].min())]
    examples = first.drop_duplicates(["node_type", "scene", "t", "agent"])
    picks = []
    for case, (node_type, moving) in cases.items():
        rows = examples[examples["node_type"] == node_type]
        rows = rows[(rows["path_length"] >= config.stationary_path_length_m) == moving]
        category = location_category(rows["location_weight"].to_numpy(), node_type, config.weight_edges)
        present = [c for c in CATEGORY_NAMES if (category == c).any()]
        if not present:
            continue
        rows = rows[category == present[0]]
        distance = (rows["path_length"] - rows["path_length"].median()).abs()
        order = np.lexsort((rows["agent"].astype(str), rows["t"], rows["scene"].astype(str), distance.to_numpy()))
        picks.append({"case": f"{case}, {CATEGORY_NAMES[present[0]]} location",
                      **rows.iloc[order[0]][list(PICK_COLUMNS[1:])].to_dict()})
    return pd.DataFrame(picks, columns=list(PICK_COLUMNS))


def predict_examples(model: Trajectron, scenes: Sequence[SceneArrays], picks: pd.DataFrame, horizon: int = 8,
                     num_samples: int = 100, most_likely_mode: str = "most_likely_z", seed: int = 0,
                     data_config: DataConfig | None = None, device: str = "cpu") -> list[PredictedExample]:
    """The most-likely path and ``num_samples`` samples over ``horizon`` steps
    of every picked example (``pick_examples``), drawn from ``seed``."""
    picked = pick_batches(scenes, picks, horizon, data_config, device)
    return _predicted(model, scenes, picked, horizon, num_samples, most_likely_mode, seed, device)


def pick_batches(scenes: Sequence[SceneArrays], picks: pd.DataFrame, horizon: int = 8,
                 data_config: DataConfig | None = None, device: str = "cpu") -> list[tuple[pd.Series, int, Batch]]:
    """(pick, scene index, one-example Batch) of every pick, with one
    ExampleBuilder and example index per node type; a pick that is no example
    of the scenes is one ValueError line naming it."""
    data_config = dataclasses.replace(data_config or nuscenes_config(), prediction_horizon=horizon)
    by_name = {s.name: i for i, s in enumerate(scenes)}
    indexed: dict[str, tuple[ExampleBuilder, ExampleIndex]] = {}
    out = []
    for _, pick in picks.iterrows():
        if pick["scene"] not in by_name:
            raise ValueError(f"pick {pick['case']!r}: scene {pick['scene']!r} is not among the {len(scenes)} scenes")
        s = by_name[pick["scene"]]
        if pick["node_type"] not in indexed:
            builder = ExampleBuilder(scenes, pick["node_type"], data_config)
            indexed[pick["node_type"]] = builder, builder.index(min_future=1)
        builder, index = indexed[pick["node_type"]]
        agents = list(scenes[s].agent_id)
        agent = agents.index(pick["agent"]) if pick["agent"] in agents else -1
        rows = np.flatnonzero((index.scene_index == s) & (index.timestep == pick["t"]) & (index.agent_index == agent))
        if rows.size != 1:
            raise ValueError(f"pick {pick['case']!r}: ({pick['scene']}, t={pick['t']}, {pick['agent']}) is not "
                             f"a {pick['node_type']} example")
        out.append((pick, s, builder.build(index.take(rows)).to(device)))
    return out


def _predicted(model: Trajectron, scenes: Sequence[SceneArrays], picked: list[tuple[pd.Series, int, Batch]],
               horizon: int, num_samples: int, most_likely_mode: str, seed: int, device: str
               ) -> list[PredictedExample]:
    generator = torch.Generator().manual_seed(seed)
    out = []
    for pick, s, batch in picked:
        with seeded_draws(generator, device):
            ml = model.predict(batch, horizon, 1, most_likely_mode)[0, 0]  # [T, 2]
            samples = model.predict(batch, horizon, num_samples, "samples")[:, 0]  # [S, T, 2]
        seen = int(batch.first_history_index[0])
        out.append(PredictedExample(
            pick["case"], pick["node_type"], pick["scene"], int(pick["t"]), pick["agent"],
            float(pick["location_weight"]), batch.hist[0, seen:, :2].cpu().numpy(),
            batch.fut[0, : int(batch.fut_len[0])].cpu().numpy(), ml.cpu().numpy(), samples.cpu().numpy(),
            scenes[s].map_for(pick["node_type"]), scenes[s].map_resolution))
    return out


def run_predictions(run_dir: Path | str, cfg: ExperimentConfig, num_samples: int = 100,
                    cases: Mapping[str, tuple[str, bool]] = CASES) -> list[PredictedExample]:
    """``predict_examples`` for a run folder of ``run_experiment`` / ``riskpred
    train``: its newest checkpoint on the picks (``pick_examples``) of its
    result table, over the run's evaluation horizon, most-likely mode
    and seed, on the test split of the dataroot it was evaluated on
    (``run_data``)."""
    run_dir = Path(run_dir)
    model, _ = load_model(run_dir, device=cfg.device)
    picks = pick_examples(read_results(run_dir / RESULT_FILE), cases=cases)
    root, version, test_split = run_data(run_dir)
    scenes, _ = load_scenes(root, version, test_split)
    return predict_examples(model, scenes, picks, cfg.eval_horizon, num_samples, cfg.most_likely_mode,
                            cfg.seed, device=cfg.device)


def predictions_of_models(models: Mapping[str, Trajectron], scenes: Sequence[SceneArrays], picks: pd.DataFrame,
                          horizon: int = 8, num_samples: int = 100, most_likely_mode: str = "most_likely_z",
                          seed: int = 0, data_config: DataConfig | None = None, device: str = "cpu"
                          ) -> tuple[list[PredictedExample], list[str]]:
    """``predict_examples`` of every model (label -> model) on the same picks,
    their batches built once, model after model, with panel titles naming the
    model and the case."""
    picked = pick_batches(scenes, picks, horizon, data_config, device)
    examples, titles = [], []
    for label, model in models.items():
        for example in _predicted(model, scenes, picked, horizon, num_samples, most_likely_mode, seed, device):
            examples.append(example)
            titles.append(f"{label}\n{example.case}\n{example.scene} t={example.t}, "
                          f"weight {example.location_weight:.1f}")
    return examples, titles
