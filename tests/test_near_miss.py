"""Foreseen near misses (``experiments.near_miss``) on hand-made encounters."""
from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest
import torch
from test_data_examples import line, make_scene

from riskpred.data.scenes import ROLE_MOVING_VEHICLE, ROLE_VRU
from riskpred.experiments.near_miss import NEAR_MISS_COLUMNS, VruPositions, near_miss_columns, step_hits

ORIGIN = np.array([10.0, 10.0])


def _scene():
    """Two VRUs standing all scene long: one beside the first vehicles' road, one near the
    third's; a moving vehicle (not a VRU) on the fourth's road. Risk rows are global."""
    scene = make_scene([(0, line(0, 0, 1, 0))], ["VEHICLE"])
    frames = np.arange(10)
    where = [((15.0, 1.0), ROLE_VRU), ((210.0, 8.0), ROLE_VRU), ((505.0, 0.0), ROLE_MOVING_VEHICLE)]
    xy = np.concatenate([np.tile(p, (10, 1)) for p, _ in where]) + ORIGIN
    return dataclasses.replace(scene, origin=ORIGIN, risk_frame=np.tile(frames, 3).astype(np.int32), risk_xy=xy,
                               risk_role=np.repeat([r for _, r in where], 10).astype(np.int8))


def _path(x0, vx, y0=0.0, vy=0.0):
    k = torch.arange(1, 7, dtype=torch.float64)
    return torch.stack([x0 + vx * k, y0 + vy * k], dim=-1)  # [6, 2]


