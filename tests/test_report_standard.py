"""The standard-metrics table: means over seeds of per-seed means, in %, with the seed spread."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from riskpred.report.standard import formatted, single_sample_tails, standard_table


def _results() -> pd.DataFrame:
    rows = []
    for seed, shift in ((0, 0.0), (1, 0.2), (2, 0.4)):
        for scheme in ("non_stationary", "baseline"):
            for node_type, n in (("VEHICLE", 4), ("PEDESTRIAN", 2)):
                for i in range(n):
                    rows.append({"scheme": scheme, "seed": seed, "node_type": node_type, "horizon_s": 3.0,
                                 "min_fde_5": 1.0 + i + shift, "miss_5": float(i % 2),
                                 "off_road": 0.1 * i if node_type == "VEHICLE" else np.nan})
                    rows.append({**rows[-1], "horizon_s": 1.0, "min_fde_5": 99.0})
    return pd.DataFrame(rows)


def test_standard_table_means_over_seeds_and_spread():
    table = standard_table(_results(), 3.0)
    assert list(table.mean.index) == [("PEDESTRIAN", "baseline"), ("PEDESTRIAN", "non_stationary"),
                                      ("VEHICLE", "baseline"), ("VEHICLE", "non_stationary")]
    vehicle = table.mean.loc[("VEHICLE", "baseline")]
    assert vehicle["minFDE_5 (m)"] == pytest.approx(2.5 + 0.2)  # mean of i = 0..3, mean seed shift 0.2
    assert vehicle["miss 2 m, k=5 (%)"] == pytest.approx(50.0)
    assert vehicle["off-road, samples (%)"] == pytest.approx(15.0)
    assert table.seed_std.loc[("VEHICLE", "baseline"), "minFDE_5 (m)"] == pytest.approx(0.2)  # std of 0, .2, .4
    assert np.isnan(table.mean.loc[("PEDESTRIAN", "baseline"), "off-road, samples (%)"])
    assert table.seeds.tolist() == [3, 3, 3, 3] and table.examples.tolist() == [2, 2, 4, 4]
    shown = formatted(table)
    assert shown.loc["minFDE_5 (m)", ("VEHICLE", "baseline")] == "2.70 ± 0.20"
    assert shown.loc["off-road, samples (%)", ("PEDESTRIAN", "baseline")] == "n/a"
    assert list(shown.index[:2]) == ["seeds", "examples"]


def test_standard_table_refuses_a_missing_horizon():
    with pytest.raises(ValueError, match="no rows at horizon 6 s"):
        standard_table(_results(), 6.0)


def test_single_sample_tails_give_the_far_misses_per_seed():
    fde = [0.5, 1.0, 1.5, 2.0, 30.0, 250.0]  # two samples thrown far away
    rows = [{"scheme": scheme, "seed": seed, "node_type": "VEHICLE", "horizon_s": 3.0, "min_fde_1": f * scale}
            for scheme, seed, scale in (("location_risk", 0, 0.1), ("baseline", 1, 1.0), ("baseline", 0, 1.0))
            for f in fde]
    rows.append({**rows[0], "horizon_s": 1.0, "min_fde_1": 1e6})  # another horizon: left out
    tails = single_sample_tails(pd.DataFrame(rows), 3.0)
    assert list(tails.index) == [("VEHICLE", "baseline", 0), ("VEHICLE", "baseline", 1),
                                 ("VEHICLE", "location_risk", 0)]
    base = tails.loc[("VEHICLE", "baseline", 0)]
    assert base["examples"] == 6 and base["median (m)"] == pytest.approx(1.75) and base["max (m)"] == 250.0
    assert base["mean (m)"] == pytest.approx(sum(fde) / 6)
    assert base["> 20 m (%)"] == pytest.approx(100 * 2 / 6) and base["> 100 m (%)"] == pytest.approx(100 / 6)
    assert tails.loc[("VEHICLE", "location_risk", 0), "> 20 m (%)"] == pytest.approx(100 / 6)  # 25 m only
    with pytest.raises(ValueError, match="no min_fde_1 at horizon 2 s"):
        single_sample_tails(pd.DataFrame(rows), 2.0)
