"""The study's runs against the paper's released nuScenes models, paired by example.

The released models were trained on nuScenes and never saw the sample city;
the study's runs were trained on the city's training split. A run that has
learnt the city must predict its test examples better than a model that never
saw it, so this comparison is a test of the training: ``study better`` is what
a run that learnt gives, ``released better`` says that its training failed.
It is paired by example (``report.slices.EXAMPLE_KEYS``): a released model's
error against the study run of its scheme, averaged over the study's
evaluated seeds, on the examples both have, per node type, per history
(vehicles also split into moving and standing histories: maximum history
speed above or at most ``STANDING_SPEED_MPS``) and per metric (most-likely
FDE in m, KDE NLL in nats; lower is better for both). Both tables also hold
the constant-velocity FDE of every example, which depends on the data alone:
where it differs, the two were not evaluated on the same examples.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from riskpred.report.bootstrap import BootstrapConfig, interval_side, paired_bootstrap
from riskpred.report.readable import words
from riskpred.report.slices import STANDING_SPEED_MPS, paired_difference, per_example
from riskpred.schema.results import RESULT_COLUMNS, RESULT_FILE, read_results

VERSUS_COLUMNS = ("scheme", "node_type", "history", "metric", "examples", "study_seeds", "released", "study",
                  "difference", "low", "high", "verdict")
VERSUS_METRICS = ("fde_ml", "kde_nll")
RELEASED = "released "  # prefix of the released models' scheme names in the joined table
SAME_DATA_TOLERANCE = 1e-6  # m: the constant-velocity FDE of one example in two tables of the same data


def versus_verdict(low: float, high: float) -> str:
    """The released model against the study's from the interval of released - study."""
    return {-1: "released better", 1: "study better", 0: "not resolved"}[interval_side(low, high)]


def _histories(node_type: str, examples: pd.DataFrame) -> dict[str, np.ndarray]:
    """Row masks of ``examples`` per history: every example; vehicles also moving and standing."""
    every = np.ones(len(examples), dtype=bool)
    if node_type != "VEHICLE":
        return {"all": every}
    standing = examples["max_hist_speed"].to_numpy() <= STANDING_SPEED_MPS
    return {"all": every, "moving": ~standing, "standing": standing}


def released_versus_study(released: pd.DataFrame, study: pd.DataFrame, horizon_s: float = 3.0,
                          config: BootstrapConfig | None = None,
                          metrics: tuple[str, ...] = VERSUS_METRICS) -> pd.DataFrame:
    """One row per scheme that both tables hold, node type, history and metric
    (``VERSUS_COLUMNS``): the matched examples at ``horizon_s`` (those with a
    finite value in both), the study's evaluated seeds, the mean of the
    released model and of the study's run (each example averaged over seeds
    first), the mean paired difference released - study with its bootstrap
    interval, and the verdict. Empty when the tables share no example (the
    released models evaluated on other data). ``ValueError`` when a shared
    example's constant-velocity FDE differs."""
    schemes = sorted(set(released["scheme"]) & set(study["scheme"])) if len(study) else []
    joined = pd.concat([released.assign(scheme=RELEASED + released["scheme"]), study], ignore_index=True)
    rows = []
    for node_type in sorted(set(released["node_type"])):
        cv = per_example(joined, "fde_cv", node_type, horizon_s)
        for scheme in schemes:
            pair = [scheme, RELEASED + scheme]
            if not set(pair) <= set(cv.columns):
                continue
            shared = cv[pair].notna().all(axis=1).to_numpy()
            if not shared.any():
                continue
            gap = float(np.max(np.abs(cv.loc[shared, scheme] - cv.loc[shared, RELEASED + scheme])))
            if gap > SAME_DATA_TOLERANCE:
                raise ValueError(f"released_versus_study: the constant-velocity FDE of {node_type} examples differs "
                                 f"by up to {gap:.3g} m between the released models' table and the study's; expected "
                                 "both evaluated on the same data")
            seeds = study[(study["scheme"] == scheme) & (study["node_type"] == node_type)]["seed"].nunique()
            for metric in metrics:
                values = per_example(joined, metric, node_type, horizon_s)
                finite = np.isfinite(values[pair].to_numpy(np.float64)).all(axis=1)
                for history, mask in _histories(node_type, values).items():
                    both = values[mask & finite]
                    if both.empty:
                        continue
                    result = paired_bootstrap(paired_difference(both, RELEASED + scheme, scheme), config,
                                              key=f"versus/{scheme}/{node_type}/{history}/{metric}/{horizon_s}")
                    rows.append({"scheme": scheme, "node_type": node_type, "history": history, "metric": metric,
                                 "examples": result.n, "study_seeds": seeds,
                                 "released": both[RELEASED + scheme].mean(), "study": both[scheme].mean(),
                                 "difference": result.mean, "low": result.low, "high": result.high,
                                 "verdict": versus_verdict(result.low, result.high)})
    return pd.DataFrame(rows, columns=list(VERSUS_COLUMNS))


AGENT_LABELS = {"VEHICLE": "vehicles", "PEDESTRIAN": "pedestrians"}


def committed_released(root: Path) -> pd.DataFrame:
    """The per-example tables of the released models' committed evaluations in
    ``root`` (one folder per scheme, ``riskpred evaluate-nuscenes``), joined;
    empty (with the result columns) when ``root`` holds none."""
    tables = [read_results(folder / RESULT_FILE) for folder in sorted(Path(root).glob("*"))
              if (folder / RESULT_FILE).is_file()]
    return pd.concat(tables, ignore_index=True) if tables else pd.DataFrame(columns=list(RESULT_COLUMNS))


def versus_display(frame: pd.DataFrame, first: tuple[str, ...] = ()) -> pd.DataFrame:
    """``released_versus_study`` rows as a reader's table: the scheme, agents,
    histories and measure (in words) as row labels, after the ``first``
    columns of ``frame`` (e.g. ``sideways_jump``, its ``_`` written as a space),
    each number at two decimals, the interval in one cell."""
    def number(value: float) -> str:
        return f"{value:.2f}"

    shown = pd.DataFrame({
        **{name.replace("_", " "): frame[name] for name in first}, "scheme": frame["scheme"],
        "agents": frame["node_type"].map(AGENT_LABELS).fillna(frame["node_type"]),
        "histories": frame["history"], "measure": frame["metric"].map(words),
        "examples": frame["examples"], "released": frame["released"].map(number),
        "study": frame["study"].map(number), "released − study": frame["difference"].map(lambda v: f"{v:+.2f}"),
        "95 % interval": [f"[{low:+.2f}, {high:+.2f}]" for low, high in zip(frame["low"], frame["high"])],
        "verdict": frame["verdict"]})
    labels = [name.replace("_", " ") for name in first] + ["scheme", "agents", "histories", "measure"]
    return shown.set_index(labels)  # row labels, not row numbers
