"""report.versus_released: the study's runs against the released models, paired by example."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from riskpred.report.slices import METADATA_COLUMNS, STANDING_SPEED_MPS
from riskpred.report.versus_released import VERSUS_COLUMNS, released_versus_study


def _table(scheme, seed, n=40, offset=0.0, nll_offset=0.0):
    rows = []
    for node_type in ("VEHICLE", "PEDESTRIAN"):
        for t in range(n):
            for horizon in (1.0, 3.0):
                row = {c: 0.0 for c in METADATA_COLUMNS}
                # every fourth example has a standing history, the rest move
                row.update(scheme=scheme, seed=seed, node_type=node_type, scene="s", t=t, agent=f"a{t % 7}",
                           map_name="m", horizon_s=horizon, fde_ml=1.0 + 0.01 * (t % 5) + offset,
                           max_hist_speed=STANDING_SPEED_MPS if t % 4 == 0 else 5.0,
                           fde_cv=2.0 + 0.1 * t, ade_ml=0.5, kde_nll=0.1 * (t % 3) + nll_offset, ade_best=0.4,
                           fde_best=0.8)
                rows.append(row)
    return pd.DataFrame(rows)


def _rows(frame, *columns):
    return frame[list(columns)].values.tolist()


def test_a_released_model_is_paired_with_the_study_over_seeds_per_history_and_metric():
    study = pd.concat([_table("baseline", 0, offset=-0.05), _table("baseline", 1, offset=0.05),
                       _table("location_risk", 0)], ignore_index=True)
    released = _table("baseline", 0, n=20, offset=0.3, nll_offset=-1.0)  # every example also in the study
    released = pd.concat([released, _table("non_stationary", 0)], ignore_index=True)  # not in the study: no row
    frame = released_versus_study(released, study)
    assert list(frame.columns) == list(VERSUS_COLUMNS)
    fde = frame[frame["metric"] == "fde_ml"]
    # 20 examples: t = 0, 4, 8, 12, 16 stand (at most the standing speed), the other 15 move
    assert _rows(fde, "node_type", "history", "examples", "study_seeds", "verdict") == [
        ["PEDESTRIAN", "all", 20, 2, "study better"], ["VEHICLE", "all", 20, 2, "study better"],
        ["VEHICLE", "moving", 15, 2, "study better"], ["VEHICLE", "standing", 5, 2, "study better"]]
    np.testing.assert_allclose(fde["difference"], 0.3, atol=1e-12)  # the seeds' mean is the table's fde_ml
    np.testing.assert_allclose(frame["released"] - frame["study"], frame["difference"], atol=1e-12)
    nll = frame[frame["metric"] == "kde_nll"]
    assert len(nll) == 4 and set(nll["verdict"]) == {"released better"}
    np.testing.assert_allclose(nll["difference"], -1.0, atol=1e-12)
    better = released_versus_study(released.assign(fde_ml=released["fde_ml"] - 0.6), study, metrics=("fde_ml",))
    assert set(better["metric"]) == {"fde_ml"} and set(better["verdict"]) == {"released better"}


def test_an_infinite_value_leaves_its_example_out_of_that_metric_only():
    study = _table("baseline", 0)
    released = _table("baseline", 0, offset=0.2)
    released.loc[(released["t"] == 1) & (released["node_type"] == "PEDESTRIAN"), "kde_nll"] = np.inf
    frame = released_versus_study(released, study).set_index(["node_type", "history", "metric"])
    assert frame.loc[("PEDESTRIAN", "all", "kde_nll"), "examples"] == 39
    assert frame.loc[("PEDESTRIAN", "all", "fde_ml"), "examples"] == 40


def test_other_data_gives_no_rows_and_a_constant_velocity_mismatch_is_refused():
    study = _table("baseline", 0)
    elsewhere = _table("baseline", 0).assign(scene="other")
    assert released_versus_study(elsewhere, study).empty
    assert released_versus_study(study, study.iloc[0:0]).empty
    shifted = study.assign(fde_cv=study["fde_cv"] + 0.01)
    with pytest.raises(ValueError, match="constant-velocity FDE of PEDESTRIAN examples differs by up to 0.01 m"):
        released_versus_study(shifted, study)


def test_a_run_against_itself_is_zero_on_every_shared_example():
    """A study run read as if released: every shared example, no difference."""
    table = _table("baseline", 0)
    subset = table[table["t"] % 4 == 1]
    frame = released_versus_study(subset, table)
    at3 = subset[subset["horizon_s"] == 3.0].groupby("node_type").size()
    every = frame[frame["history"] == "all"]
    assert every.groupby("node_type")["examples"].first().to_dict() == at3.to_dict()
    assert (frame["difference"] == 0).all() and (frame["verdict"] == "not resolved").all()


def test_committed_evaluations_are_joined_and_displayed_in_words(tmp_path):
    from riskpred.report.versus_released import committed_released, versus_display
    from riskpred.schema.results import RESULT_FILE, write_results

    assert committed_released(tmp_path).empty
    study = _table("baseline", 0)
    (tmp_path / "baseline").mkdir()
    write_results(_table("baseline", 0, offset=0.25), tmp_path / "baseline" / RESULT_FILE)
    released = committed_released(tmp_path)
    assert len(released) == len(study) and set(released["scheme"]) == {"baseline"}
    shown = versus_display(released_versus_study(released, study, metrics=("fde_ml",)))
    assert shown.index[0] == ("baseline", "pedestrians", "all", "most-likely FDE (m)")
    assert shown.iloc[0][["released − study", "verdict"]].tolist() == ["+0.25", "study better"]
    assert shown.iloc[0]["95 % interval"] == "[+0.25, +0.25]"


def test_a_sideways_jump_in_the_window_marks_the_example():
    from riskpred.report.sideways import sideways_examples

    class Scene:  # the fields sideways_examples reads
        name = "s"
        agent_id = np.array(["car"])
        state = np.zeros((1, 20, 8), np.float32)  # heading 0: east
        pos_raw = np.stack([np.arange(20) * 5.0, np.zeros(20)], axis=-1)[None]  # 5 m east per step

    Scene.pos_raw[0, 12:, 1] = 3.5  # a lane width north between frames 11 and 12
    examples = pd.DataFrame({"scene": "s", "t": [2, 3, 6, 17, 19], "agent": "car"})
    # windows t - 8 .. t + 6: t = 6 reaches the step 11 -> 12 with its future, t = 17 with its history;
    # t = 3 ends at frame 9, t = 2 at 8; t = 19 starts at frame 11, the jump's first frame
    assert sideways_examples([Scene], examples).tolist() == [False, False, True, True, True]
    with pytest.raises(ValueError, match="scene 'other' of the examples is not among the 1 scenes"):
        sideways_examples([Scene], examples.assign(scene="other"))


def test_the_display_puts_further_columns_first_among_the_row_labels():
    from riskpred.report.versus_released import versus_display

    frame = released_versus_study(_table("baseline", 0, offset=0.1), _table("baseline", 0), metrics=("fde_ml",))
    shown = versus_display(frame.assign(sideways_jump="yes"), first=("sideways_jump",))
    assert list(shown.index.names) == ["sideways jump", "scheme", "agents", "histories", "measure"]
    assert shown.index[0] == ("yes", "baseline", "pedestrians", "all", "most-likely FDE (m)")
