"""The example keys of the paired comparisons and the paper's slice thresholds, at their edges."""
import numpy as np
import pandas as pd
import pytest

from riskpred.report.bootstrap import BootstrapConfig
from riskpred.report.slices import SliceConfig, paired_difference, per_example, slice_labels, slice_masks
from riskpred.report.tables import TABLE_SPECS, build_table
from riskpred.schema.results import RESULT_COLUMNS


def _rows(examples, horizons=(1.0,)) -> pd.DataFrame:
    """Result rows of ``examples`` (scene, t, agent, baseline FDE, location_risk FDE, extra columns)."""
    rows = []
    for scene, t, agent, base, lr, extra in examples:
        for scheme, fde in (("baseline", base), ("location_risk", lr)):
            for h in horizons:
                rows.append({"scheme": scheme, "seed": 0, "node_type": "VEHICLE", "scene": scene, "t": t,
                             "agent": agent, "map_name": "m", "x": 0.0, "y": 0.0, "path_length": 5.0,
                             "max_hist_speed": 5.0, "location_weight": 1.0, "horizon_s": h, "ade_ml": fde,
                             "fde_ml": fde * h, "kde_nll": 0.0, "ade_best": fde, "fde_best": fde, **extra})
    return pd.DataFrame(rows)[list(RESULT_COLUMNS)]


def test_examples_differing_in_agent_scene_or_time_stay_apart():
    """Two agents at the same scene and time are two examples, as are one
    agent's rows in two scenes or at two times: none is averaged into another."""
    table = _rows([("s", 3, "a", 1.0, 0.5, {}), ("s", 3, "b", 2.0, 2.4, {}),  # another agent
                   ("u", 3, "a", 3.0, 2.0, {}), ("s", 4, "a", 4.0, 4.8, {})])  # another scene, another time
    ex = per_example(table, "fde_ml", "VEHICLE", 1.0)
    assert len(ex) == 4
    got = {(r.scene, r.t, r.agent): (r.baseline, r.location_risk) for r in ex.itertuples()}
    assert got == {("s", 3, "a"): (1.0, 0.5), ("s", 3, "b"): (2.0, 2.4), ("u", 3, "a"): (3.0, 2.0),
                   ("s", 4, "a"): (4.0, 4.8)}
    np.testing.assert_allclose(np.sort(paired_difference(ex, "location_risk", "baseline")), [-1.0, -0.5, 0.4, 0.8])
    t2 = build_table(table, TABLE_SPECS[1], bootstrap=BootstrapConfig(n_resamples=20))
    assert t2.diff_counts.loc["location_risk", (1.0, "all")] == 4
    assert t2.diff.loc["location_risk", (1.0, "all")] == pytest.approx(-0.075)


def _examples(**columns) -> pd.DataFrame:
    n = len(next(iter(columns.values())))
    base = {"path_length": np.full(n, 5.0), "max_hist_speed": np.full(n, 5.0), "location_weight": np.ones(n)}
    return pd.DataFrame({**base, **columns})


def test_the_speed_slices_at_one_metre_and_fourteen_metres_per_second():
    ex = _examples(path_length=[0.99, 1.0, 1.01], max_hist_speed=[13.99, 14.0, 14.01])
    masks = slice_masks(ex, "VEHICLE", "speed", SliceConfig())
    assert masks["stat"].tolist() == [True, False, False]  # stat: a path shorter than 1 m
    assert masks["no-stat"].tolist() == [False, True, True]
    assert masks[">14m/s"].tolist() == [False, False, True]  # above 14 m/s
    labels = slice_labels(_rows([("s", 0, "a", 1.0, 1.0, {})]).iloc[:1].assign(
        path_length=0.99, max_hist_speed=14.01))
    assert labels[["speed_slice", "high_speed"]].values.tolist() == [["stat", True]]


def test_the_location_categories_at_the_quarters_of_the_weight_range():
    config = SliceConfig()
    assert config.weight_edges == tuple(1 + 9 * q for q in (0.25, 0.5, 0.75))  # quarters of [1, 10]
    weights = [1.0, 3.249, 3.25, 5.499, 5.5, 10.0]
    ex = _examples(location_weight=weights)
    vehicles = slice_masks(ex, "VEHICLE", "location", config)
    assert [name for w in range(len(weights)) for name in "LMH" if vehicles[name][w]] == list("LLMMHH")
    pedestrians = slice_masks(ex, "PEDESTRIAN", "location", config)
    assert set(pedestrians) == {"all", "L", "H"}
    assert pedestrians["L"].tolist() == [True, True, False, False, False, False]
    labels = slice_labels(ex.assign(node_type="VEHICLE"))
    assert labels["location_category"].tolist() == list("LLMMHH")


def test_the_tables_take_the_horizons_one_to_four_seconds():
    assert SliceConfig().horizons_s == (1.0, 2.0, 3.0, 4.0)
    table = _rows([("s", 0, "a", 1.0, 0.5, {})], horizons=(0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 5.0))
    t2 = build_table(table, TABLE_SPECS[1], bootstrap=BootstrapConfig(n_resamples=20))
    assert t2.values.columns.get_level_values("horizon_s").unique().tolist() == [1.0, 2.0, 3.0, 4.0]
    assert t2.values.loc["baseline", (4.0, "all")] == 4.0  # FDE 1 m per second
