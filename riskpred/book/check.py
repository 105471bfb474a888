"""The built book as a reader sees it: every page in headless Chromium at 1280 px.

Per page: the tables and figures wider than the text column, figures
without a number and caption, the smallest figure text on the page (pt, from each image's displayed scale and the
package's figure style: ``report.figure_style``), printed outputs that
overflow their box, and the browser console's errors; on the results chapter
also how far down its answer table starts. ``riskpred check-book`` prints
the table and fails when a page breaks the book's rules (``BookRules``).
Needs the ``playwright`` Python package and a Chromium binary (Debian's
``chromium``), neither of which the book itself needs.
"""
from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

from riskpred.report.figure_style import FIGURE_DPI, MIN_FONT_PT

WINDOW = (1280, 900)  # px: the window the pages are read in
CSS_PX_PER_PT = 96 / 72
SKIPPED_PAGES = ("genindex.html", "search.html")
ANSWER_PAGE = "04_results.html"
ANSWER_HEADING = "The answer"

# measured in the page: the text column, what is wider than it, each figure's scale and the answer table's top
MEASURE = """(answerHeading) => {
  const article = document.querySelector('article.bd-article') || document.querySelector('main') || document.body;
  const column = article.getBoundingClientRect().width;
  const label = (el) => (el.innerText || el.getAttribute('alt') || '').trim().replace(/\\s+/g, ' ').slice(0, 70);
  const wideTables = [...article.querySelectorAll('table')]
    .filter(t => t.scrollWidth > column + 1).map(t => [t.scrollWidth, label(t)]);
  const figures = [...article.querySelectorAll('img')].filter(i => i.naturalWidth > 0)
    .map(i => [i.naturalWidth, i.getBoundingClientRect().width, label(i)]);
  const uncaptioned = [...article.querySelectorAll('img')].filter(i => !i.closest('figure')).length;
  const overflowing = [...article.querySelectorAll('.cell_output pre, .output pre')]
    .filter(p => p.scrollWidth > p.clientWidth + 1).length;
  let answerTop = null;
  const heading = [...article.querySelectorAll('h2')].find(h => h.textContent.trim().startsWith(answerHeading));
  if (heading) {
    const tables = [...article.querySelectorAll('table')]
      .filter(t => heading.compareDocumentPosition(t) & Node.DOCUMENT_POSITION_FOLLOWING);
    if (tables.length) answerTop = tables[0].getBoundingClientRect().top + window.scrollY;
  }
  return {column, wideTables, figures, uncaptioned, overflowing, answerTop};
}"""


@dataclass(frozen=True)
class BookRules:
    """What every page must meet (the book's presentation standard)."""

    min_figure_text_pt: float = MIN_FONT_PT  # pt on the page
    answer_within_px: float = 1500.0  # px from the top of the results chapter to its answer table


@dataclass
class PageReport:
    page: str
    column_px: float
    wide_tables: list  # [scroll width px, text]
    wide_figures: list  # [displayed width px, text]
    smallest_figure_text_pt: float  # inf without figures
    uncaptioned_figures: int  # images outside a numbered, captioned figure
    overflowing_outputs: int
    console_errors: list
    answer_top_px: float | None  # the results chapter: its answer table's top, None elsewhere

    def failures(self, rules: BookRules) -> list[str]:
        """What breaks ``rules`` on this page, one phrase each."""
        out = []
        if self.wide_tables:
            out.append(f"{len(self.wide_tables)} tables wider than the column, e.g. {self.wide_tables[0][1]!r}")
        if self.wide_figures:
            out.append(f"{len(self.wide_figures)} figures wider than the column")
        if self.uncaptioned_figures:
            out.append(f"{self.uncaptioned_figures} figures without a number and caption")
        if self.smallest_figure_text_pt < rules.min_figure_text_pt:
            out.append(f"figure text of {self.smallest_figure_text_pt:.1f} pt")
        if self.console_errors:
            out.append(f"console error {self.console_errors[0]!r}")
        late = self.answer_top_px is None or self.answer_top_px > rules.answer_within_px
        if Path(self.page).name == ANSWER_PAGE and late:
            where = "none" if self.answer_top_px is None else f"at {self.answer_top_px:.0f} px"
            out.append(f"answer table {where}, expected within {rules.answer_within_px:.0f} px")
        return out


def figure_text_pt(natural_px: float, shown_px: float) -> float:
    """The on-page size (pt) of a figure's smallest text (``MIN_FONT_PT`` at
    ``FIGURE_DPI``) once the image of ``natural_px`` is shown ``shown_px`` wide."""
    pixels = MIN_FONT_PT / 72 * FIGURE_DPI * shown_px / natural_px  # CSS px
    return pixels / CSS_PX_PER_PT


def book_pages(html_root: Path) -> list[Path]:
    """The reader's pages of a built book (not its index, search or assets)."""
    return sorted(p for p in Path(html_root).rglob("*.html")
                  if p.name not in SKIPPED_PAGES and not {"_static", "_sources"} & set(p.parts))


def find_chromium(browser: str | None) -> str:
    """The Chromium binary: ``browser`` or the first of Debian's names on the PATH."""
    found = browser or shutil.which("chromium") or shutil.which("chromium-browser")
    if not found or not Path(found).exists():
        raise ValueError(f"--browser {browser or 'chromium'}: no Chromium binary found; install Debian's "
                         "chromium (apt install chromium) or pass its path")
    return found


def check_pages(html_root: Path, browser: str | None = None) -> list[PageReport]:
    """A ``PageReport`` of every page of the built book in ``html_root``."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        raise ValueError("riskpred check-book needs the playwright package (pip install playwright); "
                         "its browser download is not needed, Chromium is") from None
    pages = book_pages(html_root)
    if not pages:
        raise ValueError(f"{html_root}: no built pages (*.html); expected jupyter-book's html folder (make book)")
    executable = find_chromium(browser)
    reports = []
    with sync_playwright() as driver:
        chromium = driver.chromium.launch(executable_path=executable, args=["--no-sandbox"])
        for path in pages:
            # a fresh context per page: a first visit, nothing kept from the page before
            context = chromium.new_context(viewport={"width": WINDOW[0], "height": WINDOW[1]})
            tab = context.new_page()
            errors: list[str] = []
            tab.on("console", lambda message, errors=errors: errors.append(message.text)
                   if message.type == "error" else None)
            tab.on("pageerror", lambda error, errors=errors: errors.append(str(error)))
            tab.goto(path.resolve().as_uri(), wait_until="networkidle")
            found = tab.evaluate(MEASURE, ANSWER_HEADING)
            context.close()
            column = found["column"]
            sizes = [figure_text_pt(natural, shown) for natural, shown, _ in found["figures"]]
            reports.append(PageReport(
                page=path.relative_to(html_root).as_posix(), column_px=column, wide_tables=found["wideTables"],
                wide_figures=[[shown, text] for _, shown, text in found["figures"] if shown > column + 1],
                smallest_figure_text_pt=min(sizes, default=float("inf")), uncaptioned_figures=found["uncaptioned"],
                overflowing_outputs=found["overflowing"], console_errors=errors,
                answer_top_px=found["answerTop"] if path.name == ANSWER_PAGE else None))
        chromium.close()
    return reports
