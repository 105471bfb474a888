"""``riskpred check-book``: the built book in headless Chromium, page by page (``riskpred.book.check``)."""
from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "check-book", help="measure the built book in headless Chromium at 1280 px",
        description="Open every page of the built book (make book) in headless Chromium at 1280 px and print, "
                    "per page, the tables and figures wider than the text column, the smallest figure text "
                    "(pt), printed outputs that overflow their box and the console errors; for the results "
                    "chapter also where its answer table starts. Exits 1 when a page has a table or figure "
                    "wider than the column, a figure without number and caption, figure text below 9 pt or a "
                    "console error, or the answer table "
                    "starts below 1500 px. Needs the playwright package and Debian's chromium.")
    parser.add_argument("--html", default="book/_build/html", metavar="DIR", help="the built book's html folder")
    parser.add_argument("--browser", default=None, metavar="PATH", help="Chromium binary (default: chromium)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from riskpred.book.check import BookRules, check_pages
    from riskpred.report.markdown import markdown_table

    html = Path(args.html)
    if not html.is_dir():
        raise ValueError(f"--html {html}: no such folder; expected the built book (make book)")
    rules = BookRules()
    reports = check_pages(html, args.browser)
    rows = [[r.page, str(len(r.wide_tables)), str(len(r.wide_figures)),
             "-" if r.smallest_figure_text_pt == float("inf") else f"{r.smallest_figure_text_pt:.1f}",
             str(r.uncaptioned_figures),
             str(r.overflowing_outputs), str(len(r.console_errors)),
             "-" if r.answer_top_px is None else f"{r.answer_top_px:.0f}"] for r in reports]
    print("\n".join(markdown_table(["page", "wide tables", "wide figures", "smallest figure text (pt)",
                                    "uncaptioned figures", "overflowing outputs", "console errors",
                                    "answer table at (px)"], rows)))
    failed = [(r.page, f) for r in reports for f in r.failures(rules)]
    for page, failure in failed:
        print(f"{page}: {failure}")
    print(f"{len(reports)} pages, {len({p for p, _ in failed})} breaking the book's rules")
    return 1 if failed else 0
