"""The model-against-constant-velocity check of a run's result table."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from riskpred.report.constant_velocity import CV_COLUMNS, cv_verdict, versus_constant_velocity


def _table(shift_by_run: dict[tuple[str, int, str], float], n: int = 400, noise: float = 1.0) -> pd.DataFrame:
    """Rows at 3 s (and at 1 s, to be ignored) whose fde_ml = fde_cv + shift + noise."""
    rng = np.random.default_rng(0)
    parts = []
    for (scheme, seed, node_type), shift in shift_by_run.items():
        cv = rng.uniform(0.5, 4.0, n)
        for horizon in (1.0, 3.0):
            parts.append(pd.DataFrame({"scheme": scheme, "seed": seed, "node_type": node_type, "horizon_s": horizon,
                                       "fde_cv": cv, "fde_ml": cv + shift + noise * rng.standard_normal(n)}))
    return pd.concat(parts, ignore_index=True)


def test_each_run_and_node_type_gets_the_verdict_of_its_paired_interval():
    runs = {("baseline", 0, "VEHICLE"): -0.5, ("baseline", 0, "PEDESTRIAN"): 0.0, ("baseline", 1, "VEHICLE"): 0.5}
    frame = versus_constant_velocity(_table(runs))
    assert list(frame.columns) == list(CV_COLUMNS)
    verdicts = {(r.scheme, r.seed, r.node_type): r.verdict for r in frame.itertuples()}
    assert verdicts == {("baseline", 0, "VEHICLE"): "beats", ("baseline", 0, "PEDESTRIAN"): "not resolved",
                        ("baseline", 1, "VEHICLE"): "loses"}
    row = frame[(frame.seed == 0) & (frame.node_type == "VEHICLE")].iloc[0]
    assert row.examples == 400 and row.low < row.difference < row.high
    assert row.difference == pytest.approx(row.fde_ml - row.fde_cv)
    assert row.difference == pytest.approx(-0.5, abs=0.15)  # the 1 s rows are not mixed in


def test_a_runs_row_does_not_depend_on_the_other_runs_in_the_table():
    both = versus_constant_velocity(_table({("baseline", 0, "VEHICLE"): -0.1, ("location_risk", 0, "VEHICLE"): 0.1}))
    table = _table({("baseline", 0, "VEHICLE"): -0.1, ("location_risk", 0, "VEHICLE"): 0.1})
    alone = versus_constant_velocity(table[table.scheme == "baseline"])
    pd.testing.assert_frame_equal(both.iloc[:1].reset_index(drop=True), alone)


def test_a_table_without_the_columns_or_the_horizon_is_refused_in_one_line():
    table = _table({("baseline", 0, "VEHICLE"): 0.0})
    with pytest.raises(ValueError, match=r"lacks columns \['fde_cv'\]"):
        versus_constant_velocity(table.drop(columns="fde_cv"))
    with pytest.raises(ValueError, match=r"no rows at horizon 4.0 s; the table has \[1.0, 3.0\]"):
        versus_constant_velocity(table, horizon_s=4.0)


def test_the_verdict_needs_the_whole_interval_on_one_side():
    assert cv_verdict(-0.3, -0.01) == "beats"
    assert cv_verdict(0.01, 0.3) == "loses"
    assert cv_verdict(-0.3, 0.0) == "not resolved"
    assert cv_verdict(float("nan"), float("nan")) == "not resolved"


def test_by_a_label_pooled_over_seeds_with_the_median_and_the_share_worse():
    from riskpred.report.constant_velocity import versus_constant_velocity_by

    table = _table({("baseline", 0, "VEHICLE"): -1.0, ("baseline", 1, "VEHICLE"): -1.0}, n=200, noise=0.0)
    table["track_class"] = np.where(np.arange(len(table)) % 2 == 0, "curvy", "straight")
    # the straight examples: most of them a little worse, a few far better: a mean that beats, a median that loses
    straight = table["track_class"] == "straight"
    offsets = np.where(np.arange(straight.sum()) % 5 == 0, -4.0, 0.5)
    table.loc[straight, "fde_ml"] = table.loc[straight, "fde_cv"] + offsets
    rows = versus_constant_velocity_by(table, "track_class").set_index("track_class")
    assert rows["seeds"].tolist() == [2, 2] and rows["examples"].tolist() == [200, 200]  # 100 per seed at 3 s
    assert rows.loc["curvy", "verdict"] == "beats" and rows.loc["curvy", "share_worse"] == 0.0
    assert rows.loc["straight", "difference"] == pytest.approx(0.2 * -4.0 + 0.8 * 0.5)
    assert rows.loc["straight", "median_difference"] == pytest.approx(0.5)
    assert rows.loc["straight", "share_worse"] == 0.8
    with pytest.raises(ValueError, match="track_class"):
        versus_constant_velocity_by(table.drop(columns="track_class"), "track_class")