def test_an_encounter_foreseen_one_missed_a_false_alarm_and_nothing_to_meet():
    # 0: passes 1 m from the first VRU at step 3, foreseen by the most-likely path and half the samples;
    # 1: the same truth, a most-likely path and samples that stop short; 2: stays 8 m from the second VRU
    # (within 20 m now) while its most-likely path swerves to 0.5 m of it; 3: no VRU within 20 m
    truth = torch.stack([_path(0, 5), _path(0, 5), _path(200, 2), _path(500, 2)])
    ml = torch.stack([_path(0, 5), _path(0, 1), _path(200, 2, 0, 1.5), _path(500, 2)])
    away = ml + torch.tensor([0.0, 30.0])
    samples = torch.stack([torch.stack([truth[0], away[1], away[2], away[3]])] * 2
                          + [torch.stack([away[0], away[1], away[2], away[3]])] * 2)  # [4, 4, 6, 2]
    cv = ml.clone()
    current = torch.tensor([[0.0, 0.0], [0.0, 0.0], [200.0, 0.0], [500.0, 0.0]])
    hits = step_hits(ml, samples, truth, cv, current, torch.zeros(4, dtype=torch.long),
                     torch.zeros(4, dtype=torch.long), VruPositions([_scene()]))
    full = near_miss_columns(hits, 6)
    assert list(full) == list(NEAR_MISS_COLUMNS)
    np.testing.assert_array_equal(full["vru_encounter"][:3], [1.0, 1.0, 0.0])
    assert np.isnan(full["vru_encounter"][3])
    np.testing.assert_array_equal(full["vru_foreseen_ml"], [1.0, 0.0, 1.0, 0.0])
    np.testing.assert_array_equal(full["vru_foreseen"], [0.5, 0.0, 0.0, 0.0])
    short = near_miss_columns(hits, 2)  # within 1 s the first two stay 5 m away: apart, not yet met
    np.testing.assert_array_equal(short["vru_encounter"][:3], [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(short["vru_foreseen_ml"], [0.0, 0.0, 0.0, 0.0])
    # the rates a table reads: the share of encounters foreseen and of pairs apart alarmed
    encounter = full["vru_encounter"] == 1
    apart = full["vru_encounter"] == 0
    assert full["vru_foreseen_ml"][encounter].mean() == 0.5 and full["vru_foreseen_ml"][apart].mean() == 1.0


def test_a_frame_past_the_records_has_no_vru():
    vrus = VruPositions([_scene()])
    at = vrus.at(torch.zeros(1, dtype=torch.long), torch.tensor([[9, 10, 40]]))
    assert at.shape == (1, 3, 2, 2)
    torch.testing.assert_close(at[0, 0], torch.tensor([[15.0, 1.0], [210.0, 8.0]]))  # scene frame: global - origin
    assert torch.isnan(at[0, 1:]).all()


def test_table_v_counts_encounters_per_category_and_reads_the_rates():
    from riskpred.report.near_miss import CONSTANT_VELOCITY, near_miss_display, near_miss_table

    rows = []
    # moving vehicles at L (weight 1) and H (weight 9); a stationary one (path 0.5 m) is left out
    for scheme, ml_hit in (("baseline", 0.0), ("location_risk", 1.0)):
        for i, (weight, path, met, share, cv) in enumerate([(1.0, 5.0, 1.0, 0.4, 1.0), (1.0, 5.0, 0.0, 0.1, 0.0),
                                                            (9.0, 5.0, 1.0, 0.8, 0.0), (9.0, 0.5, 1.0, 1.0, 1.0),
                                                            (9.0, 5.0, np.nan, 0.0, 0.0)]):
            rows.append({"scheme": scheme, "seed": 0, "node_type": "VEHICLE", "horizon_s": 3.0, "scene": "s", "t": 4,
                         "agent": f"a{i}",
                         "location_weight": weight, "path_length": path, "max_hist_speed": 5.0,
                         "vru_encounter": met, "vru_foreseen": share, "vru_foreseen_ml": ml_hit if met == 1 else 1.0,
                         "vru_foreseen_cv": cv})
    table = near_miss_table(pd.DataFrame(rows)).set_index(["model", "category"])
    base = table.loc["baseline"]
    assert base.loc["all", "encounters"] == 2 and base.loc["all", "apart"] == 1
    assert base.loc["L", "encounters"] == 1 and base.loc["H", "encounters"] == 1 and base.loc["M", "encounters"] == 0
    assert base.loc["all", "foreseen"] == pytest.approx(0.6) and base.loc["H", "foreseen"] == 0.8
    assert base.loc["all", "foreseen_ml"] == 0.0 and table.loc[("location_risk", "all"), "foreseen_ml"] == 1.0
    assert base.loc["all", "false_alarm"] == 0.1 and base.loc["all", "false_alarm_ml"] == 1.0
    assert np.isnan(base.loc["M", "foreseen"])
    cv = table.loc[CONSTANT_VELOCITY]
    assert cv.loc["all", "foreseen_ml"] == 0.5 and cv.loc["all", "false_alarm_ml"] == 0.0
    assert np.isnan(cv.loc["all", "foreseen"])
    # a second seed of the baseline: its rates are pooled, its examples counted once
    second = pd.DataFrame(rows).query("scheme == 'baseline'").assign(seed=1, vru_foreseen=0.0)
    pooled = near_miss_table(pd.concat([pd.DataFrame(rows), second])).set_index(["model", "category"])
    assert pooled.loc[("baseline", "all"), "encounters"] == 2
    assert pooled.loc[("baseline", "all"), "foreseen"] == pytest.approx(0.3)
    assert pooled.loc[(CONSTANT_VELOCITY, "all"), "encounters"] == 2
    shown = near_miss_display(near_miss_table(pd.DataFrame(rows)))
    assert list(dict.fromkeys(shown.index.get_level_values("model"))) == ["baseline", "location_risk",
                                                                           CONSTANT_VELOCITY]
    assert shown.loc[("baseline", "all"), "foreseen, samples (%)"] == 60.0
    assert shown.loc[("baseline", "all"), "encounters"] == 2 and str(shown["encounters"].dtype) == "Int64"
    assert list(shown.columns) == ["encounters", "foreseen, samples (%)", "foreseen, most likely (%)",
                                   "false alarms, samples (%)", "false alarms, most likely (%)"]
