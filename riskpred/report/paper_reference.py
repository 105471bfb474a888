"""The paper's own Tables I-IV (nuScenes v1.0-trainval), committed as data.

These numbers are not computed in this build: they are the paper's printed
values, so that a results chapter can show them beside ours as a labelled
reference. ``PAPER_TABLES`` (``paper_tables.csv`` beside this module, one row per
printed value with its source) is what every reader gets; ``riskpred
paper-tables --paper MARKDOWN`` wrote it from the paper's markdown text, and
``tests/test_report_paper_reference.py`` parses that text again and checks the
file. Each table in the text is a heading line ``TABLE I`` .. ``TABLE IV``,
a caption, then a markdown table: a header row whose group headers carry the
horizon (``Vehicle FDE (m) @1s`` followed by blank cells for the rest of the
group), a separator row, a slice row (``all | stat | no-stat | $>14m/s$`` or
``all | L | M | H``, pedestrians ``all | L | H``) and one row per model
(``Baseline``, ``Location-Risk``, ``Non-Stationary``,
``Location-Risk+ Non-Stationary``), best values in bold.

The parsed tables have the shape of ``PaperTable.values``: index ``scheme``
(the scheme names of this code base, in the paper's order), columns
(``horizon_s`` float, ``slice``) with the slice names of
``riskpred.report.slices``.
"""
from __future__ import annotations

import html
import os
import re
from pathlib import Path

import numpy as np
import pandas as pd

from riskpred.report.slices import (
    PEDESTRIAN_LOCATION_SLICES,
    SPEED_SLICES,
    VEHICLE_LOCATION_SLICES,
    ordered_schemes,
)
from riskpred.report.tables import (
    SCHEME_LABELS,
    TABLE_SPECS,
    PaperTable,
    TableSpec,
    html_head,
    html_table,
    scheme_label,
)
from riskpred.runtime import paths

PAPER_SOURCE = "paper (nuScenes v1.0-trainval)"  # column label of the paper's values
OURS_SOURCE = "this build"  # column label of this build's values

_HEADING = re.compile(r"^\s*TABLE\s+([IVX]+)\s*$")
_HORIZON = re.compile(r"@\s*(\d+(?:\.\d+)?)\s*s\b")


PAPER_TABLES = Path(__file__).with_name("paper_tables.csv")
PAPER_CITATION = ("D. Thuremella, L. Ince, L. Kunze: Risk-aware Trajectory Prediction by Incorporating "
                  "Spatio-temporal Traffic Interaction Analysis")
_CSV_COLUMNS = ["table", "scheme", "horizon_s", "slice", "value", "source"]


def expected_slices(spec: TableSpec) -> tuple[str, ...]:
    """The slice names of one table, in the paper's order."""
    if spec.kind == "speed":
        return SPEED_SLICES
    return VEHICLE_LOCATION_SLICES if spec.node_type == "VEHICLE" else PEDESTRIAN_LOCATION_SLICES


def _normalise_label(label: str) -> str:
    """Case-, space- and dash/underscore-insensitive form of a model label."""
    return re.sub(r"\s+", "", label).lower().replace("-", "_")


_SCHEMES_BY_LABEL = {**{_normalise_label(k): k for k in SCHEME_LABELS},
                     **{_normalise_label(v): k for k, v in SCHEME_LABELS.items()}}


def _normalise_slice(cell: str) -> str:
    """``$>14m/s$`` -> ``>14m/s``: math delimiters, escapes and spaces dropped."""
    return re.sub(r"\s+", "", cell.replace("$", "").replace("\\", ""))


def _cells(line: str) -> list[str]:
    """The cells of one markdown table row, stripped (outer pipes dropped)."""
    text = line.strip()
    if text.startswith("|"):
        text = text[1:]
    if text.endswith("|"):
        text = text[:-1]
    return [c.strip() for c in text.split("|")]


