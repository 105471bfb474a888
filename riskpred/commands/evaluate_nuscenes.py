"""``riskpred evaluate-nuscenes``: a trained or imported checkpoint on a nuScenes-format test split,
evaluated as ``riskpred train`` evaluates the run it trained (the same per-example table)."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from riskpred.commands import add_node_types_argument, check_device, data_source, dataclass_defaults, node_types
from riskpred.runtime.numerics import pin_portable_numerics


def register(subparsers) -> None:
    from riskpred.experiments.config import MOST_LIKELY_MODES, SAMPLE_CITY_VERSION, ExperimentConfig
    from riskpred.training.import_weights import RELEASED_NUSCENES

    default = dataclass_defaults(ExperimentConfig)
    parser = subparsers.add_parser(
        "evaluate-nuscenes", help="evaluate a checkpoint on a nuScenes-format test split (as riskpred train does)",
        description="Load the newest epoch of --model (a folder of riskpred train or riskpred import-weights, e.g. "
                    "the paper's released nuScenes baseline) and evaluate it on the test split of a nuScenes-format "
                    "dataroot (the embedded sample city when --dataroot is not given) exactly as riskpred train "
                    "evaluates the model it trained: DIR/per_example.csv.gz, DIR/metrics.json (naming the "
                    "checkpoint), DIR/config.json and DIR/heatmaps.npz of the train split (the location slices).")
    parser.add_argument("--model", required=True, metavar="DIR", help="checkpoint folder (riskpred train / "
                                                                      "import-weights)")
    parser.add_argument("--scheme", default=default["scheme"], choices=tuple(RELEASED_NUSCENES),
                        help="the scheme the model was trained with: the name its rows carry")
    parser.add_argument("--dataroot", default=None, help="nuScenes-format dataroot (default: the sample city)")
    parser.add_argument("--version", default=SAMPLE_CITY_VERSION, help="version folder, e.g. v1.0-mini")
    parser.add_argument("--train-split", default=None, help="split whose scenes give the heatmaps "
                                                            "(default: the version's)")
    parser.add_argument("--test-split", default=None, help="split that is evaluated (default: the version's)")
    parser.add_argument("--seed", type=int, default=default["seed"], help="seed of the sampled predictions")
    parser.add_argument("--kde-samples", type=int, default=default["kde_samples"],
                        help="samples per example for KDE NLL and best-of-N")
    parser.add_argument("--eval-batch-size", type=int, default=default["eval_batch_size"])
    parser.add_argument("--eval-stride", type=int, default=default["eval_stride"],
                        help="evaluate the test examples of every k-th timestep (1: all)")
    parser.add_argument("--most-likely-mode", default=default["most_likely_mode"], choices=MOST_LIKELY_MODES)
    add_node_types_argument(parser, default["node_types"], "their most-likely errors are those of a whole "
                            "evaluation, the sampled ones come from other random draws")
    parser.add_argument("--device", default=default["device"], help="torch device: cpu, cuda, cuda:1 ...")
    parser.add_argument("--portable-numerics", action="store_true",
                        help="pin the CPU kernels to AVX2 (riskpred.runtime.numerics), as the study's runs evaluate")
    parser.add_argument("--out", required=True, help="output folder")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.portable_numerics:  # before torch computes anything in this process
        pin_portable_numerics()
    from riskpred.experiments.config import ExperimentConfig
    from riskpred.experiments.study import evaluate_checkpoint

    check_device(args.device)
    for name in ("kde_samples", "eval_batch_size", "eval_stride"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')}: expected >= 1, got {getattr(args, name)}")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out}: exists and is not a folder")
    cfg = ExperimentConfig(scheme=args.scheme, seed=args.seed, kde_samples=args.kde_samples,
                           eval_batch_size=args.eval_batch_size, eval_stride=args.eval_stride,
                           most_likely_mode=args.most_likely_mode, device=args.device,
                           node_types=node_types(args))
    metrics = evaluate_checkpoint(data_source(args), Path(args.model), cfg, out)
    fde3 = {nt: round(m["3s"]["fde_ml"], 3) for nt, m in metrics["by_node_type"].items() if "3s" in m}
    print(json.dumps({"out": str(out), "checkpoint": metrics["checkpoint"], "fde_ml_3s": fde3}))
    return 0
