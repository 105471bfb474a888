"""Tables I-IV in the paper's layout, with example counts and paired-bootstrap differences.

Each table: rows = schemes, columns = (horizon, slice). ``values`` holds the
mean metric over the scheme's examples in the slice (an example trained with
several seeds counts once, with its mean over the seeds), ``counts`` the number
of examples behind it, ``seed_std`` the standard deviation over the scheme's
seeds of its per-seed cell mean (ddof 1; NaN with one seed) and ``seeds`` how
many seeds that is, ``diff`` / ``ci_low`` / ``ci_high`` the mean paired
difference to the baseline with its 95 % bootstrap interval, ``diff_counts``
the number of matched examples. Lower is better for both metrics (FDE in m,
KDE NLL in nats), so the best value per column is the smallest, compared at
the displayed precision (ties are all bold, as in the paper).
"""
from __future__ import annotations

import html
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from riskpred.report.bootstrap import BootstrapConfig, paired_bootstrap
from riskpred.report.markdown import markdown_table
from riskpred.report.slices import SliceConfig, ordered_schemes, paired_difference, per_example, slice_masks
from riskpred.risk.schemes import PAPER_SCHEMES, parse_scheme, scheme_names

SCHEME_LABELS = {name: parse_scheme(name).label for name in PAPER_SCHEMES}  # as the paper's tables print them


def scheme_label(name: str) -> str:
    """A scheme's label in tables (its registered one; an unknown name as it is)."""
    return parse_scheme(name).label if name in scheme_names() else name


@dataclass(frozen=True)
class TableSpec:
    key: str  # "I" .. "IV"
    caption: str
    node_type: str  # VEHICLE | PEDESTRIAN
    metric: str  # a result-table column
    metric_label: str  # column-group header, e.g. "Vehicle FDE (m)"
    kind: str  # "speed" or "location" slices
    decimals: int


TABLE_SPECS = (
    TableSpec("I", "Vehicles by speed class: most-likely FDE", "VEHICLE", "fde_ml", "Vehicle FDE (m)", "speed", 2),
    TableSpec("II", "Vehicles by location risk: most-likely FDE", "VEHICLE", "fde_ml", "Vehicle FDE (m)",
              "location", 2),
    TableSpec("III", "Vehicles by location risk: KDE NLL", "VEHICLE", "kde_nll", "Vehicle KDE NLL (nats)",
              "location", 2),
    TableSpec("IV", "Pedestrians by location risk: most-likely FDE", "PEDESTRIAN", "fde_ml", "Pedestrian FDE (m)",
              "location", 3),
)


@dataclass
class PaperTable:
    spec: TableSpec
    values: pd.DataFrame  # [schemes, (horizon_s, slice)]
    counts: pd.DataFrame  # same shape, examples behind each value
    seed_std: pd.DataFrame  # same shape, std over seeds of the per-seed cell means (NaN with one seed)
    seeds: pd.DataFrame  # same shape, seeds behind each value
    diff: pd.DataFrame  # [schemes other than baseline, (horizon_s, slice)]
    ci_low: pd.DataFrame
    ci_high: pd.DataFrame
    diff_counts: pd.DataFrame
    baseline: str = "baseline"
    bootstrap: BootstrapConfig = field(default_factory=BootstrapConfig)


