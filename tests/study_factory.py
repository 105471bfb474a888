"""Synthetic run folders of a study (``report.study.run_folder``) whose result
tables carry known differences, for the tests of the study's report and of a
variant beside it."""
import json

import numpy as np
import pandas as pd

from riskpred.schema.results import RESULT_FILE
from riskpred.schema.runs import run_folder

GAIN = 0.5  # m: location_risk's most-likely FDE is the baseline's minus this, on every vehicle


def run(study, scheme, seed, epochs, table=None, config=None):
    """A run folder trained ``epochs`` of 12 in 0.5 h each; evaluated (10 min) when given its result table;
    ``config`` is added to its resolved config (``{"train": {"epochs": 12}}``)."""
    folder = run_folder(study, scheme, seed)
    (folder / "checkpoints").mkdir(parents=True)
    log = {"epoch_losses": [{"VEHICLE": 1.0}] * epochs,
           "segments": [{"first_epoch": 1, "last_epoch": epochs, "device": "cpu", "torch_threads": 1,
                         "train_seconds": 1800.0 * epochs}]}
    (folder / "checkpoints" / "train_log.json").write_text(json.dumps(log))
    (folder / "checkpoints" / "config.json").write_text(json.dumps({"train": {"epochs": 12}, **(config or {})}))
    if table is not None:
        (folder / "metrics.json").write_text(json.dumps({"evaluation": {"seconds": 600.0}}))
        table.assign(scheme=scheme, seed=seed).to_csv(folder / RESULT_FILE, index=False)


def examples(seed: int, gain: float) -> pd.DataFrame:
    """60 vehicles and 60 pedestrians at 1-4 s; FDE 2 m + a per-example spread + 0.02 m x seed - ``gain``
    (vehicles only), constant velocity 3 m."""
    rng = np.random.default_rng(7)  # the same examples in every run: paired differences are exact
    rows = []
    for node_type in ("VEHICLE", "PEDESTRIAN"):
        spread = rng.uniform(0.0, 0.4, 60)
        for i in range(60):
            for horizon in (1.0, 2.0, 3.0, 4.0):
                fde = 2.0 + spread[i] + 0.02 * seed - (gain if node_type == "VEHICLE" else 0.0)
                rows.append({"node_type": node_type, "scene": "s", "t": i, "agent": f"a{i}", "map_name": "m",
                             "x": 0.0, "y": 0.0, "path_length": 5.0 + i, "max_hist_speed": 10.0 + i % 8,
                             "location_weight": 1.0 + i % 10, "horizon_s": horizon, "ade_ml": fde / 2,
                             "fde_ml": fde, "kde_nll": fde, "ade_best": fde / 4, "fde_best": fde / 2,
                             "fde_cv": 3.0})
    return pd.DataFrame(rows)
