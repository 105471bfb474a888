"""``riskpred score-challenge``: score a prediction-challenge file (riskpred
export-challenge, or any submission in the devkit's format) with
nuscenes-devkit's own metrics (``riskpred.experiments.challenge_scoring``).

Prints each metric, whether the devkit's OffRoadRate was computed (and why
not, with riskpred's road-violation rate in its place), then one JSON line;
``--out`` also writes it all to a JSON file.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(subparsers) -> None:
    from riskpred.experiments.challenge_scoring import DEFAULT_CONFIG

    parser = subparsers.add_parser(
        "score-challenge", help="score a prediction-challenge file with the nuScenes devkit's metrics",
        description="Score FILE.json (a JSON list of {instance, sample, prediction [K][T][2], probabilities [K]}, "
                    "global frame) against the dataroot's annotations with nuscenes-devkit's compute_metrics and "
                    "the metrics of a devkit config (default predict_2020_icra.json: MinADEK, MinFDEK, "
                    "MissRateTopK_2 at k = 1, 5, 10, OffRoadRate). The devkit's OffRoadRate needs the maps of the "
                    "four nuScenes locations and predictions on them; where it cannot run (the sample city) it "
                    "is left out, the reason is printed and recorded, and riskpred's own road-violation rate "
                    "is reported instead, labelled as riskpred's. Bad input is refused in one line before "
                    "anything is written.")
    parser.add_argument("--predictions", required=True, metavar="FILE.json", help="predictions file to score")
    parser.add_argument("--dataroot", required=True, help="nuScenes-format dataroot the predictions are of")
    parser.add_argument("--version", required=True, help="version folder, e.g. v1.0-trainval or v1.0-sumo")
    parser.add_argument("--config", default=DEFAULT_CONFIG,
                        help=f"devkit config name (nuscenes/eval/prediction/configs) or a config file "
                             f"(default {DEFAULT_CONFIG})")
    parser.add_argument("--out", default=None, metavar="METRICS.json", help="also write the scores here")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from riskpred.experiments import challenge_scoring as scoring
    from riskpred.runtime.paths import atomic_write_json

    records = scoring.read_predictions(args.predictions)
    out = Path(args.out) if args.out else None
    if out is not None and out.exists() and not out.is_file():
        raise ValueError(f"--out {out}: exists and is not a file")
    summary = scoring.score(records, args.dataroot, args.version, args.config, label=args.predictions)
    for key, value in summary["metrics"].items():
        print(f"{key:24s} {value:.4f}")
    off_road = summary["off_road_rate"]
    if off_road["requested"] and not off_road["computed"]:
        print(f"OffRoadRate              not computed: {off_road['reason']}")
        print(f"riskpred road_violation_rate (riskpred's metric, not the devkit's OffRoadRate) "
              f"{summary['riskpred_road_violation']['road_violation_rate']:.4f}")
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_json(out, summary)
    short = {key: summary[key] for key in ("predictions", "records", "modes", "metrics")}
    short["off_road_rate_computed"] = off_road.get("computed", False)
    if "riskpred_road_violation" in summary:
        short["riskpred_road_violation_rate"] = summary["riskpred_road_violation"]["road_violation_rate"]
    print(json.dumps(short))
    return 0