def build_table(results: pd.DataFrame, spec: TableSpec, config: SliceConfig | None = None,
                bootstrap: BootstrapConfig | None = None) -> PaperTable:
    """One of Tables I-IV from a result table (``schema.results`` columns)."""
    config = config or SliceConfig()
    bootstrap = bootstrap or BootstrapConfig()
    subset = results[results["node_type"] == spec.node_type]
    if subset.empty:
        raise ValueError(f"Table {spec.key}: the result table has no {spec.node_type} rows")
    schemes = ordered_schemes(subset["scheme"].unique())
    if config.baseline not in schemes:
        raise ValueError(f"Table {spec.key}: no rows of the baseline scheme {config.baseline!r}; have {schemes}")
    others = [s for s in schemes if s != config.baseline]
    per_seed, seed_columns = _one_column_per_seed(subset)
    cells: dict[str, dict] = {k: {} for k in ("values", "counts", "std", "seeds", "diff", "low", "high", "n")}
    for horizon in config.horizons_s:
        examples = per_example(results, spec.metric, spec.node_type, horizon)
        seeded = per_example(per_seed, spec.metric, spec.node_type, horizon)  # a column per (scheme, seed)
        seeded_masks = slice_masks(seeded, spec.node_type, spec.kind, config)
        for name, mask in slice_masks(examples, spec.node_type, spec.kind, config).items():
            column = (horizon, name)
            part = examples[mask]
            values = {s: part[s].mean() if s in part else np.nan for s in schemes}
            counts = {s: int(part[s].notna().sum()) if s in part else 0 for s in schemes}
            cells["values"][column], cells["counts"][column] = values, counts
            seed_means = {s: seeded.loc[seeded_masks[name], [c for c in seed_columns[s] if c in seeded]].mean().dropna()
                          for s in schemes}
            cells["std"][column] = {s: float(m.std(ddof=1)) if len(m) > 1 else np.nan
                                    for s, m in seed_means.items()}
            cells["seeds"][column] = {s: len(m) for s, m in seed_means.items()}
            for kind in ("diff", "low", "high", "n"):
                cells[kind][column] = {}
            for s in others:
                res = paired_bootstrap(paired_difference(part, s, config.baseline) if s in part else [],
                                       bootstrap, key=f"{spec.key}|{s}|{horizon}|{name}")
                cells["diff"][column][s], cells["low"][column][s] = res.mean, res.low
                cells["high"][column][s], cells["n"][column][s] = res.high, res.n

    def frame(kind: str, index: list[str], dtype=float) -> pd.DataFrame:
        out = pd.DataFrame(cells[kind], index=index).astype(dtype)
        out.columns = pd.MultiIndex.from_tuples(out.columns, names=["horizon_s", "slice"])
        out.index.name = "scheme"
        return out

    return PaperTable(spec, frame("values", schemes), frame("counts", schemes, int), frame("std", schemes),
                      frame("seeds", schemes, int), frame("diff", others), frame("low", others),
                      frame("high", others), frame("n", others, int), config.baseline, bootstrap)


def _one_column_per_seed(results: pd.DataFrame) -> tuple[pd.DataFrame, dict[str, list[str]]]:
    """``results`` with each (scheme, seed) renamed to a scheme of its own, so
    that ``per_example`` gives one column per seed, and the columns of each
    original scheme."""
    names = results["scheme"].astype(str) + "|seed" + results["seed"].astype(str)
    columns: dict[str, list[str]] = {}
    for scheme, name in sorted(set(zip(results["scheme"], names))):
        columns.setdefault(scheme, []).append(name)
    return results.assign(scheme=names), columns


def build_paper_tables(results: pd.DataFrame, config: SliceConfig | None = None,
                       bootstrap: BootstrapConfig | None = None) -> dict[str, PaperTable]:
    """Tables I-IV keyed "I" .. "IV"; a table whose node type has no rows is left out."""
    present = set(results["node_type"].unique())
    return {s.key: build_table(results, s, config, bootstrap) for s in TABLE_SPECS if s.node_type in present}


def best_cells(table: PaperTable) -> pd.DataFrame:
    """True where a value is the best (smallest, at the displayed precision) of its column."""
    rounded = table.values.round(table.spec.decimals)
    return rounded.eq(rounded.min(axis=0), axis=1) & rounded.notna()


def _fmt(value: float, decimals: int, signed: bool = False) -> str:
    if not np.isfinite(value):
        return "-"
    return f"{value:+.{decimals}f}" if signed else f"{value:.{decimals}f}"