def _number(cell: str) -> float:
    """A printed value, bold markers and math delimiters stripped; ValueError if not a number."""
    text = cell.replace("**", "").replace("$", "").replace("\u2212", "-").strip()
    value = float(text)  # raises ValueError for text that is not a number
    if not np.isfinite(value):
        raise ValueError(f"not a finite number: {cell!r}")
    return value


def _table_blocks(lines: list[str], path: Path) -> dict[str, tuple[int, list[tuple[int, str]]]]:
    """Heading key -> (heading line number, [(line number, row)] of the first markdown table after it)."""
    headings = [(i, m.group(1)) for i, line in enumerate(lines) if (m := _HEADING.match(line))]
    blocks: dict[str, tuple[int, list[tuple[int, str]]]] = {}
    for pos, (start, key) in enumerate(headings):
        if key in blocks:
            raise ValueError(f"{path}: TABLE {key} appears twice (lines {blocks[key][0] + 1} and {start + 1})")
        stop = headings[pos + 1][0] if pos + 1 < len(headings) else len(lines)
        first = next((i for i in range(start + 1, stop) if lines[i].lstrip().startswith("|")), None)
        rows = []
        if first is not None:
            i = first
            while i < stop and lines[i].lstrip().startswith("|"):
                rows.append((i + 1, lines[i]))
                i += 1
        blocks[key] = (start + 1, rows)
    return blocks


def _parse_table(spec: TableSpec, heading_line: int, rows: list[tuple[int, str]], path: Path) -> pd.DataFrame:
    where = f"{path}: TABLE {spec.key} (heading at line {heading_line})"
    if len(rows) < 4:
        raise ValueError(f"{where}: expected a markdown table of a header row, a separator, a slice row and "
                         f"model rows; found {len(rows)} table lines")
    (header_no, header), _, (slice_no, slice_line) = rows[0], rows[1], rows[2]
    groups = _cells(header)[1:]
    horizons: list[float] = []
    for j, cell in enumerate(groups):
        match = _HORIZON.search(cell)
        if match:
            horizons.append(float(match.group(1)))
        elif cell == "" and horizons:
            horizons.append(horizons[-1])  # a blank header cell continues the group to its left
        else:
            raise ValueError(f"{where}, header row (line {header_no}), column {j + 1}: expected a horizon "
                             f"'@<seconds>s' or a blank cell continuing one, got {cell!r}")
    slices = [_normalise_slice(c) for c in _cells(slice_line)[1:]]
    if len(slices) != len(horizons):
        raise ValueError(f"{where}, slice row (line {slice_no}): {len(slices)} cells under {len(horizons)} "
                         f"header columns")
    expected = expected_slices(spec)
    runs: list[tuple[float, list[str]]] = []  # (horizon, its slices) per group of header columns
    for h, s in zip(horizons, slices):
        if runs and runs[-1][0] == h:
            runs[-1][1].append(s)
        else:
            runs.append((h, [s]))
    for h, got in runs:
        if tuple(got) != expected:
            raise ValueError(f"{where}, slice row (line {slice_no}) @{h:g}s: expected slices {list(expected)}, "
                             f"got {got}")
    seen = [h for h, _ in runs]
    if len(set(seen)) != len(seen):
        raise ValueError(f"{where}, header row (line {header_no}): a horizon appears in two groups: {seen}")
    columns = pd.MultiIndex.from_tuples(list(zip(horizons, slices)), names=["horizon_s", "slice"])
    values: dict[str, list[float]] = {}
    for line_no, line in rows[3:]:
        cells = _cells(line)
        label = cells[0]
        scheme = _SCHEMES_BY_LABEL.get(_normalise_label(label))
        if scheme is None:
            raise ValueError(f"{where}, row {label!r} (line {line_no}): unknown model label; expected one of "
                             f"{list(SCHEME_LABELS.values())}")
        if scheme in values:
            raise ValueError(f"{where}, row {label!r} (line {line_no}): model {scheme!r} appears twice")
        if len(cells) - 1 != len(columns):
            raise ValueError(f"{where}, row {label!r} (line {line_no}): {len(cells) - 1} values, expected "
                             f"{len(columns)}")
        row = []
        for cell, (h, s) in zip(cells[1:], columns):
            try:
                row.append(_number(cell))
            except ValueError:
                raise ValueError(f"{where}, row {label!r} (line {line_no}), column @{h:g}s {s!r}: "
                                 f"expected a number, got {cell!r}") from None
        values[scheme] = row
    if "baseline" not in values:
        raise ValueError(f"{where}: no Baseline row; found {list(values)}")
    schemes = ordered_schemes(values)
    return pd.DataFrame([values[s] for s in schemes], index=pd.Index(schemes, name="scheme"), columns=columns,
                        dtype=np.float64)


