"""``riskpred export-challenge``: a trained run's predictions (or the
constant-velocity baseline's) for a nuScenes prediction-challenge split, in
the devkit's submission format (``riskpred.experiments.challenge``).

Each record is one (instance, sample) pair of the split with K <= 25
trajectories of 12 global-frame positions (metres, 2 Hz, 0.5 .. 6 s ahead) and
their probabilities: the modes of the K most probable latent values' GMMs,
p(z|x) from the prior. The paper's model is trained for 6 steps (3 s); the
decoder is rolled out to 12 steps (6 s), beyond the trained horizon. Prints
how many of the split's pairs were exported (and why the others were not),
then one JSON line.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from riskpred.commands import add_device_arguments, apply_threads, check_device


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "export-challenge", help="export a run's predictions in the nuScenes prediction-challenge format",
        description="Predict every (instance, sample) pair of a prediction-challenge split "
                    "(<dataroot>/maps/prediction/prediction_scenes.json) that riskpred builds an example for "
                    "(a VEHICLE agent of the scene arrays with enough history), and write FILE.json: a JSON list "
                    "of {instance, sample, prediction [K][12][2], probabilities [K]} (the devkit's "
                    "Prediction.serialize()), positions in the global frame (m) at 2 Hz for 6 s. The K modes "
                    "are the modes of the GMMs of the K most probable latent values, probability p(z|x). "
                    "The paper's model is trained for 6 steps (3 s): its decoder is rolled out to 12 steps "
                    "(6 s), beyond the trained horizon. Refuses a split none of whose pairs riskpred can build.")
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--checkpoint", metavar="RUN",
                        help="run folder (riskpred train) or folder of epoch files (import-weights)")
    source.add_argument("--constant-velocity", action="store_true",
                        help="export the constant-velocity baseline instead (one mode, probability 1)")
    parser.add_argument("--dataroot", required=True, help="nuScenes-format dataroot (e.g. cache/sample_city)")
    parser.add_argument("--version", required=True, help="version folder, e.g. v1.0-trainval or v1.0-sumo")
    parser.add_argument("--split", required=True,
                        help="challenge split: mini_train, mini_val, train, train_val or val (official versions); "
                             "a split of <version>/splits.json (custom versions: train, val, test)")
    parser.add_argument("--out", required=True, metavar="FILE.json", help="predictions file to write")
    parser.add_argument("--epoch", type=int, default=0, help="checkpoint epoch (default 0: the newest)")
    parser.add_argument("--modes", type=int, default=None, metavar="K",
                        help="trajectories per agent, 1 .. 25 (default 10, the largest k the devkit's config reports; "
                             "--constant-velocity: 1)")
    parser.add_argument("--batch-size", type=int, default=256)
    add_device_arguments(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from riskpred.experiments import challenge
    from riskpred.runtime.paths import atomic_write_json

    check_device(args.device)
    apply_threads(args.threads)
    if args.epoch < 0:
        raise ValueError(f"--epoch: expected >= 0 (0: the newest), got {args.epoch}")
    if args.constant_velocity and args.modes not in (None, 1):
        raise ValueError(f"--modes {args.modes}: the constant-velocity baseline has one mode")
    result = challenge.export(args.dataroot, args.version, args.split, checkpoint=args.checkpoint, epoch=args.epoch,
                              modes=challenge.DEFAULT_MODES if args.modes is None else args.modes,
                              batch_size=args.batch_size, device=args.device)
    if result.trained_steps is not None:
        dt = 1.0 / challenge.CHALLENGE_HZ
        print(f"the model is trained for {result.trained_steps} steps ({result.trained_steps * dt:g} s); its "
              f"decoder is rolled out to {challenge.CHALLENGE_STEPS} ({challenge.CHALLENGE_STEPS * dt:g} s), "
              "beyond the trained horizon")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out, result.records, compact=True)
    left_out = ", ".join(f"{n} {reason}" for reason, n in result.left_out.items()) or "none"
    print(f"exported {len(result.records)} of the {result.pairs} (instance, sample) pairs of challenge split "
          f"{args.split} ({result.modes} mode(s) each); left out: {left_out}")
    print(json.dumps({"out": str(out), "split": args.split, "pairs": result.pairs, "exported": len(result.records),
                      "left_out": result.left_out, "modes": result.modes, "steps": challenge.CHALLENGE_STEPS,
                      "source": result.source}))
    return 0
