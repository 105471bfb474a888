"""Scoring a prediction-challenge file with nuscenes-devkit 1.2.0's own code.

``nuscenes.eval.prediction.compute_metrics.compute_metrics`` scores the
records against ``PredictHelper.get_future_for_agent`` (global frame, metres)
with the metrics of a devkit config (``predict_2020_icra.json``: MinADEK,
MinFDEK, MissRateTopK_2 at k = 1, 5, 10, OffRoadRate); no metric is
re-implemented here. A record with fewer modes than k is scored at its own
mode count (the devkit's ``desired_number_of_modes``).

The devkit's OffRoadRate loads a ``NuScenesMap`` for each of the four nuScenes
locations and rasterises its drivable area with ``get_map_mask``: on a
dataroot without those four map files, or with predictions on other maps (the
sample city), it cannot run. The config is then built without it (through the
devkit's ``PredictionConfig.deserialize``), the reason is recorded, and
riskpred's own road-violation rate is reported instead, labelled as
riskpred's: ``riskpred.metrics.road_violation_rate`` of the K modes' 12 points
on the road channel of ``riskpred.data.maps.rasterise_scene`` (max of lane,
road_segment and drivable_area; ``DataConfig.map_resolution`` px/m), a point
off the road making its mode a violation. Unlike the devkit's metric it tests
the 12 predicted points only (no spline between them).
"""
from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from riskpred.data.nuscenes import NUSCENES_LOCATIONS
from riskpred.runtime.notices import describe

FIELDS = ("instance", "sample", "prediction", "probabilities")
DEFAULT_CONFIG = "predict_2020_icra.json"  # the devkit's challenge config
ROAD_MARGIN_M = 10.0  # raster margin around the predictions of a map


def read_predictions(path: str | Path) -> list[dict]:
    """The records of a predictions file, each checked by the devkit's
    ``Prediction.deserialize`` and for finite numeric [K, T, 2] positions; a
    bad file, record or field is one ValueError line naming them."""
    from nuscenes.eval.prediction.data_classes import Prediction

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: predictions file not found")
    try:
        records = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise ValueError(f"{path}: not a readable JSON file ({describe(error)})") from None
    if not isinstance(records, list):
        raise ValueError(f"{path}: expected a JSON list of {{instance, sample, prediction, probabilities}} records, "
                         f"found a JSON {type(records).__name__}")
    if not records:
        raise ValueError(f"{path}: holds no prediction record")
    seen: dict[tuple[str, str], int] = {}
    for i, record in enumerate(records):
        if not isinstance(record, dict):
            raise ValueError(f"{path}: record {i}: expected a JSON object, found {type(record).__name__}")
        missing = [name for name in FIELDS if name not in record]
        if missing:
            raise ValueError(f"{path}: record {i}: field {missing[0]!r} missing (expected {', '.join(FIELDS)})")
        try:
            prediction = Prediction.deserialize(record)
        except ValueError as error:  # the devkit's checks, and numpy's for ragged lists
            text = " ".join(str(error).replace("Error: ", "").split())
            raise ValueError(f"{path}: record {i}: {text}") from None
        for name, value in (("prediction", prediction.prediction), ("probabilities", prediction.probabilities)):
            if not np.issubdtype(value.dtype, np.number) or not np.isfinite(value).all():
                raise ValueError(f"{path}: record {i}: field {name!r} must hold finite numbers")
        if prediction.prediction.shape[-1] != 2:
            raise ValueError(f"{path}: record {i}: field 'prediction' must be [K, T, 2] (x, y), "
                             f"got {list(prediction.prediction.shape)}")
        key = (record["instance"], record["sample"])
        if key in seen:
            raise ValueError(f"{path}: record {i} repeats the (instance, sample) pair of record {seen[key]}")
        seen[key] = i
    return records


def check_tokens(records: Sequence[dict], helper, path: str | Path) -> None:
    """Refuse (one ValueError line naming the file, record and field) records
    whose sample token is not in the dataroot, or whose instance has no
    annotation at that sample (``helper``: the dataroot's PredictHelper)."""
    samples = {sample["token"] for sample in helper.data.sample}
    for i, record in enumerate(records):
        instance, sample = record["instance"], record["sample"]
        if sample not in samples:
            raise ValueError(f"{path}: record {i}: field 'sample': unknown sample token {sample!r} "
                             f"in {helper.data.dataroot}/{helper.data.version}")
        if (sample, instance) not in helper.inst_sample_to_ann:
            raise ValueError(f"{path}: record {i}: field 'instance': instance {instance!r} has no annotation "
                             f"at sample {sample!r}")