def paper_tables(path: str | os.PathLike | None = None) -> dict[str, pd.DataFrame]:
    """Tables I-IV, keyed "I" .. "IV", each shaped like ``PaperTable.values``: from
    the committed ``PAPER_TABLES`` (default), a csv of that layout, or the paper's
    markdown text (a ``.md`` file)."""
    path = Path(path) if path is not None else PAPER_TABLES
    if not path.is_file():
        raise FileNotFoundError(f"{path}: not a file; expected the paper's tables (csv) or its markdown text")
    if path.suffix != ".md":
        return read_paper_tables(path)
    lines = path.read_text(encoding="utf-8").splitlines()
    blocks = _table_blocks(lines, path)
    out = {}
    for spec in TABLE_SPECS:
        if spec.key not in blocks:
            raise ValueError(f"{path}: no 'TABLE {spec.key}' heading line; found {sorted(blocks) or 'none'}")
        heading_line, rows = blocks[spec.key]
        out[spec.key] = _parse_table(spec, heading_line, rows, path)
    return out


def paper_table_rows(tables: dict[str, pd.DataFrame]) -> pd.DataFrame:
    """The long form of ``paper_tables``: one row per printed value (``_CSV_COLUMNS``)."""
    rows = []
    for spec in TABLE_SPECS:
        frame = tables[spec.key]
        for scheme, values in frame.iterrows():
            for (horizon, slice_name), value in values.items():
                rows.append({"table": spec.key, "scheme": scheme, "horizon_s": float(horizon), "slice": slice_name,
                             "value": float(value), "source": f"{PAPER_CITATION}, Table {spec.key}"})
    return pd.DataFrame(rows, columns=_CSV_COLUMNS)


def read_paper_tables(path: str | os.PathLike) -> dict[str, pd.DataFrame]:
    """``paper_tables`` from a csv that ``paper_table_rows`` wrote; a missing
    column, an unknown table, slice or horizon is a ValueError naming the file."""
    path = Path(path)
    rows = pd.read_csv(path)
    missing = [c for c in _CSV_COLUMNS if c not in rows.columns]
    if missing:
        raise ValueError(f"{path}: columns {missing} missing; expected {_CSV_COLUMNS}")
    out = {}
    for spec in TABLE_SPECS:
        part = rows[rows["table"] == spec.key]
        if part.empty:
            raise ValueError(f"{path}: no rows of table {spec.key}")
        bad = sorted(set(part["slice"]) - set(expected_slices(spec)))
        if bad:
            raise ValueError(f"{path}: table {spec.key} has slices {bad}; expected {list(expected_slices(spec))}")
        wide = part.pivot(index="scheme", columns=["horizon_s", "slice"], values="value")
        horizons = sorted(set(part["horizon_s"]))
        columns = pd.MultiIndex.from_tuples([(h, sl) for h in horizons for sl in expected_slices(spec)],
                                            names=["horizon_s", "slice"])
        schemes = ordered_schemes(list(wide.index))
        out[spec.key] = wide.reindex(index=pd.Index(schemes, name="scheme"), columns=columns).astype(np.float64)
    return out


