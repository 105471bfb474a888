"""``riskpred results-index``: regenerate results/README.md from the committed result files."""
from __future__ import annotations

import argparse

from riskpred.runtime import paths


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "results-index", help="write results/README.md from the committed metrics.json files",
        description="Describe every committed run (data, epochs, derivative, metrics, commit, the command that "
                    "reproduces it) in results/README.md, generated from its metrics.json and config.json.")
    parser.add_argument("--check", action="store_true", help="only check that the README is current (exit 1 if not)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from riskpred.experiments.results_index import render_readme

    target = paths.REPO_ROOT / "results" / "README.md"
    text = render_readme()
    if args.check:
        current = target.read_text() if target.is_file() else ""
        if current != text:
            print(f"{paths.portable(target)} is out of date: run `riskpred results-index`")
            return 1
        return 0
    paths.atomic_write(target, lambda handle: handle.write(text.encode()))
    print(f"wrote {paths.portable(target)}")
    return 0