def check_horizon(records: Sequence[dict], helper, config, path: str | Path) -> None:
    """Refuse (one ValueError line) records the devkit's metrics of ``config``
    cannot score: other than seconds x frequency positions per mode, or an
    agent without that much ground truth (not a challenge agent)."""
    steps, seconds = int(config.seconds * config.frequency), config.seconds
    for i, record in enumerate(records):
        instance, sample = record["instance"], record["sample"]
        shape = np.shape(record["prediction"])
        if shape[1] != steps:
            raise ValueError(f"{path}: record {i}: field 'prediction' has {shape[1]} positions per mode; the config "
                             f"scores {steps} ({seconds:g} s at {config.frequency:g} Hz)")
        truth = helper.get_future_for_agent(instance, sample, seconds, in_agent_frame=False)
        if len(truth) != steps:
            raise ValueError(f"{path}: record {i}: instance {instance!r} has {len(truth)} of the {steps} future "
                             f"positions of {seconds:g} s at sample {sample!r} (not a challenge agent)")


def config_content(name: str) -> tuple[dict, bool]:
    """The JSON of a devkit config (a name in nuscenes/eval/prediction/configs,
    or a path to a config file) and whether it is a devkit name."""
    import nuscenes.eval.prediction.config as devkit_config

    devkit_path = Path(devkit_config.__file__).parent / "configs" / name
    path = devkit_path if devkit_path.is_file() else Path(name)
    if not path.is_file():
        raise FileNotFoundError(f"--config {name}: neither a config of {devkit_path.parent} nor a file")
    try:
        content = json.loads(path.read_text())
        names = [metric["name"] for metric in content["metrics"]]
        float(content["seconds"])
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise ValueError(f"{path}: not a prediction config ({describe(error)}); expected "
                         "{seconds, metrics: [{name, ...}]}") from None
    if not names:
        raise ValueError(f"{path}: lists no metric")
    return content, path == devkit_path


def off_road_unavailable(helper, records: Sequence[dict]) -> str | None:
    """Why the devkit's OffRoadRate cannot score ``records`` on this dataroot
    (None when it can): it loads the map of every name in
    ``nuscenes.map_expansion.map_api.locations`` and knows the drivable area of
    the four nuScenes locations only."""
    from nuscenes.map_expansion import map_api

    folder = Path(helper.data.dataroot) / "maps" / "expansion"
    missing = [name for name in map_api.locations if not (folder / f"{name}.json").is_file()]
    used = sorted({helper.get_map_name_from_sample_token(record["sample"]) for record in records})
    foreign = [name for name in used if name not in NUSCENES_LOCATIONS]
    if not missing and not foreign:
        return None
    parts = []
    if missing:
        parts.append(f"{folder} lacks {len(missing)} of them ({', '.join(missing)})")
    if foreign:
        parts.append(f"the predictions lie on other maps ({', '.join(foreign)})")
    return (f"the devkit's OffRoadRate loads the maps of the nuScenes locations ({', '.join(NUSCENES_LOCATIONS)}) "
            f"and scores predictions on those only; {' and '.join(parts)}")


def prediction_config(helper, name: str, records: Sequence[dict]):
    """(PredictionConfig, OffRoadRate status) of config ``name``: the devkit's
    ``load_prediction_config`` (or ``PredictionConfig.deserialize`` of a file);
    without OffRoadRate where ``off_road_unavailable`` says why."""
    from nuscenes.eval.prediction.config import PredictionConfig, load_prediction_config

    content, is_devkit_name = config_content(name)
    status = {"requested": any(metric["name"] == "OffRoadRate" for metric in content["metrics"])}
    reason = off_road_unavailable(helper, records) if status["requested"] else None
    status["computed"] = status["requested"] and reason is None
    if reason is not None:
        status["reason"] = reason
        content = {**content, "metrics": [m for m in content["metrics"] if m["name"] != "OffRoadRate"]}
        if not content["metrics"]:
            raise ValueError(f"--config {name}: OffRoadRate is its only metric and cannot run here: {reason}")
        return PredictionConfig.deserialize(content, helper), status
    if is_devkit_name:
        return load_prediction_config(helper, name), status
    return PredictionConfig.deserialize(content, helper), status


def devkit_metrics(records: Sequence[dict], helper, config) -> tuple[dict, dict]:
    """(the devkit's ``compute_metrics`` result {metric: {aggregator: [values]}},
    its ``flatten_metrics`` {"MinADEK_5": value, ...})."""
    from nuscenes.eval.prediction.compute_metrics import compute_metrics
    from nuscenes.eval.prediction.metrics import flatten_metrics

    results = compute_metrics(list(records), helper, config)
    flat = flatten_metrics(results, config.metrics)
    return dict(results), {key: (value[0] if isinstance(value, list) and len(value) == 1 else value)
                           for key, value in flat.items()}


