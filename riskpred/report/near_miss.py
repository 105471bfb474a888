"""Table V: how often a model foresees the near misses between moving vehicles and
vulnerable road users that happen, and how often it foresees one that does not.

Read from the near-miss columns of the result table (``riskpred.experiments.near_miss``):
of the moving vehicles (the paper's ``no-stat`` slice) at one horizon, the encounters
(``vru_encounter`` 1) and the pairs that stay apart (0, a VRU within 20 m now), per
location category and overall. ``foreseen``: the mean share of a model's samples within
2 m of the VRU at the same time, over the encounters; ``foreseen_ml``: the share of
encounters its most-likely path foresees; ``false_alarm`` / ``false_alarm_ml``: the same
over the pairs that stay apart. Constant velocity is its own row.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from riskpred.report.slices import EXAMPLE_KEYS, SliceConfig, slice_masks

NEAR_MISS_TABLE_COLUMNS = ("model", "category", "encounters", "apart", "foreseen", "foreseen_ml",
                           "false_alarm", "false_alarm_ml")
CONSTANT_VELOCITY = "constant velocity"
CATEGORIES = ("all", "L", "M", "H")


def _rates(rows: pd.DataFrame, model: str, category: str, sampled: str | None, single: str) -> dict:
    """One row of the table; several seeds of a model are pooled (their rates averaged),
    the counts are of distinct examples."""
    met, apart = rows["vru_encounter"] == 1, rows["vru_encounter"] == 0

    def mean(column, where):
        return float(rows.loc[where, column].mean()) if column and where.any() else float("nan")

    def count(where):
        return int(len(rows.loc[where, list(EXAMPLE_KEYS)].drop_duplicates()))

    return {"model": model, "category": category, "encounters": count(met), "apart": count(apart),
            "foreseen": mean(sampled, met), "foreseen_ml": mean(single, met),
            "false_alarm": mean(sampled, apart), "false_alarm_ml": mean(single, apart)}


def near_miss_table(results: pd.DataFrame, horizon_s: float = 3.0, config: SliceConfig | None = None,
                    by: tuple[str, ...] = ("scheme",)) -> pd.DataFrame:
    """Table V (``NEAR_MISS_TABLE_COLUMNS``) of the VEHICLE rows of ``results`` at
    ``horizon_s``: one block of rows per model (``by`` columns joined, seeds pooled
    unless ``by`` names ``seed``), then constant velocity on the first model's
    examples; categories ``all``, L, M, H. Empty without near-miss columns."""
    config = config or SliceConfig()
    vehicles = results[(results["node_type"] == "VEHICLE") & np.isclose(results["horizon_s"], horizon_s)]
    if vehicles.empty or "vru_encounter" not in vehicles:
        return pd.DataFrame(columns=list(NEAR_MISS_TABLE_COLUMNS))
    vehicles = vehicles[slice_masks(vehicles, "VEHICLE", "speed", config)["no-stat"]]
    out = []
    groups = list(vehicles.groupby(list(by), sort=False))
    for key, rows in groups:
        name = ", ".join(str(k) for k in (key if isinstance(key, tuple) else (key,)))
        masks = slice_masks(rows, "VEHICLE", "location", config)
        out += [_rates(rows[masks[c]], name, c, "vru_foreseen", "vru_foreseen_ml") for c in CATEGORIES]
    if groups:  # every model sees the same examples: constant velocity on the first one's
        rows = groups[0][1]
        masks = slice_masks(rows, "VEHICLE", "location", config)
        out += [_rates(rows[masks[c]], CONSTANT_VELOCITY, c, None, "vru_foreseen_cv") for c in CATEGORIES]
    return pd.DataFrame(out, columns=list(NEAR_MISS_TABLE_COLUMNS))


def near_miss_display(table: pd.DataFrame) -> pd.DataFrame:
    """Table V for reading, as narrow as the text column: one row per model and
    location category, the encounters (count) and the rates in percent, one decimal."""
    if table.empty:
        return table
    shown = table.copy()
    for column in ("foreseen", "foreseen_ml", "false_alarm", "false_alarm_ml"):
        shown[column] = (100 * shown[column]).round(1)
    labels = {"encounters": "encounters", "foreseen": "foreseen, samples (%)",
              "foreseen_ml": "foreseen, most likely (%)", "false_alarm": "false alarms, samples (%)",
              "false_alarm_ml": "false alarms, most likely (%)"}
    order = list(dict.fromkeys(table["model"]))
    shown["model"] = pd.Categorical(shown["model"], categories=order)
    shown["category"] = pd.Categorical(shown["category"], categories=list(CATEGORIES))
    long = shown.sort_values(["model", "category"]).set_index(["model", "category"])[list(labels)]
    long["encounters"] = long["encounters"].astype("Int64")
    long.index = pd.MultiIndex.from_arrays([long.index.get_level_values(0).astype(str),
                                            long.index.get_level_values(1).astype(str)], names=["model", "location"])
    return long.rename(columns=labels)
