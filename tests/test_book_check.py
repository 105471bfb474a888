"""riskpred.book.check and riskpred.book.sphinx: the rules a built page is held to, and one script per page."""
from __future__ import annotations

import pytest

from riskpred.book.check import ANSWER_PAGE, BookRules, PageReport, book_pages, figure_text_pt, find_chromium
from riskpred.book.sphinx import drop_repeated_scripts
from riskpred.report.figure_style import FIGURE_DPI, MIN_FONT_PT, TEXT_WIDTH_IN


def _report(page="notebooks/01_data_analysis.html", **changes):
    values = dict(page=page, column_px=752.0, wide_tables=[], wide_figures=[], smallest_figure_text_pt=10.0,
                  uncaptioned_figures=0, overflowing_outputs=3, console_errors=[], answer_top_px=None)
    return PageReport(**{**values, **changes})


def test_a_figure_of_the_books_width_shown_at_the_column_keeps_its_text_size():
    natural = TEXT_WIDTH_IN * FIGURE_DPI  # px of a figure_style figure
    assert figure_text_pt(natural, natural) == pytest.approx(MIN_FONT_PT * FIGURE_DPI / 96)
    assert figure_text_pt(natural, 672) >= MIN_FONT_PT  # as the book shows it at 1280 px
    assert figure_text_pt(17 * FIGURE_DPI, 672) < 4  # a 17 in figure shown in the same column


def test_each_rule_a_page_breaks_is_named_once():
    rules = BookRules()
    assert _report().failures(rules) == []  # overflowing printed lines are measured, not a rule
    broken = _report(wide_tables=[[900, "scheme seed"]], wide_figures=[[800, ""]], smallest_figure_text_pt=4.5,
                     uncaptioned_figures=2, console_errors=["Identifier 'X' has already been declared"])
    assert len(broken.failures(rules)) == 5
    assert "tables wider than the column, e.g. 'scheme seed'" in broken.failures(rules)[0]
    answer = f"notebooks/{ANSWER_PAGE}"
    assert _report(answer, answer_top_px=900.0).failures(rules) == []
    assert _report(answer, answer_top_px=10_100.0).failures(rules) == [
        "answer table at 10100 px, expected within 1500 px"]
    assert _report(answer).failures(rules) == ["answer table none, expected within 1500 px"]


def test_pages_are_the_readers_and_a_missing_browser_is_one_line(tmp_path):
    for name in ("intro.html", "genindex.html", "search.html", "_static/x.html", "notebooks/04_results.html"):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text("<html></html>")
    assert [p.relative_to(tmp_path).as_posix() for p in book_pages(tmp_path)] == [
        "intro.html", "notebooks/04_results.html"]
    with pytest.raises(ValueError, match="no Chromium binary found"):
        find_chromium(str(tmp_path / "no-browser"))


class _Script:  # the attributes of Sphinx's _JavaScript that the extension reads
    def __init__(self, filename, priority=500, **attributes):
        self.filename, self.priority, self.attributes = filename, priority, attributes


def test_an_inline_script_written_twice_is_kept_once_in_its_place():
    config = 'const THEBE_JS_URL = "x"'
    scripts = [_Script("_static/a.js"), _Script(None, body=config), _Script("_static/b.js"), _Script("", body=config),
               _Script(None, body="other")]
    context = {"script_files": scripts}
    drop_repeated_scripts(None, "intro", "page.html", context, None)
    assert context["script_files"] == [scripts[0], scripts[1], scripts[2], scripts[4]]
    assert len(scripts) == 5  # the builder's own list is left as it is