def _layout(table: PaperTable) -> tuple[list[str], list[str], list[list[str]], list[list[str]]]:
    """(group headers, slice headers, value rows, difference rows) as plain cell strings (bold marked)."""
    d = table.spec.decimals
    best = best_cells(table)
    columns = list(table.values.columns)
    groups = [f"{table.spec.metric_label} @{h:g}s" for h, _ in columns]
    slices = [s for _, s in columns]
    value_rows = []
    for scheme in table.values.index:
        row = [scheme_label(scheme)]
        for col in columns:
            text = _fmt(table.values.loc[scheme, col], d)
            if best.loc[scheme, col]:
                text = f"**{text}**"
            std = table.seed_std.loc[scheme, col]
            if np.isfinite(std):
                text += f" ± {_fmt(std, d)}"
            seeds = table.seeds.loc[scheme, col]
            row.append(f"{text} (n={table.counts.loc[scheme, col]}" + (f", {seeds} seeds)" if seeds > 1 else ")"))
        value_rows.append(row)
    diff_rows = []
    for scheme in table.diff.index:
        row = [scheme_label(scheme)]
        for col in columns:
            low, high = table.ci_low.loc[scheme, col], table.ci_high.loc[scheme, col]
            beyond = np.isfinite(low) and (low > 0 or high < 0)
            mark = "*" if beyond else ""
            row.append(f"{_fmt(table.diff.loc[scheme, col], d + 1, True)}{mark} "
                       f"[{_fmt(low, d + 1, True)}, {_fmt(high, d + 1, True)}] "
                       f"(n={table.diff_counts.loc[scheme, col]})")
        diff_rows.append(row)
    return groups, slices, value_rows, diff_rows


def _legend(table: PaperTable) -> str:
    """What a value cell shows; the seed part only where some cell has several seeds."""
    several = bool((table.seeds > 1).to_numpy().any())
    return ("mean over seeds ± their standard deviation, n = examples per cell; best per column in bold"
            if several else "n = examples per cell; best per column in bold")


def to_markdown(table: PaperTable) -> str:
    """The table as markdown: values with counts (best in bold), then differences to the baseline."""
    groups, slices, value_rows, diff_rows = _layout(table)
    # a group header only on the first column of each horizon, as the paper prints it
    header = ["Model", *(g if i == 0 or g != groups[i - 1] else "" for i, g in enumerate(groups))]
    conf = round(100 * table.bootstrap.confidence)
    lines = [f"**Table {table.spec.key}.** {table.spec.caption} ({_legend(table)})", "",
             *markdown_table(header, [["", *slices], *value_rows])]
    if diff_rows:
        lines += ["", f"Difference to {scheme_label(table.baseline)} (scheme minus "
                  f"baseline, negative = better) with its {conf}% paired-bootstrap CI over the same examples; "
                  "* = CI excludes 0", "", *markdown_table(header, [["", *slices], *diff_rows])]
    return "\n".join(lines) + "\n"


def html_head(table: PaperTable, first: str = "Model") -> str:
    """The two header rows: the horizon groups spanning their slices, then the slices."""
    columns = list(table.values.columns)
    spans: list[tuple[float, int]] = []
    for horizon, _ in columns:
        if spans and spans[-1][0] == horizon:
            spans[-1] = (horizon, spans[-1][1] + 1)
        else:
            spans.append((horizon, 1))
    return (f"<tr><th rowspan='2'>{html.escape(first)}</th>"
            + "".join(f"<th colspan='{n}'>@{h:g} s</th>" for h, n in spans)
            + "</tr><tr>" + "".join(f"<th>{html.escape(s)}</th>" for _, s in columns) + "</tr>")


def html_table(caption: str, head: str, rows: list[list[str]]) -> str:
    """A table of ready HTML cells: the row label first, then one cell per column."""
    body = "".join("<tr><th>" + r[0] + "</th>" + "".join(f"<td>{c}</td>" for c in r[1:]) + "</tr>" for r in rows)
    return (f"<table class='riskpred-paper'><caption>{caption}</caption><thead>{head}</thead>"
            f"<tbody>{body}</tbody></table>")


