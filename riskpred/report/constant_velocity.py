"""Does a trained model beat constant velocity? The first thing to ask of a
run before reading its risk slices: a most-likely prediction that does not
beat extrapolating the current velocity has not learnt the motion, and the
differences between weight schemes are then differences between poor models.

The comparison is paired by example: the same (node type, scene, timestep,
agent) rows of a result table (``riskpred.schema.results``) hold the model's
most-likely FDE (``fde_ml``) and the constant-velocity FDE from the same
current state (``fde_cv``), so the per-example difference
``fde_ml - fde_cv`` (m) carries no between-example noise. Its mean and a
paired-bootstrap interval (``report.bootstrap``) give the verdict per run
(scheme, seed) and node type: "beats" when the whole interval is below 0,
"loses" when it is above 0, else "not resolved".
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from riskpred.report.bootstrap import BootstrapConfig, interval_side, paired_bootstrap
from riskpred.report.slices import paired_difference

CV_COLUMNS = ("scheme", "seed", "node_type", "examples", "fde_ml", "fde_cv", "difference", "low", "high", "verdict")


def cv_verdict(low: float, high: float) -> str:
    """The model against constant velocity from the interval of fde_ml - fde_cv (m)."""
    return {-1: "beats", 1: "loses", 0: "not resolved"}[interval_side(low, high)]


def _at_horizon(table: pd.DataFrame, horizon_s: float) -> pd.DataFrame:
    """The rows of a result table at ``horizon_s``; ValueError naming what is missing."""
    missing = [c for c in ("scheme", "seed", "node_type", "horizon_s", "fde_ml", "fde_cv") if c not in table.columns]
    if missing:
        raise ValueError(f"versus_constant_velocity: the result table lacks columns {missing}")
    at = table[(table["horizon_s"] - horizon_s).abs() < 1e-9]
    if at.empty:
        horizons = sorted(float(h) for h in table["horizon_s"].unique())
        raise ValueError(f"versus_constant_velocity: no rows at horizon {horizon_s} s; the table has {horizons}")
    return at


def versus_constant_velocity(table: pd.DataFrame, horizon_s: float = 3.0,
                             config: BootstrapConfig | None = None) -> pd.DataFrame:
    """One row per (scheme, seed, node type) of ``table`` at ``horizon_s``:
    the examples, mean most-likely and constant-velocity FDE (m), the mean
    paired difference with its bootstrap interval (m) and the verdict
    (``CV_COLUMNS``). The bootstrap of each row is seeded by its own key, so a
    row does not depend on which other runs the table holds."""
    at = _at_horizon(table, horizon_s)
    rows = []
    for (scheme, seed, node_type), group in at.groupby(["scheme", "seed", "node_type"], sort=True):
        rows.append({"scheme": scheme, "seed": int(seed), "node_type": node_type,
                     **_paired(group, f"cv/{scheme}/{seed}/{node_type}/{horizon_s}", config)})
    return pd.DataFrame(rows, columns=list(CV_COLUMNS))


def versus_constant_velocity_by(table: pd.DataFrame, column: str, horizon_s: float = 3.0,
                                config: BootstrapConfig | None = None) -> pd.DataFrame:
    """``versus_constant_velocity`` within each value of ``column`` (a label of
    every row, e.g. ``report.dataset.vehicle_track_classes``' ``track_class``),
    pooled over seeds: one row per (scheme, node type, value), with the median
    paired difference and the share of examples where the model is worse
    beside the mean: where a model that beats constant velocity on average
    still loses to it."""
    if column not in table.columns:
        raise ValueError(f"versus_constant_velocity_by: the result table lacks the column {column!r}")
    at = _at_horizon(table, horizon_s)
    rows = []
    for (scheme, node_type, value), group in at.groupby(["scheme", "node_type", column], sort=True):
        diff = paired_difference(group, "fde_ml", "fde_cv")
        rows.append({"scheme": scheme, "node_type": node_type, column: value,
                     "seeds": group["seed"].nunique(),
                     **_paired(group, f"cv/{scheme}/{node_type}/{column}={value}/{horizon_s}", config),
                     "median_difference": float(np.median(diff)), "share_worse": float((diff > 0).mean())})
    return pd.DataFrame(rows)


def _paired(group: pd.DataFrame, key: str, config: BootstrapConfig | None) -> dict:
    """The examples, mean most-likely and constant-velocity FDE, their mean paired difference with its
    bootstrap interval (m) and the verdict of one group of result rows."""
    result = paired_bootstrap(paired_difference(group, "fde_ml", "fde_cv"), config, key=key)
    return {"examples": result.n, "fde_ml": group["fde_ml"].mean(), "fde_cv": group["fde_cv"].mean(),
            "difference": result.mean, "low": result.low, "high": result.high,
            "verdict": cv_verdict(result.low, result.high)}
