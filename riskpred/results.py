"""The per-example result table: one row per (example, horizon).

Everything in the paper's tables is a group-by over this table, so the model
is run once and any slice is computed later. ``evaluate`` writes it (csv),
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
"""
from __future__ import annotations

from pathlib import Path

import pandas as pd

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
    """Write atomically (temp file, then rename) so no half-written table is left."""
    path = Path(path)
    missing = [c for c in RESULT_COLUMNS if c not in table.columns]
    if missing:
        raise ValueError(f"result table lacks columns {missing}")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    table.to_csv(tmp, index=False)
    tmp.replace(path)
    return path
