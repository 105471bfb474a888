"""``riskpred eth-ucy``: train and evaluate one ETH/UCY leave-one-out split
with the published Trajectron++ protocol (``riskpred.experiments.eth_ucy_run``).

Under ``torchrun --nproc_per_node=N`` the training is data-parallel
(``--batch-size`` is the global batch); rank 0 then evaluates alone."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from riskpred.commands import (
    add_device_arguments,
    add_tensorboard_argument,
    apply_threads,
    check_device,
    check_tensorboard,
    dataclass_defaults,
)


def register(subparsers) -> None:
    from riskpred.data.config import DERIVATIVE_MODES
    from riskpred.data.eth_ucy import SPLITS
    from riskpred.experiments.config import EthUcyRunConfig

    default = dataclass_defaults(EthUcyRunConfig)

    parser = subparsers.add_parser(
        "eth-ucy", help="train and evaluate one ETH/UCY split against the published Trajectron++ numbers",
        description="Train Trajectron++ (attention radius 3 m, dynamics integration, augmentation, batch 256, "
                    "lr 0.001) on SCENE's train folder, evaluate 12 steps (4.8 s) on its test folder under two "
                    "history rules (full 8-point history, and the original's min-history 1), and write "
                    "DIR/metrics.json (most-likely = full_dist_mode and best-of-20 ADE/FDE, KDE NLL, the "
                    "published numbers, the commit), DIR/config.json and DIR/per_agent_<rule>.csv. Rerunning "
                    "the same command resumes from the last checkpoint in DIR/checkpoints.")
    parser.add_argument("--scene", required=True, choices=SPLITS, help="held-out (test) scene")
    parser.add_argument("--epochs", type=int, default=default["epochs"])
    parser.add_argument("--seed", type=int, default=default["seed"])
    parser.add_argument("--batch-size", type=int, default=default["batch_size"])
    parser.add_argument("--learning-rate", type=float, default=default["learning_rate"])
    parser.add_argument("--derivative", default=default["derivative"], choices=DERIVATIVE_MODES,
                        help="velocity/acceleration by central differences (as published) or causal "
                             "backward differences (the later fix)")
    parser.add_argument("--no-augment", action="store_true", help="no rotation augmentation")
    parser.add_argument("--kde-samples", type=int, default=default["kde_samples"],
                        help="samples per agent for KDE NLL (0 with --best-of 0: most-likely errors only)")
    parser.add_argument("--best-of", type=int, default=default["best_of"],
                        help="best-of-N ADE/FDE from the first N samples")
    parser.add_argument("--separate-evaluation", action="store_true",
                        help="evaluate each history rule in its own pass (as runs whose config.json lacks "
                             "shared_evaluation were evaluated; same most-likely errors, other random draws, "
                             "~40%% more time)")
    parser.add_argument("--eth-ucy-root", default=None,
                        help="ETH/UCY folder (default: eth_ucy/ of the fetched public data)")
    add_device_arguments(parser)
    parser.add_argument("--checkpoint", default=None,
                        help="evaluate this checkpoint directory (riskpred train / import-weights, e.g. the "
                             "authors' released weights) the same way instead of training; one process only")
    add_tensorboard_argument(parser)
    parser.add_argument("--fresh", action="store_true", help="discard an earlier run in --out instead of resuming")
    parser.add_argument("--out", required=True, help="output folder")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import dataclasses

    from riskpred.experiments.config import EthUcyRunConfig
    from riskpred.experiments.eth_ucy_run import evaluate_checkpoint, run_eth_ucy
    from riskpred.schema.eth_ucy import METRIC_KEYS
    from riskpred.training import distributed

    check_device(args.device)
    apply_threads(args.threads)
    if args.checkpoint and args.tensorboard:
        raise ValueError("--tensorboard: logs a training, and --checkpoint trains nothing; pass one of them")
    check_tensorboard(args.tensorboard)
    cfg = EthUcyRunConfig(scene=args.scene, epochs=args.epochs, batch_size=args.batch_size,
                          learning_rate=args.learning_rate, seed=args.seed, augment=not args.no_augment,
                          derivative=args.derivative, best_of=args.best_of, kde_samples=args.kde_samples,
                          shared_evaluation=not args.separate_evaluation, device=args.device)
    if args.checkpoint:
        if distributed.launched_by_torchrun():
            raise ValueError("--checkpoint: evaluation runs in one process; launch it without torchrun")
        metrics = evaluate_checkpoint(cfg, args.checkpoint, args.out, args.eth_ucy_root)
    elif distributed.launched_by_torchrun():
        with distributed.process_group(args.device) as (info, device):
            if args.fresh and info.rank == 0 and Path(args.out).exists():
                import shutil

                shutil.rmtree(args.out)
            distributed.barrier()
            metrics = run_eth_ucy(dataclasses.replace(cfg, device=device), args.out, args.eth_ucy_root,
                                  tensorboard_dir=args.tensorboard)  # rank 0 writes it
    else:
        metrics = run_eth_ucy(cfg, args.out, args.eth_ucy_root, fresh=args.fresh, tensorboard_dir=args.tensorboard)
    if metrics:
        print(json.dumps({"scene": args.scene, "epochs": metrics["epochs"], "out": str(args.out),
                          **{k: round(metrics[k], 4) for k in METRIC_KEYS}}))
    return 0