def write_paper_tables(markdown: str | os.PathLike, out: str | os.PathLike = PAPER_TABLES) -> pd.DataFrame:
    """Parse the paper's markdown text and write its Tables I-IV as ``out`` (csv,
    written whole or not at all); returns the rows written."""
    rows = paper_table_rows(paper_tables(Path(markdown)))
    paths.atomic_write(Path(out), lambda handle: handle.write(rows.to_csv(index=False).encode()))
    return rows


def reference_frame(ours: PaperTable, paper: pd.DataFrame, label: str = OURS_SOURCE) -> pd.DataFrame:
    """Ours beside the paper's, for display: one row per scheme, columns
    (source, horizon_s, slice) with source ``label`` (default ``this build``)
    then ``paper (nuScenes v1.0-trainval)``. Both are rounded to the paper's
    printed precision; a scheme or cell one side lacks is NaN."""
    mine, theirs = (list(dict.fromkeys(t.columns.get_level_values("slice"))) for t in (ours.values, paper))
    if mine != theirs:
        raise ValueError(f"Table {ours.spec.key}: the paper table's slices {theirs} are not this table's {mine}; "
                         f"is it the paper's Table {ours.spec.key}?")
    columns = list(ours.values.columns) + [c for c in paper.columns if c not in ours.values.columns]
    columns = pd.MultiIndex.from_tuples(columns, names=["horizon_s", "slice"])
    schemes = ordered_schemes(list(ours.values.index) + list(paper.index))
    sides = {label: ours.values, PAPER_SOURCE: paper}
    frame = pd.concat({k: v.reindex(index=schemes, columns=columns).astype(np.float64)
                       for k, v in sides.items()}, axis=1, names=["source"])
    frame.index.name = "scheme"
    return frame.round(ours.spec.decimals) + 0.0  # + 0.0: no negative zeros


def reference_html(tables: dict[str, PaperTable], paper: dict[str, pd.DataFrame], label: str = OURS_SOURCE) -> str:
    """Each of ``tables`` (Tables I-IV in order, those present) beside the
    paper's (:func:`reference_frame`, ours under ``label``), as one HTML
    fragment: a caption line, then the table at the paper's precision with
    the horizon and slice columns of the paper and two rows per scheme (ours,
    then the paper's), so that it is as wide as the paper's table."""
    parts = []
    for key in [spec.key for spec in TABLE_SPECS if spec.key in tables]:
        table = tables[key]
        d = table.spec.decimals
        frame = reference_frame(table, paper[key], label)
        parts.append(f"<p><b>Table {key}.</b> {html.escape(table.spec.caption)}: {html.escape(label)} beside the "
                     f"{html.escape(PAPER_SOURCE)}, the paper's published values from its text (not computed here)</p>")
        columns = list(frame[label].columns)
        rows = [[f"{html.escape(scheme_label(scheme))}<br><small>{html.escape(source)}</small>",
                 *("-" if not np.isfinite(v) else f"{v:.{d}f}" for v in frame.loc[scheme, source][columns])]
                for scheme in frame.index for source in (label, PAPER_SOURCE)]
        parts.append(html_table("", html_head(table, "Model"), rows))
    return "".join(parts)


def paper_differences(tables: dict[str, pd.DataFrame], baseline: str = "baseline") -> dict[str, pd.DataFrame]:
    """Per table, each scheme's value minus the baseline's in the same cell
    (the paper's numbers), rounded to the table's printed precision so that a
    printed tie is exactly 0."""
    decimals = {spec.key: spec.decimals for spec in TABLE_SPECS}
    out = {}
    for key, table in tables.items():
        if baseline not in table.index:
            raise ValueError(f"paper table {key}: no {baseline!r} row; have {list(table.index)}")
        diff = table.drop(index=baseline) - table.loc[baseline]
        out[key] = diff.round(decimals.get(key, 3)) + 0.0  # + 0.0: no negative zeros
    return out
