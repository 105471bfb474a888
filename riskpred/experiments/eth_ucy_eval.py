"""Evaluation of a checkpoint on an ETH/UCY test split, the original's protocol.

Trajectron++ (eccv2020) ``evaluate.py`` for pedestrians: every (t, agent) of
the test scene with at least ``min_history`` = 7 past steps (8 points) and
``min_future`` = 12 future steps, 12 steps (4.8 s) predicted; errors are
pruned to the future that exists (ADE = mean over the valid steps, FDE = the
error at the last valid step). The "most likely" of the original's
pedestrian evaluation is the mode of the full 25-latent mixture
(``full_dist_mode``); ``most_likely_z`` (the nuScenes one) is also offered.

Keys follow the reference files ``trajectron_weights/reference/ml_<scene>.csv``:
``scene`` = ``<split>_test``, ``t`` = frame_id // 10 minus the file's smallest,
``node`` = the pedestrian id of the file. univ's test split has two files, so
there a ``file`` column (the file name) completes the key. Positions
(``pred_x_last``, ``pred_y_last``) are in the file's centred frame (m).
"""
from __future__ import annotations

import dataclasses
import re
import time
from collections import Counter
from pathlib import Path
from typing import Optional

import numpy as np
import pandas as pd
import torch
from tqdm import tqdm

from riskpred.data.config import DataConfig, eth_ucy_config
from riskpred.data.eth_ucy import SPLITS, read_eth_ucy_file
from riskpred.data.examples import ExampleBuilder, iterate_batches
from riskpred.data.scenes import SceneArrays
from riskpred.experiments.config import EthUcyEvalConfig
from riskpred.experiments.sampling import next_seed, seeded_draws
from riskpred.metrics import ade_best_of_n, ade_most_likely, fde_best_of_n, fde_most_likely, kde_nll, valid_steps
from riskpred.model.trajectron import Trajectron
from riskpred.runtime import paths
from riskpred.schema.results import column_means
from riskpred.training.checkpoints import load_model

KEY_COLUMNS = ("scene", "t", "node")  # with "file" where a split has several: one agent at one time


def require_eth_ucy_model(model: Trajectron, source: str) -> None:
    """Refuse a model that cannot be evaluated on ETH/UCY (no PEDESTRIAN node
    model, or a step other than 0.4 s); ``source`` names where it came from."""
    if "PEDESTRIAN" not in model.node_models or model.cfg.dt != 0.4:
        raise ValueError(f"{source}: not an ETH/UCY model (expected PEDESTRIAN at dt 0.4 s, "
                         f"got {list(model.node_models)} at dt {model.cfg.dt})")


def default_eth_ucy_root() -> Path:
    return paths.shared_data() / "eth_ucy"


def load_test_files(root: Path | str, scene: str, config: Optional[DataConfig] = None
                    ) -> tuple[list[SceneArrays], list[str]]:
    """The test scenes of ``root/<scene>/test/*.txt`` (sorted) and their file names."""
    if scene not in SPLITS:
        raise ValueError(f"ETH/UCY scene {scene!r}; expected one of {SPLITS}")
    config = config or eth_ucy_config()
    folder = Path(root) / scene / "test"
    files = sorted(folder.glob("*.txt"))
    if not files:
        raise FileNotFoundError(f"{folder}: no .txt files (expected the Trajectron++ ETH/UCY layout)")
    counts: Counter = Counter()
    scenes, names = [], []
    for path in files:
        s = read_eth_ucy_file(path, f"{scene}_test", config, counts)
        if s is not None:
            scenes.append(s)
            names.append(path.name)
    return scenes, names


