"""Where the paper's study on the sample city stands: one row per planned run.

The study (``results/city_study``, see its README) is every weight scheme
trained with seeds 0, 1 and 2, one ``riskpred train`` folder per run:
``<study_dir>/<scheme, + as _plus_>/seed<k>/``. Its runs take many CPU hours
each and are committed epoch by epoch across sessions, so the results chapter
first says which runs exist, how far each has trained and what its epochs
cost, and reads its tables from the study only once every run is evaluated.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from riskpred.report.constant_velocity import CV_COLUMNS, versus_constant_velocity
from riskpred.risk.heatmap import load_heatmaps
from riskpred.risk.schemes import PAPER_SCHEMES
from riskpred.runtime.run_lock import held_elsewhere
from riskpred.schema.results import RESULT_FILE, read_results
from riskpred.schema.runs import STUDY_SEEDS, read_run_json, run_evaluated, run_folder, segment_epochs, train_log


def study_status(study_dir: str | Path, schemes: tuple[str, ...] = PAPER_SCHEMES,
                 seeds: tuple[int, ...] = STUDY_SEEDS) -> pd.DataFrame:
    """One row per planned run (scheme, seed): ``epochs`` trained of
    ``planned`` (the run's resolved config; NaN before it started),
    ``evaluated`` (its ``metrics.json`` and result table exist), ``running``
    (a ``riskpred train`` holds its folder now, ``runtime.run_lock``),
    ``train_hours`` the wall-clock hours of the segments that record them,
    over the ``timed_epochs`` those trained (an epoch split between
    invocations in the shares of ``segment_epochs``), ``eval_hours`` the
    wall-clock hours of its evaluation (NaN before it), ``device`` /
    ``threads`` of its last segment, and ``state`` in words."""
    rows = []
    for scheme in schemes:
        for seed in seeds:
            folder = run_folder(study_dir, scheme, seed)
            config_path = folder / "checkpoints" / "config.json"
            log = train_log(folder)
            planned = read_run_json(config_path)["train"]["epochs"] if config_path.is_file() else np.nan
            segments = log.get("segments", [])
            timed = [s for s in segments if "train_seconds" in s]
            epochs = len(log.get("epoch_losses", []))
            evaluated = run_evaluated(folder)
            evaluation = read_run_json(folder / "metrics.json").get("evaluation", {}) if evaluated else {}
            last = segments[-1] if segments else {}
            rows.append({"scheme": scheme, "seed": seed, "epochs": epochs, "planned": planned,
                         "evaluated": evaluated, "running": held_elsewhere(folder),
                         "train_hours": sum(s["train_seconds"] for s in timed) / 3600 if timed else np.nan,
                         "timed_epochs": sum(segment_epochs(s) for s in timed),
                         "eval_hours": evaluation["seconds"] / 3600 if "seconds" in evaluation else np.nan,
                         "device": last.get("device", ""), "threads": last.get("torch_threads", np.nan),
                         "state": _state(epochs, planned, evaluated, last)})
    return pd.DataFrame(rows)


def study_losses(study_dir: str | Path, schemes: tuple[str, ...] = PAPER_SCHEMES,
                 seeds: tuple[int, ...] = STUDY_SEEDS) -> pd.DataFrame:
    """The training loss of every finished epoch of every started run, long
    format: ``scheme``, ``seed``, ``epoch`` (1-based), ``node_type``,
    ``loss`` (the epoch's mean batch loss of that node type, from the run's
    ``train_log.json``; empty while no run has finished an epoch). The loss is
    the scheme's own weighted objective (location weights scale it, zeroed
    stationary vehicles drop out of it), so its level is comparable between
    the seeds of one scheme, not between schemes."""
    rows = []
    for scheme in schemes:
        for seed in seeds:
            log = train_log(run_folder(study_dir, scheme, seed))
            for epoch, losses in enumerate(log.get("epoch_losses", []), start=1):
                rows.extend({"scheme": scheme, "seed": seed, "epoch": epoch, "node_type": node_type,
                             "loss": float(loss)} for node_type, loss in losses.items())
    return pd.DataFrame(rows, columns=["scheme", "seed", "epoch", "node_type", "loss"])


def _state(epochs: int, planned: float, evaluated: bool, last_segment: dict) -> str:
    """The run's state in words; ``last_segment`` of its training log tells
    whether its newest checkpoint is a partial one, within the next epoch."""
    if evaluated:
        return "evaluated"
    within = ""
    if "stop_batch" in last_segment:
        total = last_segment.get("epoch_batches")
        done = last_segment["stop_batch"]
        share = f"{100 * done / total:.0f} %" if total else f"{done} batches"
        within = f", {share} of epoch {epochs + 1}"
    if epochs == 0 and not within:
        return "not started"
    if np.isfinite(planned) and epochs >= planned:
        return "trained, not yet evaluated"
    return f"training: {epochs} of {planned:g} epochs{within}"


def study_complete(status: pd.DataFrame) -> bool:
    """Whether every planned run of the study is evaluated."""
    return bool(len(status)) and bool(status["evaluated"].all())


def study_progress(status: pd.DataFrame, study_dir: str) -> str:
    """A few sentences: how many runs are evaluated and epochs trained, the
    hours the recorded epochs and evaluations took, and, where both are
    recorded, the hours of one process the rest would take at the median run's
    pace (robust to runs trained on slower code or machines; the epochs still
    to train counted whole, a partly trained one included)."""
    done = int(status["evaluated"].sum())
    per_run = _planned_epochs(status)
    if per_run is None:
        return f"The study in `{study_dir}`: none of its {len(status)} runs has started."
    trained, planned = int(status["epochs"].sum()), len(status) * per_run
    text = (f"The study in `{study_dir}`: {done} of {len(status)} runs evaluated, {trained} of {planned} "
            "epochs trained.")
    hours = status["train_hours"].sum(min_count=1)
    timed = float(status["timed_epochs"].sum())
    if timed:
        text += (f" The {timed:.{0 if timed.is_integer() else 1}f} epochs whose time was recorded took {hours:.1f} h, "
                 f"{60 * hours / timed:.0f} min each.")
    evaluations = status["eval_hours"].dropna()
    if len(evaluations):
        text += (f" {len(evaluations)} evaluation(s) took {evaluations.sum():.1f} h, "
                 f"{60 * evaluations.mean():.0f} min each.")
    left_epochs, left_evaluations = planned - trained, len(status) - done
    if timed and len(evaluations) and (left_epochs or left_evaluations):
        paced = status[status["timed_epochs"] > 0]
        epoch_hours = float((paced["train_hours"] / paced["timed_epochs"]).median())
        rest = left_epochs * epoch_hours + left_evaluations * float(evaluations.median())
        text += (f" At the median run's pace ({60 * epoch_hours:.0f} min per epoch, "
                 f"{60 * evaluations.median():.0f} min per evaluation) the rest ({left_epochs} epochs, "
                 f"{left_evaluations} evaluations) takes about {rest:.1f} h of one process.")
    return text


def study_summary(status: pd.DataFrame, study_dir: str) -> str:
    """One paragraph (markdown): how far the study is (``study_progress``) and
    that the tables that follow it are its evaluated runs'."""
    return (study_progress(status, study_dir) + " Every table and figure below is the study's, on its evaluated "
            "runs; this build's own short runs are on the page *Quick runs: a training demonstration*.")


