"""``riskpred evaluate``: per-agent most-likely errors of a checkpoint on an ETH/UCY test split."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from riskpred.commands import add_device_arguments, apply_threads, check_device, dataclass_defaults


def register(subparsers) -> None:
    from riskpred.data.eth_ucy import SPLITS
    from riskpred.experiments.config import ETH_UCY_MODES, EthUcyEvalConfig

    default = dataclass_defaults(EthUcyEvalConfig)

    parser = subparsers.add_parser(
        "evaluate", help="evaluate a checkpoint on an ETH/UCY test split (the original's protocol)",
        description="Predict 12 steps (4.8 s) for every agent of the test split with >= 7 history and 12 future "
                    "steps, and write DIR/per_example.csv (scene, [file,] t, node, ade, fde, pred_x_last, "
                    "pred_y_last, history_steps [, ade_best, fde_best, kde_nll]) "
                    "and DIR/metrics.json (means, agent count, "
                    "mode, checkpoint, timing). univ's test split has two files: its key is (file, t, node).")
    parser.add_argument("--checkpoint", required=True, help="checkpoint directory (riskpred train / import-weights)")
    parser.add_argument("--eth-ucy", required=True, choices=SPLITS, metavar="SCENE",
                        help=f"test split: one of {', '.join(SPLITS)}")
    parser.add_argument("--mode", default=default["mode"], choices=ETH_UCY_MODES,
                        help="most-likely mode: full_dist_mode (the original's pedestrian 'most likely') "
                             "or most_likely_z (its nuScenes one)")
    parser.add_argument("--eth-ucy-root", default=None,
                        help="ETH/UCY folder (default: eth_ucy/ of the fetched public data)")
    parser.add_argument("--best-of", type=int, default=default["best_of"],
                        help="also best-of-N ADE/FDE (the original: 20)")
    parser.add_argument("--kde-samples", type=int, default=default["kde_samples"],
                        help="also KDE NLL from N samples (the original: 2000)")
    parser.add_argument("--batch-size", type=int, default=default["batch_size"])
    parser.add_argument("--seed", type=int, default=default["seed"])
    add_device_arguments(parser)
    parser.add_argument("--out", required=True, help="output folder")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from riskpred.experiments.config import EthUcyEvalConfig
    from riskpred.experiments.eth_ucy_eval import require_eth_ucy_model, summary, timed_evaluation
    from riskpred.runtime.paths import atomic_write_json
    from riskpred.schema.results import write_csv
    from riskpred.training.checkpoints import load_model

    check_device(args.device)
    apply_threads(args.threads)
    checkpoint = Path(args.checkpoint)
    model, checkpoint_file = load_model(checkpoint, device=args.device)
    require_eth_ucy_model(model, f"--checkpoint {checkpoint}")
    cfg = EthUcyEvalConfig(mode=args.mode, batch_size=args.batch_size, best_of=args.best_of,
                           kde_samples=args.kde_samples, seed=args.seed, device=args.device)
    table, seconds = timed_evaluation(model, args.eth_ucy, cfg, args.eth_ucy_root)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_csv(table, out / "per_example.csv")
    metrics = {**summary(table, args.mode), "scene": args.eth_ucy, "checkpoint": str(checkpoint_file),
               "seconds": seconds, "best_of": args.best_of, "kde_samples": args.kde_samples,
               "min_history": cfg.min_history, "min_future": cfg.min_future, "horizon": cfg.horizon}
    atomic_write_json(out / "metrics.json", metrics)
    print(json.dumps({k: metrics[k] for k in ("scene", "mode", "agents", "ade", "fde", "seconds")}))
    return 0