def evaluate_eth_ucy(model: Trajectron, scene: str, cfg: Optional[EthUcyEvalConfig] = None,
                     root: Path | str | None = None, data_config: Optional[DataConfig] = None,
                     progress: bool = True) -> pd.DataFrame:
    """Per-agent table of one ETH/UCY test split: scene, (file,) t, node, ade,
    fde, pred_x_last, pred_y_last, history_steps (past steps the input holds,
    at most max_history) (+ ade_best, fde_best, kde_nll when asked)."""
    cfg = cfg or EthUcyEvalConfig()
    data_config = dataclasses.replace(data_config or eth_ucy_config(), prediction_horizon=cfg.horizon)
    scenes, files = load_test_files(root or default_eth_ucy_root(), scene, data_config)
    model = model.to(cfg.device)
    generator = torch.Generator().manual_seed(cfg.seed + 104729)
    builder = ExampleBuilder(scenes, "PEDESTRIAN", data_config)
    batches = iterate_batches(scenes, "PEDESTRIAN", data_config, batch_size=cfg.batch_size,
                              min_history=cfg.min_history, min_future=cfg.min_future, builder=builder,
                              batch_stride=cfg.batch_stride)
    n_samples = max(cfg.best_of, cfg.kde_samples)
    frames = []
    for number, batch in enumerate(tqdm(batches, desc=f"evaluate {scene}", disable=not progress, leave=False)):
        if number and n_samples:  # an audit of the full pass: the skipped batches' draws, so the
            for _ in range(cfg.batch_stride - 1):  # kept ones get the seeds the whole pass gives them
                next_seed(generator)
        batch = batch.to(cfg.device)
        truth, fut_len = batch.fut, batch.fut_len.long()
        ml = model.predict(batch, cfg.horizon, 1, cfg.mode)[0]  # [B, T, 2]
        valid = valid_steps(fut_len, cfg.horizon)  # [B, T]: the original prunes the steps past a track's end
        ade, fde = ade_most_likely(ml, truth, valid), fde_most_likely(ml, truth, valid)
        si = batch.scene_index.cpu().numpy()
        ai = batch.agent_index.cpu().numpy()
        last = torch.gather(ml, 1, (fut_len.clamp(1, cfg.horizon) - 1)[:, None, None].expand(-1, 1, 2))[:, 0]
        row = {"scene": f"{scene}_test", "file": np.asarray(files, dtype=object)[si],
               "t": batch.timestep.cpu().numpy(),
               "node": np.asarray([scenes[s].agent_id[a] for s, a in zip(si, ai)], dtype=object),
               "ade": ade.cpu().numpy(), "fde": fde.cpu().numpy(),
               "pred_x_last": last[:, 0].cpu().numpy(), "pred_y_last": last[:, 1].cpu().numpy(),
               "history_steps": (data_config.max_history - batch.first_history_index).cpu().numpy()}
        if n_samples:
            with seeded_draws(generator, cfg.device):
                samples = model.predict(batch, cfg.horizon, n_samples, "samples")  # [S, B, T, 2]
            full = fut_len >= cfg.horizon
            if cfg.best_of:
                best = samples[: cfg.best_of]  # [N, B, T, 2]
                row["ade_best"] = ade_best_of_n(best, truth, valid).cpu().numpy()
                row["fde_best"] = fde_best_of_n(best, truth, valid).cpu().numpy()
            if cfg.kde_samples:
                nll = torch.full((batch.size,), float("nan"), dtype=torch.float64)
                if bool(full.any()):
                    nll[full.cpu()] = kde_nll(samples[: cfg.kde_samples][:, full], truth[full, : cfg.horizon]).cpu()
                row["kde_nll"] = nll.numpy()
        frames.append(pd.DataFrame(row))
    table = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=["scene", "file", "t", "node"])
    if len(files) == 1:
        table = table.drop(columns="file")
    return table


def key_columns(table: pd.DataFrame) -> list[str]:
    """(file,) scene, t, node: ``file`` only where the split has several files."""
    return (["file"] if "file" in table else []) + list(KEY_COLUMNS)


def compare_to_reference(table: pd.DataFrame, reference: Path | str | pd.DataFrame, fde_tol: float = 0.02
                         ) -> dict:
    """Agent-by-agent comparison with a reference per-agent file (columns
    scene, t, node, ade, fde): whether the key sets are equal, the share of
    agents whose FDE is within ``fde_tol`` m, and the mean ADE/FDE of both."""
    ref = reference if isinstance(reference, pd.DataFrame) else pd.read_csv(reference)
    keys = [k for k in key_columns(table) if k in ref]
    ours = table.assign(node=table["node"].astype(str), t=table["t"].astype(int))
    ref = ref.assign(node=ref["node"].astype(str), t=ref["t"].astype(int))
    merged = ours.merge(ref, on=keys, how="outer", suffixes=("", "_ref"), indicator=True)
    both = merged[merged["_merge"] == "both"]
    diff = (both["fde"] - both["fde_ref"]).abs()
    return {
        "agents": int(len(ours)), "reference_agents": int(len(ref)),
        "same_keys": bool((merged["_merge"] == "both").all()),
        "only_ours": int((merged["_merge"] == "left_only").sum()),
        "only_reference": int((merged["_merge"] == "right_only").sum()),
        "share_fde_within_tol": float((diff <= fde_tol).mean()) if len(both) else 0.0,
        "fde_tol": fde_tol, "max_fde_diff": float(diff.max()) if len(both) else float("nan"),
        "ade": float(ours["ade"].mean()), "fde": float(ours["fde"].mean()),
        "ade_ref": float(ref["ade"].mean()), "fde_ref": float(ref["fde"].mean()),
    }