def study_versus_constant_velocity(study_dir: str | Path, status: pd.DataFrame,
                                   horizon_s: float = 3.0) -> pd.DataFrame:
    """``report.constant_velocity.versus_constant_velocity`` of every
    evaluated run of the study, one row per run and node type (none while no
    run is evaluated): the first acceptance of the study is that its baseline
    beats constant velocity on each seed."""
    results = evaluated_results(study_dir, status)
    if results.empty:
        return pd.DataFrame(columns=list(CV_COLUMNS))
    return versus_constant_velocity(results, horizon_s)


def evaluated_results(study_dir: str | Path, status: pd.DataFrame) -> pd.DataFrame:
    """The per-example result tables (``schema.results``) of every evaluated
    run of the study, concatenated (an empty frame while none is): what the
    study says so far, before every run is in."""
    evaluated = status[status["evaluated"]]
    if evaluated.empty:
        return pd.DataFrame()
    tables = [read_results(run_folder(study_dir, row.scheme, row.seed) / RESULT_FILE) for row in evaluated.itertuples()]
    return pd.concat(tables, ignore_index=True)


EPOCH_RECORD = "interim_epochs.csv"  # riskpred interim --epochs all --out, where a run kept its epoch files


def study_epoch_records(study_dir: str | Path, status: pd.DataFrame) -> pd.DataFrame:
    """The epoch records (``EPOCH_RECORD``) of every evaluated run that has
    one, concatenated in the study's order: per kept epoch and node type the
    most-likely and constant-velocity FDE on the batches the record covers
    (an empty frame while no run has one)."""
    tables = [pd.read_csv(folder / EPOCH_RECORD) for folder in
              (run_folder(study_dir, row.scheme, row.seed) for row in status[status["evaluated"]].itertuples())
              if (folder / EPOCH_RECORD).is_file()]
    return pd.concat(tables, ignore_index=True) if tables else pd.DataFrame()


def study_heatmaps(study_dir: str | Path, status: pd.DataFrame) -> dict:
    """The location-risk heatmaps (``risk.load_heatmaps``: map name ->
    ``RiskHeatmap``) the study's evaluated runs weighted their examples with,
    for Fig. 1c on the study: one set, since every run trains on the same
    split (ValueError naming the first run whose heatmaps differ from the
    first evaluated run's); empty while no run is evaluated."""
    shared, first = {}, None
    for row in status[status["evaluated"]].itertuples():
        path = run_folder(study_dir, row.scheme, row.seed) / "heatmaps.npz"
        heatmaps = load_heatmaps(path)
        if first is None:
            shared, first = heatmaps, path
        elif not _same_heatmaps(shared, heatmaps):
            raise ValueError(f"{path}: other heatmaps than {first}; expected every run of the study to weight "
                             "with the heatmaps of one training split")
    return shared


def _same_heatmaps(a: dict, b: dict) -> bool:
    """Whether two heatmap sets have the same maps, grids and weights."""
    return a.keys() == b.keys() and all(
        a[name].grid.to_dict() == b[name].grid.to_dict() and np.array_equal(a[name].weights, b[name].weights)
        for name in a)


def _planned_epochs(status: pd.DataFrame) -> int | None:
    """The study's epochs per run: those of its started runs (they agree); None before any run started."""
    planned = status["planned"].dropna().unique()
    if len(planned) > 1:
        raise ValueError(f"the study's runs plan different epochs: {sorted(planned)}; expected one schedule")
    return int(planned[0]) if len(planned) else None
