"""``riskpred book``: execute every notebook of the book under a profile."""
from __future__ import annotations

import argparse
from pathlib import Path

from riskpred.book import runner as book
from riskpred.runtime.numerics import pin_portable_numerics


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "book", help="execute the book's notebooks with papermill into book/notebooks",
        description=book.__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--profile", default="quick",
                        help="parameter profile: %(default)s; one of notebooks/profiles/*.yaml")
    parser.add_argument("--dataroot", default=None, help="a nuScenes-format dataroot (overrides the profile's)")
    parser.add_argument("--version", dest="data_version", default=None,
                        help="the dataset version folder, e.g. v1.0-mini, v1.0-test or a custom export's")
    parser.add_argument("--train-split", default=None,
                        help="split that trains and gives the heatmaps (default: the version's, e.g. train)")
    parser.add_argument("--test-split", default=None,
                        help="split that is evaluated (default: the version's, e.g. val, or a custom test split)")
    parser.add_argument("--out", default=None, help="folder for the executed notebooks (default book/notebooks)")
    parser.add_argument("--force", action="store_true", help="re-execute notebooks even if unchanged")
    parser.add_argument("--reference", action="store_true",
                        help="write the executed notebooks as committed references (tests/nbval_reference): "
                             "without the run's paths, times and state file, executed with the CPU numerics "
                             "that make them hold on any AVX2 or AVX-512 machine (riskpred.runtime.numerics)")
    parser.add_argument("--jobs", type=int, default=1,
                        help="notebooks executed at once, each once those it reads have finished (default 1)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    profile = book.load_profile(args.profile)
    extra = book.environment_defaults()
    if args.dataroot:  # as the shell gave it (relative to the working directory); notebooks run elsewhere
        extra["dataroot"] = str(Path(args.dataroot).resolve())
    if args.data_version:
        extra["version"] = args.data_version
    for name in ("train_split", "test_split"):
        if getattr(args, name):
            extra[name] = getattr(args, name)
    out_dir = book.resolve_out_dir(args.out)
    if args.reference:  # the references are compared on other CPUs: their kernels inherit these
        pin_portable_numerics()
    try:
        book.preflight({**profile.parameters, **extra})
        summary = book.execute_book(profile, out_dir=out_dir, force=args.force, extra_parameters=extra,
                                    jobs=args.jobs)
    except book.NotebookFailed as failure:
        print(f"riskpred book: {failure}")
        return 1
    except (ValueError, FileNotFoundError) as error:
        print(f"riskpred book: {error}")
        return 2
    if args.reference:
        book.strip_run_records(out_dir)
    ran = sum(1 for _, status, _ in summary if status == "ran")
    print(f"riskpred book: profile {profile.name}: {ran} executed, {len(summary) - ran} unchanged, into {out_dir}")
    return 0