def riskpred_road_violation(records: Sequence[dict], helper, resolution: float | None = None) -> dict:
    """riskpred's road-violation rate of the records (see the module
    docstring): the mean over records of the share of its modes with a point
    off the road raster, overall and per map; ``resolution`` px/m
    (default ``DataConfig().map_resolution``)."""
    from riskpred.data.config import DataConfig
    from riskpred.data.maps import rasterise_scene
    from riskpred.data.nuscenes import load_map
    from riskpred.metrics import road_violation_rate

    resolution = resolution or DataConfig().map_resolution
    by_map: dict[str, list[int]] = defaultdict(list)
    for i, record in enumerate(records):
        by_map[helper.get_map_name_from_sample_token(record["sample"])].append(i)
    rates = np.zeros(len(records))
    per_map = {}
    for name, rows in sorted(by_map.items()):
        points = np.concatenate([np.asarray(records[i]["prediction"], np.float64).reshape(-1, 2) for i in rows])
        box_min = np.floor(points.min(axis=0) - ROAD_MARGIN_M)
        box_max = np.ceil(points.max(axis=0) + ROAD_MARGIN_M)
        vehicle, _ = rasterise_scene(load_map(helper.data.dataroot, name), box_min, box_max, resolution)
        road = vehicle[0].T > 0  # [rows = y, cols = x] from [X, Y]
        by_modes: dict[int, list[int]] = defaultdict(list)
        for i in rows:
            by_modes[len(records[i]["probabilities"])].append(i)
        origin = (float(box_min[0]), float(box_min[1]))
        for group in by_modes.values():
            modes = [np.asarray(records[i]["prediction"], np.float64) for i in group]  # B x [K, T, 2]
            samples = np.stack(modes, axis=1)  # [K, B, T, 2]
            rates[group] = road_violation_rate(samples, road, origin, 1.0 / resolution)
        per_map[name] = float(rates[rows].mean())
    return {"road_violation_rate": float(rates.mean()), "by_map": per_map, "records": len(records),
            "raster_px_per_m": resolution,
            "definition": "riskpred.metrics.road_violation_rate: mean over records of the share of their modes "
                          "with a predicted point off riskpred's road raster (lane | road_segment | drivable_area); "
                          "not the devkit's OffRoadRate"}


def score(records: Sequence[dict], dataroot: str | Path, version: str, config: str = DEFAULT_CONFIG,
          label: str = "predictions") -> dict:
    """The scores of ``records`` (checked first: tokens of the dataroot, the
    config's horizon) against the dataroot's annotations: ``metrics`` (the
    devkit's flattened metrics), ``devkit_results``, ``off_road_rate`` (whether
    the devkit's OffRoadRate ran, and why not), and where it did not,
    ``riskpred_road_violation`` in its place. ``label`` names the records in
    messages (e.g. their file)."""
    from nuscenes.prediction import PredictHelper

    from riskpred.data.nuscenes import open_nuscenes

    root = Path(dataroot).resolve()
    helper = PredictHelper(open_nuscenes(root, version))
    check_tokens(records, helper, label)
    prediction_cfg, off_road = prediction_config(helper, config, records)
    check_horizon(records, helper, prediction_cfg, label)
    results, metrics = devkit_metrics(records, helper, prediction_cfg)
    summary = {"predictions": str(label), "dataroot": str(root), "version": version, "config": config,
               "records": len(records), "seconds": prediction_cfg.seconds,
               "modes": max(len(r["probabilities"]) for r in records), "metrics": metrics,
               "devkit_results": results, "off_road_rate": off_road}
    if off_road["requested"] and not off_road["computed"]:
        summary["riskpred_road_violation"] = riskpred_road_violation(records, helper)
    return summary


def scores_table(summaries: dict[str, dict]) -> pd.DataFrame:
    """One row per scored export (name -> ``score`` result): the devkit's
    metrics, then OffRoadRate where it ran, else riskpred's road-violation
    rate in a column named as riskpred's."""
    rows = {}
    for name, summary in summaries.items():
        row = {"records": summary["records"], "modes": summary["modes"], **summary["metrics"]}
        if "riskpred_road_violation" in summary:
            row["riskpred road-violation rate (not the devkit's)"] = \
                summary["riskpred_road_violation"]["road_violation_rate"]
        rows[name] = row
    table = pd.DataFrame(rows).T
    return table.astype({"records": int, "modes": int})
