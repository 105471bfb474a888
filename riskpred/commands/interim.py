"""``riskpred interim``: how a run of ``riskpred train`` does so far against
constant velocity (``riskpred.experiments.interim``)."""
from __future__ import annotations

import argparse
import shlex
from pathlib import Path

from riskpred.commands import add_device_arguments, apply_threads, check_device
from riskpred.runtime.numerics import pin_portable_numerics

# the columns --out puts before the printed ones
INDEX = ("epoch", "batch_stride", "horizon_s")


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "interim", help="a run's newest epoch (or others) against constant velocity, on every k-th test batch",
        description="Evaluate the newest epoch file of a riskpred train run (finished or still training), or "
                    "the epochs named by --epochs, on "
                    "test batches 0, k, 2k, ... of each node type, with the evaluation settings of the command "
                    "that trained it, and print per node type the mean most-likely and constant-velocity FDE at "
                    "a horizon, their mean paired difference with its 95 %% bootstrap interval, and whether the "
                    "run beats constant velocity. Writes nothing.")
    parser.add_argument("run", help="run folder of riskpred train (its --out)")
    parser.add_argument("--batch-stride", type=int, default=10, help="evaluate every k-th test batch (default 10)")
    parser.add_argument("--horizon", type=float, default=3.0, help="horizon in seconds (default 3)")
    parser.add_argument("--epochs", nargs="+", default=None, metavar="N",
                        help="evaluate these epoch files of the run, or 'all' it keeps, one after the other "
                             "(default: the newest)")
    parser.add_argument("--out", default=None, metavar="CSV",
                        help="also write the rows of every evaluated epoch to CSV (columns: epoch, batch_stride, "
                             "horizon_s and those printed), whole once every epoch is evaluated")
    parser.add_argument("--portable-numerics", action="store_true",
                        help="cap torch, MKL and oneDNN at AVX2 (riskpred/runtime/numerics.py), as riskpred train "
                             "--portable-numerics evaluates: the batches' most-likely errors are then the ones "
                             "the run's full evaluation will commit")
    add_device_arguments(parser)
    parser.set_defaults(func=run)


def recorded_train_arguments(command: str) -> argparse.Namespace:
    """The parsed arguments of a recorded ``riskpred train ...`` command line,
    read by ``riskpred train``'s own parser."""
    from riskpred.commands import train

    argv = shlex.split(command)
    if argv[:2] != ["riskpred", "train"]:
        raise ValueError(f"expected a recorded 'riskpred train' command line, got {command!r}")
    parser = argparse.ArgumentParser(prog="riskpred")
    train.register(parser.add_subparsers())
    return parser.parse_args(argv[1:])


def run(args: argparse.Namespace) -> int:
    if args.portable_numerics:  # before torch computes anything in this process: each library reads its variable once
        pin_portable_numerics()

    from riskpred.commands.train import run_config
    from riskpred.experiments.data import load_experiment_data
    from riskpred.experiments.interim import interim_check, run_epoch

    check_device(args.device)
    apply_threads(args.threads)
    if args.out is not None and Path(args.out).is_dir():
        raise ValueError(f"--out: {args.out} is a folder; expected the path of a CSV file")
    files = [run_epoch(args.run, epoch) for epoch in chosen_epochs(args.run, args.epochs)]
    trained = recorded_train_arguments(files[-1].command)
    run = run_config(trained).on(args.device)
    cfg, data = run.experiment, load_experiment_data(run.source)
    batches = "every test batch" if args.batch_stride == 1 else f"test batches 0, {args.batch_stride}, ..."
    tables = []
    for file in files:
        rows = interim_check(args.run, file.epoch, cfg, data, args.batch_stride, args.horizon, progress=True)
        tables.append(rows.assign(epoch=file.epoch, batch_stride=args.batch_stride, horizon_s=args.horizon))
        print(f"{args.run}: epoch {file.epoch} of {cfg.epochs} ({file.path.name}), trained by: {file.command}")
        print(f"{batches}, most-likely ({cfg.most_likely_mode}) against constant velocity, "
              f"FDE @{args.horizon:g} s (m):")
        print(rows.drop(columns=["scheme", "seed"]).to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    if args.out is not None:
        import pandas as pd

        from riskpred.runtime import paths

        table = pd.concat(tables, ignore_index=True)
        table = table[[*INDEX, *[c for c in table.columns if c not in INDEX]]]
        paths.atomic_write_text(args.out, table.to_csv(index=False))
        print(f"riskpred interim: the rows are in {args.out}")
    return 0


def chosen_epochs(run: str, epochs: list[str] | None) -> list[int | None]:
    """``--epochs`` as epoch numbers: ``[None]`` (the newest) without it, every
    kept epoch for ``all``; a ValueError names a value that is neither."""
    from riskpred.experiments.interim import kept_epochs

    if epochs is None:
        return [None]
    if epochs == ["all"]:
        return kept_epochs(run) or [None]  # none kept: run_epoch says so
    try:
        chosen = [int(e) for e in epochs]
    except ValueError:
        raise ValueError(f"--epochs: expected epoch numbers or 'all', got {' '.join(epochs)}") from None
    if min(chosen) < 1:
        raise ValueError(f"--epochs: expected epochs >= 1, got {min(chosen)}")
    return chosen
