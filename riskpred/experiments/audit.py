"""Re-evaluating a committed run of ``riskpred train``: do its checkpoint and
its result table still agree?

A committed run holds its last checkpoint, the configuration it was evaluated
with (``config.json``, written beside its result table), the heatmaps it
weighted with, and its result table.
``audit_run`` evaluates the checkpoint again on every k-th test batch and
pairs the recomputed most-likely errors and constant-velocity errors with the
committed rows of the same examples, so a test can require them equal (within
float noise) without the hours a full evaluation of the study takes. Sampled
metrics are left out: their random stream is that of the whole pass.
"""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pandas as pd

from riskpred.experiments.config import ExperimentConfig
from riskpred.experiments.data import load_scenes, run_data
from riskpred.experiments.study import evaluate
from riskpred.report.slices import EXAMPLE_KEYS
from riskpred.risk import load_heatmaps
from riskpred.schema.results import RESULT_FILE, read_results
from riskpred.training.checkpoints import load_model

AUDITED_COLUMNS = ("ade_ml", "fde_ml", "fde_cv")  # m; deterministic given the checkpoint


def most_likely_only(cfg: ExperimentConfig) -> ExperimentConfig:
    """``cfg`` with the fewest samples ``evaluate`` accepts (best-of-N's N):
    for re-evaluations that read only the deterministic most-likely and
    constant-velocity errors, not the sampled metrics."""
    return dataclasses.replace(cfg, kde_samples=cfg.best_of)


def run_config(run_dir: str | Path) -> ExperimentConfig:
    """The experiment configuration a run folder was trained and evaluated with."""
    path = Path(run_dir) / "config.json"
    try:
        return ExperimentConfig.from_dict(json.loads(path.read_text())["experiment"])
    except (OSError, ValueError, TypeError, KeyError) as error:
        raise ValueError(f"{path}: expected the config.json of an evaluated riskpred train run "
                         f"({type(error).__name__}: {error})") from None


def audit_run(run_dir: str | Path, batch_stride: int, device: str = "cpu", progress: bool = False) -> pd.DataFrame:
    """One row per (example, horizon) of test batches 0, k, 2k, ... of each
    node type: the example keys, and for each audited column its committed
    value (``<column>``) beside the recomputed one (``<column>_again``)."""
    run_dir = Path(run_dir)
    cfg = dataclasses.replace(run_config(run_dir), device=device)
    cfg = most_likely_only(cfg)
    root, version, test_split = run_data(run_dir)
    scenes, _ = load_scenes(root, version, test_split)
    model, _ = load_model(run_dir, device=device)
    again = evaluate(model, scenes, load_heatmaps(run_dir / "heatmaps.npz"), cfg, progress=progress,
                     batch_stride=batch_stride)
    committed = read_results(run_dir / RESULT_FILE)
    keys = list(EXAMPLE_KEYS)
    paired = again[keys + list(AUDITED_COLUMNS)].merge(committed[keys + list(AUDITED_COLUMNS)], on=keys,
                                                       how="left", suffixes=("_again", ""), validate="one_to_one")
    missing = paired[list(AUDITED_COLUMNS)].isna().all(axis=1)
    if missing.any():
        first = paired.loc[missing, keys].iloc[0].to_dict()
        raise ValueError(f"{run_dir / RESULT_FILE}: {int(missing.sum())} recomputed rows have no committed row, "
                         f"e.g. {first}; expected the table of this checkpoint's evaluation")
    return paired
