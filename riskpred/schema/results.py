"""The per-example result table: one row per (example, horizon).

Everything in the paper's tables is a group-by over this table, so the model
is run once and any slice is computed later. ``evaluate`` computes it, a run
writes it as ``RESULT_FILE`` (gzipped csv, floats at ``RESULT_DIGITS``
significant digits: the study's full test splits make tens of MB of text) and
``riskpred.report`` reads it.

Columns (units):
  scheme          weight scheme that trained the model (str)
  seed            training seed (int)
  node_type       PEDESTRIAN | VEHICLE
  scene           scene name (str); ``t`` timestep index; ``agent`` agent id (str)
  map_name        location / map name (str)
  x, y            raw current position, global map frame (m)
  path_length     first history to last future step (m)
  max_hist_speed  maximum speed over the observed history (m/s)
  location_weight heatmap weight at (x, y) on map_name, 1 outside the grid
  horizon_s       prediction horizon (s)
  ade_ml, fde_ml  most-likely ADE / FDE up to that horizon (m); the mode used
                  is named in the metrics file beside the table
  kde_nll         KDE NLL up to that horizon (nats)
  ade_best, fde_best  best-of-N ADE / FDE (m), N in the metrics file

Written beside them by ``evaluate`` (``riskpred.experiments.metric_columns``),
not required of older tables:
  fde_cv          constant-velocity FDE from the same current state (m)
  min_ade_k, min_fde_k  minADE_k / minFDE_k over the first k samples, k = 1, 5, 10 (m)
  miss_ml, miss_k 1 when the most-likely path (every one of the first k
                  samples) strays >= 2 m from the truth at some step, else 0
  off_road        share of the samples leaving the drivable area (vehicles;
                  NaN for pedestrians); off_road_ml the same flag for the
                  most-likely path
  vru_encounter, vru_foreseen, vru_foreseen_ml, vru_foreseen_cv  near misses with
                  vulnerable road users (``riskpred.experiments.near_miss``; NaN
                  for pedestrians)
  speed_slice, high_speed, location_category  the paper's slice labels at its
                  thresholds (``riskpred.report.slices.slice_labels``):
                  stat / no-stat, maximum history speed > 14 m/s, L / M / H
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping

import pandas as pd

from riskpred.runtime.paths import atomic_write, atomic_write_text

RESULT_FILE = "per_example.csv.gz"  # a run folder's result table
# Significant digits of a stored float: a relative error of at most 5e-8, under the 6e-8 of the float32 in
# which the model predicts, at two thirds of the bytes of the full float64 text.
RESULT_DIGITS = 8
RESULT_FLOAT_FORMAT = f"%.{RESULT_DIGITS}g"

RESULT_COLUMNS = (
    "scheme", "seed", "node_type", "scene", "t", "agent", "map_name", "x", "y",
    "path_length", "max_hist_speed", "location_weight", "horizon_s",
    "ade_ml", "fde_ml", "kde_nll", "ade_best", "fde_best",
)


def read_results(path: str | Path) -> pd.DataFrame:
    """Read a result table, checking that every column is there."""
    path = Path(path)
    table = pd.read_csv(path)
    missing = [c for c in RESULT_COLUMNS if c not in table.columns]
    if missing:
        raise ValueError(f"{path}: result table lacks columns {missing}; expected {list(RESULT_COLUMNS)}")
    return table


def write_results(table: pd.DataFrame, path: str | Path) -> Path:
    """Write atomically (temp file, then rename) so no half-written table is
    left, every float at ``RESULT_DIGITS`` significant digits."""
    path = Path(path)
    missing = [c for c in RESULT_COLUMNS if c not in table.columns]
    if missing:
        raise ValueError(f"result table lacks columns {missing}")
    return write_csv(table, path, float_format=RESULT_FLOAT_FORMAT)


def write_csv(table: pd.DataFrame, path: str | Path, float_format: str | None = None) -> Path:
    """Any table as csv, atomically (a temp file in the same folder, then a
    rename); gzipped where ``path`` ends in ``.gz``, with no time stamp in the
    gzip header, so the same table gives the same bytes."""
    text = table.to_csv(index=False, float_format=float_format)
    if str(path).endswith(".gz"):
        import gzip

        return atomic_write(path, lambda handle: handle.write(gzip.compress(text.encode(), mtime=0)))
    return atomic_write_text(path, text)


def column_means(table: pd.DataFrame, names: Mapping[str, str], count: str = "examples") -> dict:
    """The one summary of a result table: ``{count: rows, name: mean of column}``
    for every ``name -> column`` of ``names`` (NaN for a column the table lacks,
    e.g. the sampled metrics of a most-likely-only evaluation)."""
    means = {name: float(table[column].mean()) if column in table else float("nan")
             for name, column in names.items()}
    return {count: int(len(table)), **means}


def collect_results(results_dir: str | Path) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Every ``RESULT_FILE`` under ``results_dir`` (one per scheme and seed)
    concatenated, and one row per run of its ``metrics.json``
    provenance (scheme, seed, data, splits, most-likely mode, samples)."""
    import json

    results_dir = Path(results_dir)
    files = sorted(results_dir.rglob(RESULT_FILE))
    if not files:
        raise FileNotFoundError(f"{results_dir}: no {RESULT_FILE} found; run the experiment notebook first")
    tables, runs = [], []
    for path in files:
        table = read_results(path)
        tables.append(table)
        metrics_path = path.with_name("metrics.json")
        meta = json.loads(metrics_path.read_text()) if metrics_path.is_file() else {}
        runs.append({"run": str(path.parent.relative_to(results_dir)), "scheme": table["scheme"].iloc[0],
                     "seed": int(table["seed"].iloc[0]),
                     "examples": int(len(table) // max(1, table["horizon_s"].nunique())),
                     **{k: meta.get(k) for k in ("version", "test_split", "train_scenes", "test_scenes",
                                                 "most_likely_mode", "kde_samples", "best_of")},
                     "epochs": len(meta.get("epoch_losses", []))})
    return pd.concat(tables, ignore_index=True), pd.DataFrame(runs)
