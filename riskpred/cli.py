"""The ``riskpred`` command. Each sub-command lives in ``riskpred.commands.<name>``
and exposes ``register(subparsers)``, which adds its parser and sets
``func`` (called with the parsed arguments, returns an exit code)."""
from __future__ import annotations

import argparse
import importlib
import sys

from riskpred.runtime.allocator import request_huge_pages
from riskpred.training import provenance

request_huge_pages()  # before any command imports torch and allocates (riskpred/runtime/allocator.py)

# Order is the order shown by --help.
COMMAND_MODULES = (
    "sample_city",
    "fetch_data",
    "preprocess",
    "train",
    "import_weights",
    "evaluate",
    "interim",
    "study",
    "export_challenge",
    "score_challenge",
    "diagnose_latent",
    "eth_ucy",
    "results_index",
    "paper_tables",
    "evaluate_nuscenes",
    "check_book",
    "book",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="riskpred", description="Risk-aware trajectory prediction (Thuremella, Ince, Kunze) on Trajectron++.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMAND_MODULES:
        importlib.import_module(f"riskpred.commands.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    with provenance.recorded_command(sys.argv[1:] if argv is None else list(argv)):
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError, RuntimeError) as error:
        # Input problems are reported in one line, never as a deep traceback.
        print(f"riskpred {args.command}: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