def _long_head(table: PaperTable, first: str) -> str:
    """One header row: ``first`` (the row labels), then one column per horizon."""
    horizons = list(dict.fromkeys(h for h, _ in table.values.columns))
    return f"<tr><th>{html.escape(first)}</th>" + "".join(f"<th>@{h:g} s</th>" for h in horizons) + "</tr>"


def to_html(table: PaperTable) -> str:
    """The table in the paper's layout as an HTML fragment: one fixed-decimal
    number per cell (best per column in bold) under the horizon and slice
    headers. Then, one row per slice and one column per horizon (narrow
    enough for the page), the examples behind each value and, where a scheme
    has several seeds, their standard deviation; and each scheme's difference
    to the baseline with its paired-bootstrap interval below it."""
    d = table.spec.decimals
    columns = list(table.values.columns)
    horizons = list(dict.fromkeys(h for h, _ in columns))
    slices = list(dict.fromkeys(s for _, s in columns))
    best = best_cells(table)
    label = {s: html.escape(scheme_label(s)) for s in [*table.values.index, *table.diff.index]}
    values = [[label[s], *(f"<b>{_fmt(table.values.loc[s, c], d)}</b>" if best.loc[s, c]
                           else _fmt(table.values.loc[s, c], d) for c in columns)] for s in table.values.index]
    caption = f"{table.spec.caption}, {table.spec.metric_label}"
    out = html_table(f"Table {table.spec.key}. {html.escape(caption)} (best per column in bold)",
                     html_head(table), values)

    def spread_cell(scheme, h, sl) -> str:
        std = table.seed_std.loc[scheme, (h, sl)] if (h, sl) in columns else np.nan
        return "±" + _fmt(std, d) if np.isfinite(std) else "-"

    several = [s for s in table.values.index if (table.seeds.loc[s] > 1).any()]
    spread = [[f"examples, {html.escape(sl)}",
               *(str(int(table.counts[(h, sl)].max())) if (h, sl) in columns else "-" for h in horizons)]
              for sl in slices]
    spread += [[f"{label[s]} ±, {html.escape(sl)}", *(spread_cell(s, h, sl) for h in horizons)]
               for s in several for sl in slices]
    seeds = ", ".join(f"{scheme_label(s)} {int(table.seeds.loc[s].max())}" for s in several)
    out += html_table(f"Table {table.spec.key}: the test examples behind each value"
                      + (f"; ± the standard deviation over seeds of a scheme's mean ({html.escape(seeds)} seeds)"
                         if several else ""), _long_head(table, "slice"), spread)
    if len(table.diff.index):
        conf = round(100 * table.bootstrap.confidence)

        def difference(s, h, sl):
            low, high = table.ci_low.loc[s, (h, sl)], table.ci_high.loc[s, (h, sl)]
            mark = "*" if np.isfinite(low) and (low > 0 or high < 0) else ""
            return (f"{_fmt(table.diff.loc[s, (h, sl)], d + 1, True)}{mark}<br><small>[{_fmt(low, d + 1, True)}, "
                    f"{_fmt(high, d + 1, True)}]</small>")

        diff = [[f"{label[s]}, {html.escape(sl)}", *(difference(s, h, sl) for h in horizons)]
                for s in table.diff.index for sl in slices]
        out += html_table(f"Table {table.spec.key}: each scheme's difference to the baseline (negative = better) "
                          f"over the same examples, below it its {conf} % paired-bootstrap interval; * = the "
                          "interval excludes 0", _long_head(table, "scheme, slice"), diff)
    return out


def tables_markdown(tables: dict[str, PaperTable]) -> list[str]:
    """Each of ``tables`` (``build_paper_tables``) as markdown, in the paper's order I-IV."""
    return [to_markdown(tables[spec.key]) for spec in TABLE_SPECS if spec.key in tables]


def tables_html(tables: dict[str, PaperTable]) -> str:
    """``tables`` (``build_paper_tables``) as one HTML fragment, in the paper's order I-IV."""
    return "".join(to_html(tables[spec.key]) for spec in TABLE_SPECS if spec.key in tables)