# The published Trajectron++ numbers on the five ETH/UCY leave-one-out splits
# (Salzmann et al., ECCV 2020: the dynamics-integration model, "attention radius
# 3 m", 100 epochs; ML = most likely, metrics in m at 12 steps, KDE NLL in nats).
# tests/test_released_equivalence.py checks them against the shared data README.
PUBLISHED_ETH_UCY = """
| scene | ML ADE | ML FDE | best-of-20 ADE | best-of-20 FDE | KDE NLL |
|---|---|---|---|---|---|
| eth   | 0.71 | 1.66 | 0.39 | 0.83 |  1.80 |
| hotel | 0.22 | 0.46 | 0.12 | 0.21 | -1.29 |
| univ  | 0.44 | 1.17 | 0.20 | 0.44 | -0.89 |
| zara1 | 0.30 | 0.79 | 0.15 | 0.33 | -1.13 |
| zara2 | 0.23 | 0.59 | 0.11 | 0.25 | -2.19 |
"""


def published_eth_ucy_table(readme: Path | str | None = None) -> pd.DataFrame:
    """The published Trajectron++ ETH/UCY table, one row per scene, numeric columns:
    :data:`PUBLISHED_ETH_UCY`, or the first markdown table with a ``scene`` column
    of the file ``readme``."""
    if readme is None:
        return _scene_table(PUBLISHED_ETH_UCY.splitlines(), "PUBLISHED_ETH_UCY")
    readme = Path(readme)
    if not readme.is_file():
        raise FileNotFoundError(f"published-results README not found: {readme}")
    return _scene_table(readme.read_text().splitlines(), readme)


def _scene_table(lines: list[str], source) -> pd.DataFrame:
    start = next((i for i, line in enumerate(lines) if re.match(r"^\|\s*scene\s*\|", line)), None)
    if start is None:
        raise ValueError(f"{source}: no markdown table with a 'scene' column")
    header = [c.strip() for c in lines[start].strip().strip("|").split("|")]
    rows = []
    for line in lines[start + 2:]:
        if not line.startswith("|"):
            break
        rows.append([c.strip() for c in line.strip().strip("|").split("|")])
    table = pd.DataFrame(rows, columns=header).set_index("scene")
    return table.apply(pd.to_numeric)


def summary(table: pd.DataFrame, mode: str) -> dict:
    """Mean metrics of a per-agent table, with the agent count and mode."""
    present = [c for c in ("ade", "fde", "ade_best", "fde_best", "kde_nll") if c in table]
    return {"mode": mode, **column_means(table, {c: c for c in present}, count="agents")}


def timed_evaluation(model: Trajectron, scene: str, cfg: EthUcyEvalConfig, root: Path | str | None = None,
                     progress: bool = True) -> tuple[pd.DataFrame, float]:
    """``evaluate_eth_ucy`` and its wall time (s)."""
    start = time.perf_counter()
    table = evaluate_eth_ucy(model, scene, cfg, root, progress=progress)
    return table, time.perf_counter() - start


def evaluate_released_eth_ucy(checkpoints: dict[str, Path], cfg: Optional[EthUcyEvalConfig] = None,
                        root: Path | str | None = None, reference_dir: Path | str | None = None,
                        published: Optional[pd.DataFrame] = None, progress: bool = True) -> pd.DataFrame:
    """One row per ETH/UCY scene of ``checkpoints`` ({scene: checkpoint dir}):
    riskpred's mean most-likely ADE/FDE (and best-of-N / KDE NLL when ``cfg``
    asks), the agent count and wall time, the original's reference means and
    the share of agents within 0.02 m FDE of it where ``reference_dir`` has
    ``ml_<scene>.csv``, and the published table's values."""
    cfg = cfg or EthUcyEvalConfig()
    reference_dir = Path(reference_dir) if reference_dir else paths.shared_data() / "trajectron_weights" / "reference"
    published = published if published is not None else published_eth_ucy_table()
    rows = []
    for scene, directory in checkpoints.items():
        table, seconds = timed_evaluation(load_model(Path(directory), device=cfg.device)[0], scene, cfg, root, progress)
        row = {"scene": scene, **summary(table, cfg.mode), "seconds": seconds}
        ref = reference_dir / f"ml_{scene}.csv"
        if ref.is_file():
            c = compare_to_reference(table, ref)
            row.update({"ref_ade": c["ade_ref"], "ref_fde": c["fde_ref"], "same_keys": c["same_keys"],
                        "share_fde_within_0.02": c["share_fde_within_tol"]})
        if scene in published.index:
            row.update({f"published {k}": v for k, v in published.loc[scene].items()})
        rows.append(row)
    return pd.DataFrame(rows).set_index("scene")
