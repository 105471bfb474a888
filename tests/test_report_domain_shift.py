"""report.domain_shift: the released models against the study's runs, paired by example."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from riskpred.report.domain_shift import SHIFT_COLUMNS, released_versus_study
from riskpred.report.slices import METADATA_COLUMNS


def _table(scheme, seed, n=40, offset=0.0):
    rows = []
    for node_type in ("VEHICLE", "PEDESTRIAN"):
        for t in range(n):
            for horizon in (1.0, 3.0):
                row = {c: 0.0 for c in METADATA_COLUMNS}
                row.update(scheme=scheme, seed=seed, node_type=node_type, scene="s", t=t, agent=f"a{t % 7}",
                           map_name="m", horizon_s=horizon, fde_ml=1.0 + 0.01 * (t % 5) + offset,
                           fde_cv=2.0 + 0.1 * t, ade_ml=0.5, kde_nll=0.0, ade_best=0.4, fde_best=0.8)
                rows.append(row)
    return pd.DataFrame(rows)


def test_a_released_model_is_paired_with_the_study_over_seeds_on_shared_examples():
    study = pd.concat([_table("baseline", 0, offset=-0.05), _table("baseline", 1, offset=0.05),
                       _table("location_risk", 0)], ignore_index=True)
    released = _table("baseline", 0, n=20, offset=0.3)  # every example also in the study
    released = pd.concat([released, _table("non_stationary", 0)], ignore_index=True)  # not in the study: no row
    frame = released_versus_study(released, study)
    assert list(frame.columns) == list(SHIFT_COLUMNS)
    assert frame[["scheme", "node_type", "examples", "study_seeds", "verdict"]].values.tolist() == [
        ["baseline", "PEDESTRIAN", 20, 2, "study better"], ["baseline", "VEHICLE", 20, 2, "study better"]]
    np.testing.assert_allclose(frame["difference"], 0.3, atol=1e-12)  # the seeds' mean is the table's fde_ml
    np.testing.assert_allclose(frame["fde_released"] - frame["fde_study"], frame["difference"], atol=1e-12)
    better = released_versus_study(released.assign(fde_ml=released["fde_ml"] - 0.6), study)
    assert set(better["verdict"]) == {"released better"}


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
    subset = table[table["t"] % 4 == 0]
    frame = released_versus_study(subset, table)
    at3 = subset[subset["horizon_s"] == 3.0].groupby("node_type").size()
    assert frame.set_index("node_type")["examples"].to_dict() == at3.to_dict()
    assert (frame["difference"] == 0).all() and (frame["verdict"] == "not resolved").all()
