"""``riskpred paper-tables``: the paper's Tables I-IV from its markdown text to the committed csv."""
from __future__ import annotations

import argparse


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "paper-tables", help="write the paper's Tables I-IV from its markdown text as csv",
        description="Parse Tables I-IV of the paper's markdown text (nuScenes v1.0-trainval, the printed values) "
                    "and write them, one row per value with its source, as the csv every chapter reads.")
    parser.add_argument("--paper", required=True, metavar="MARKDOWN", help="the paper's markdown text")
    parser.add_argument("--out", default=None, metavar="CSV",
                        help="where to write (default: the committed riskpred/report/paper_tables.csv)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from riskpred.report.paper_reference import PAPER_TABLES, write_paper_tables
    from riskpred.runtime import paths

    out = args.out or PAPER_TABLES
    rows = write_paper_tables(args.paper, out)
    print(f"wrote {len(rows)} values of Tables {', '.join(dict.fromkeys(rows['table']))} to {paths.portable(out)}")
    return 0
