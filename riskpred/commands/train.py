"""``riskpred train``: train one weight scheme, evaluate it on the test split."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from riskpred.risk import WeightScheme


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "train", help="train Trajectron++ with a weight scheme and evaluate it at 1-4 s",
        description="Train on the train split of a nuScenes-format dataroot (the embedded sample city when "
                    "--dataroot is not given), evaluate on its test split, and write DIR/metrics.json "
                    "(loss per epoch; most-likely FDE, best-of-N and KDE NLL per horizon and agent type), "
                    "DIR/per_example.csv and DIR/config.json.")
    parser.add_argument("--dataroot", default=None, help="nuScenes-format dataroot (default: the sample city)")
    parser.add_argument("--version", default="v1.0-sumo", help="version folder, e.g. v1.0-mini")
    parser.add_argument("--scheme", default="baseline", choices=[s.value for s in WeightScheme])
    parser.add_argument("--epochs", type=int, default=12)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--kde-samples", type=int, default=2000, help="samples per test example for KDE NLL")
    parser.add_argument("--device", default="cpu", help="torch device: cpu, cuda, cuda:1 ...")
    parser.add_argument("--no-augment", action="store_true", help="no rotation augmentation")
    parser.add_argument("--no-frequency-multiplier", action="store_true",
                        help="do not repeat curvy vehicle tracks (Trajectron++ node_freq_mult_train)")
    parser.add_argument("--train-stride", type=int, default=1,
                        help="train on the examples of every k-th timestep (default 1: all)")
    parser.add_argument("--eval-stride", type=int, default=1,
                        help="evaluate the test examples of every k-th timestep (default 1: all)")
    parser.add_argument("--fresh", action="store_true", help="discard an earlier run in --out instead of resuming")
    parser.add_argument("--out", required=True, help="output folder")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from riskpred.experiment import ExperimentConfig, run_experiment

    if args.epochs < 1:
        raise ValueError(f"--epochs: expected >= 1, got {args.epochs}")
    cfg = ExperimentConfig(scheme=args.scheme, seed=args.seed, epochs=args.epochs, batch_size=args.batch_size,
                           kde_samples=args.kde_samples, device=args.device, augment=not args.no_augment,
                           frequency_multiplier=not args.no_frequency_multiplier, train_stride=args.train_stride,
                           eval_stride=args.eval_stride)
    metrics = run_experiment(args.dataroot, args.version, cfg, Path(args.out), fresh=args.fresh)
    fde3 = {nt: round(m["3s"]["fde_ml"], 3) for nt, m in metrics["by_node_type"].items() if "3s" in m}
    print(json.dumps({"out": str(args.out), "scheme": args.scheme, "fde_ml_3s": fde3}))
    return 0
