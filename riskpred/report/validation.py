"""The baseline-validation chapter (``notebooks/06_baseline_validation``): our
Trajectron++ beside the published ETH/UCY numbers, from the committed
``<results_dir>/<run>/metrics.json`` and ``config.json`` of ``riskpred eth-ucy``.

The long table of ``validation_table`` (one row per
run, rule and metric, with the target decided there: ADE/FDE within 5 % of the
published value or better, KDE NLL within 0.15 nats or better) is reshaped
here into the chapter's wide tables; nothing is recomputed. ADE/FDE in metres,
KDE NLL in nats.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from riskpred.data.eth_ucy import SPLITS
from riskpred.report.figure_style import MIN_FONT_PT, page_figure
from riskpred.schema.eth_ucy import HISTORY_RULES, METRIC_KEYS, PUBLISHED_EPOCHS

METRIC_LABELS = {"ml_ade": "ML ADE", "ml_fde": "ML FDE", "best_of_20_ade": "best-of-20 ADE",
                 "best_of_20_fde": "best-of-20 FDE", "kde_nll": "KDE NLL"}  # the published table's names

ERROR_TOLERANCE = 0.05  # the validation target: ADE/FDE within 5 % of the reference, or better
NLL_TOLERANCE = 0.15  # and KDE NLL within 0.15 nats of it, or better


def meets_target(metric: str, ours: float, reference: float) -> bool:
    """The validation target for one metric key of METRIC_KEYS: an error (m) within
    ERROR_TOLERANCE of the reference or below it; the KDE NLL (nats) within NLL_TOLERANCE."""
    if metric == "kde_nll":
        return bool(ours <= reference + NLL_TOLERANCE)
    return bool(ours <= (1 + ERROR_TOLERANCE) * reference)


def validation_table(results_dir: Path | str) -> pd.DataFrame:
    """Ours beside published, one row per (scene, rule, metric), from the
    ``<results_dir>/<scene>[...]/metrics.json`` files of ``run_eth_ucy``."""
    rows = []
    for path in sorted(Path(results_dir).glob("*/metrics.json")):
        metrics = json.loads(path.read_text())
        published = metrics.get("published") or {}
        for rule, values in metrics["rules"].items():
            for key in METRIC_KEYS:
                ours, ref = values[key], published.get(key, np.nan)
                within = meets_target(key, ours, ref) if not np.isnan(ref) else None
                rows.append({"run": path.parent.name, "scene": metrics["scene"], "epochs": metrics["epochs"],
                             "derivative": metrics["derivative"], "rule": rule, "metric": key, "ours": ours,
                             "published": ref, "within_target": within,
                             "commit": (metrics.get("commit") or "")[:10]})
    return pd.DataFrame(rows)
LONG_COLUMNS = ("run", "scene", "epochs", "derivative", "rule", "metric", "ours", "published", "within_target")
ROW_INDEX = ["scene", "run", "derivative", "epochs"]
MET, MISSED, NO_REFERENCE = "✓", "✗", "n/a"
_REQUIRED_METRICS = ("scene", "epochs", "derivative", "epoch_losses", "rules")
@dataclass(frozen=True)
class EthUcyRun:
    """One ``riskpred eth-ucy`` output folder: its ``metrics.json`` and ``config.json``."""

    name: str  # the folder's name under the results folder
    directory: Path
    metrics: dict
    config: dict

    @property
    def scene(self) -> str:
        return self.metrics["scene"]

    @property
    def derivative(self) -> str:
        return self.metrics["derivative"]

    @property
    def epochs(self) -> int:
        return int(self.metrics["epochs"])


def _read_json(path: Path) -> dict:
    try:
        value = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise ValueError(f"{path}: not valid JSON ({error})") from None
    if not isinstance(value, dict):
        raise ValueError(f"{path}: expected a JSON object, got {type(value).__name__}")
    return value


def load_runs(results_dir: Path | str) -> list[EthUcyRun]:
    """Every ``<results_dir>/<run>/metrics.json`` with its ``config.json``, in
    split order (eth, hotel, univ, zara1, zara2), central before causal; an
    absent folder has no runs."""
    runs = []
    for metrics_path in sorted(Path(results_dir).glob("*/metrics.json")):
        metrics = _read_json(metrics_path)
        missing = [k for k in _REQUIRED_METRICS if k not in metrics]
        if missing:
            raise ValueError(f"{metrics_path}: missing field(s) {missing}; expected the metrics.json of "
                             "`riskpred eth-ucy`")
        absent_rules = [r for r in HISTORY_RULES if r not in metrics["rules"]]
        if absent_rules:
            raise ValueError(f"{metrics_path}: field 'rules' lacks {absent_rules}; expected {list(HISTORY_RULES)}")
        config_path = metrics_path.with_name("config.json")
        if not config_path.is_file():
            raise FileNotFoundError(f"{config_path}: missing; `riskpred eth-ucy` writes it beside {metrics_path.name}, "
                                    "and the reproducing command is read from its 'run' field")
        config = _read_json(config_path)
        if not isinstance(config.get("run"), dict):
            raise ValueError(f"{config_path}: expected a 'run' object (the EthUcyRunConfig of the run)")
        runs.append(EthUcyRun(metrics_path.parent.name, metrics_path.parent, metrics, config))
    return sorted(runs, key=lambda r: (_split_rank(r.scene), r.derivative != "central", r.name))


def _split_rank(scene: str) -> int:
    return SPLITS.index(scene) if scene in SPLITS else len(SPLITS)


def runs_table(runs: Sequence[EthUcyRun], commands: Sequence[str]) -> pd.DataFrame:
    """One row per run: split, epochs, derivative, test agents under each
    history rule, commit (``(dirty)`` when the tree had uncommitted changes)
    and ``commands``, one per run: what reproduces it
    (``experiments.eth_ucy_run.reproduce_command``)."""
    columns = ["run", "scene", "epochs", "derivative", *(f"agents {r}" for r in HISTORY_RULES), "commit", "command"]
    rows = []
    for run, command in zip(runs, commands, strict=True):
        commit = (run.metrics.get("commit") or "unknown")[:10] + (" (dirty)" if run.metrics.get("dirty") else "")
        rows.append({"run": run.name, "scene": run.scene, "epochs": run.epochs, "derivative": run.derivative,
                     **{f"agents {r}": int(run.metrics["rules"][r]["agents"]) for r in HISTORY_RULES},
                     "commit": commit, "command": command})
    return pd.DataFrame(rows, columns=columns).set_index("run")


def status_message(runs: Sequence[EthUcyRun], results_dir: str) -> str:
    """A Markdown line: what was found in ``results_dir``, or, when nothing
    was, that no result files exist and how to produce them."""
    if not runs:
        return (f"**No result files found**: `{results_dir}` holds no `*/metrics.json`. Produce one per split "
                f"(eth, hotel, univ, zara1, zara2) with `riskpred eth-ucy --scene zara1 --epochs "
                f"{PUBLISHED_EPOCHS} --out {results_dir}/zara1` (add `--derivative causal` and another `--out` for "
                "the causal variant), then re-run this notebook. The tables below are empty.")
    splits = sorted({r.scene for r in runs}, key=_split_rank)
    short = [r.name for r in runs if r.epochs < PUBLISHED_EPOCHS]
    note = (f" {len(short)} of them ran fewer than the published {PUBLISHED_EPOCHS} epochs: "
            f"{', '.join(short)}." if short else "")
    return f"Found {len(runs)} run(s) of {len(splits)} split(s) ({', '.join(splits)}) in `{results_dir}`.{note}"


def _check_long(long_table: pd.DataFrame) -> None:
    missing = [c for c in LONG_COLUMNS if c not in long_table.columns]
    if missing:
        raise ValueError(f"validation table: missing column(s) {missing}; expected the rows of "
                         "riskpred.report.validation.validation_table")


def _mark(within) -> str:
    if within is None or (isinstance(within, float) and math.isnan(within)):
        return NO_REFERENCE
    return MET if bool(within) else MISSED


def _sort_rows(frame: pd.DataFrame) -> pd.DataFrame:
    order = frame.index.to_frame(index=False)
    keys = list(zip(order["scene"].map(_split_rank), order["derivative"] != "central", order["run"]))
    return frame.iloc[sorted(range(len(frame)), key=keys.__getitem__)]


def _empty_wide() -> pd.DataFrame:
    columns = pd.MultiIndex.from_product([[METRIC_LABELS[k] for k in METRIC_KEYS], ["ours", "published", "target"]])
    index = pd.MultiIndex.from_tuples([], names=ROW_INDEX)
    return pd.DataFrame(index=index, columns=columns)


def wide_validation_table(long_table: pd.DataFrame, rule: str) -> pd.DataFrame:
    """One row per run (index: scene, run, derivative, epochs), and per metric
    the columns ``ours``, ``published`` and ``target`` (✓ met, ✗ missed, n/a
    without a published number), for the history rule ``rule``."""
    if rule not in HISTORY_RULES:
        raise ValueError(f"rule: expected one of {list(HISTORY_RULES)}, got {rule!r}")
    if long_table.empty:
        return _empty_wide()
    _check_long(long_table)
    rows = long_table[long_table["rule"] == rule]
    if rows.empty:
        return _empty_wide()
    unknown = sorted(set(rows["metric"]) - set(METRIC_KEYS))
    if unknown:
        raise ValueError(f"validation table: unknown metric(s) {unknown}; expected {list(METRIC_KEYS)}")
    duplicated = rows.duplicated(["run", "metric"])
    if duplicated.any():
        raise ValueError(f"validation table: run {rows.loc[duplicated, 'run'].iloc[0]!r} has a metric twice "
                         f"under rule {rule!r}; expected one row per (run, rule, metric)")
    rows = rows.assign(ours=rows["ours"].astype(float), published=rows["published"].astype(float),
                       target=rows["within_target"].map(_mark))
    wide = rows.set_index(ROW_INDEX + ["metric"])[["ours", "published", "target"]].unstack("metric")
    present = [k for k in METRIC_KEYS if k in set(rows["metric"])]
    wide = wide[[(part, k) for k in present for part in ("ours", "published", "target")]]  # metric-major
    wide.columns = pd.MultiIndex.from_tuples([(METRIC_LABELS[k], part) for part, k in wide.columns])
    return _sort_rows(wide)


def longest_runs(long_table: pd.DataFrame) -> pd.DataFrame:
    """The rows of each split's longest-trained run per derivative (the most
    epochs, the nearest to the published protocol; ties: the first run name),
    so that a split counts once however many shorter runs it also has."""
    if long_table.empty:
        return long_table
    _check_long(long_table)
    runs = long_table.drop_duplicates("run")[["run", "scene", "derivative", "epochs"]]
    kept = runs.sort_values(["epochs", "run"], ascending=[False, True]).drop_duplicates(["scene", "derivative"])
    return long_table[long_table["run"].isin(set(kept["run"]))]


def target_counts(long_table: pd.DataFrame) -> pd.DataFrame:
    """Per history rule and derivative: the splits behind it (each by its
    longest-trained run, ``longest_runs``), the (split, metric) cells with a
    published number and how many meet the target."""
    columns = ["splits", "cells", "met"]
    index = pd.MultiIndex.from_tuples([], names=["rule", "derivative"])
    if long_table.empty:
        return pd.DataFrame(columns=columns, index=index)
    judged = longest_runs(long_table)
    judged = judged[judged["within_target"].notna()]
    if judged.empty:
        return pd.DataFrame(columns=columns, index=index)
    judged = judged.assign(met=judged["within_target"].astype(bool))
    counts = judged.groupby(["rule", "derivative"]).agg(splits=("scene", "nunique"), cells=("metric", "size"),
                                                         met=("met", "sum"))
    order = sorted(counts.index, key=lambda k: (list(HISTORY_RULES).index(k[0]) if k[0] in HISTORY_RULES
                                                 else len(HISTORY_RULES), k[1] != "central", k[1]))
    return counts.loc[order, columns].astype(int)


def target_summary(long_table: pd.DataFrame, primary_rule: str) -> str:
    """The chapter's last line: how many (split, metric) cells meet the target,
    per history rule (the primary first) and derivative, each split by its
    longest-trained run."""
    counts = target_counts(long_table)
    if counts.empty:
        return "No (split, metric) cell has both our result and a published number: no target was checked."
    parts = []
    for (rule, derivative), row in sorted(counts.iterrows(), key=lambda item: item[0][0] != primary_rule):
        label = f"{rule}{' (primary)' if rule == primary_rule else ''}, {derivative}"
        parts.append(f"{label}: {row['met']} of {row['cells']} (split, metric) cells over {row['splits']} split(s)")
    return ("Cells within target (ADE/FDE within 5 % of published or better, KDE NLL within 0.15 nats or "
            "better; each split by its longest-trained run): " + "; ".join(parts) + ".")


def _side_by_side(rows: pd.DataFrame, first: str, second: str, labels: tuple[str, str],
                  keys: dict) -> list[dict]:
    """One dict per metric: runs ``first`` and ``second`` of ``rows`` (one
    rule) under the column names ``labels``, second minus first, the
    published number and both targets; ``keys`` come first in each dict."""
    a_label, b_label = labels
    by_run = {name: rows[rows["run"] == name].set_index("metric") for name in (first, second)}
    out = []
    for key in METRIC_KEYS:
        a, b = by_run[first].loc[key], by_run[second].loc[key]
        out.append({**keys, "metric": METRIC_LABELS[key], a_label: float(a["ours"]), b_label: float(b["ours"]),
                    f"{b_label} - {a_label}": float(b["ours"]) - float(a["ours"]), "published": float(a["published"]),
                    f"target {a_label}": _mark(a["within_target"]), f"target {b_label}": _mark(b["within_target"])})
    return out


def _pair_frame(out: list[dict], index_names: list[str], labels: tuple[str, str]) -> pd.DataFrame:
    a, b = labels
    columns = [a, b, f"{b} - {a}", "published", f"target {a}", f"target {b}"]
    if not out:
        return pd.DataFrame(columns=columns, index=pd.MultiIndex.from_tuples([], names=index_names))
    return pd.DataFrame(out).set_index(index_names)[columns]


def _runs_of(long_table: pd.DataFrame, rule: str) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The rows of ``rule`` and one row per run (run, scene, epochs, derivative);
    both empty, with those columns, for an empty table."""
    if long_table.empty:
        return pd.DataFrame(columns=LONG_COLUMNS), pd.DataFrame(columns=["run", "scene", "epochs", "derivative"])
    _check_long(long_table)
    rows = long_table[long_table["rule"] == rule]
    return rows, rows.drop_duplicates("run")[["run", "scene", "epochs", "derivative"]]


def derivative_comparison(long_table: pd.DataFrame, rule: str) -> pd.DataFrame:
    """Each causal-derivative run beside the central run of the same split (the
    one with the closest number of epochs, then the most), one row per metric:
    both values, causal minus central, the published number and both targets."""
    index_names = ["scene", "central run", "causal run", "metric"]
    labels = ("central", "causal")
    rows, runs = _runs_of(long_table, rule)
    out = []
    for causal in runs[runs["derivative"] == "causal"].itertuples():
        central = runs[(runs["derivative"] == "central") & (runs["scene"] == causal.scene)]
        if central.empty:
            continue
        gap = (central["epochs"] - causal.epochs).abs()
        central = central.assign(gap=gap).sort_values(["gap", "epochs", "run"], ascending=[True, False, True]).iloc[0]
        keys = {"scene": causal.scene, "central run": f"{central['run']} ({central['epochs']} epochs)",
                "causal run": f"{causal.run} ({causal.epochs} epochs)"}
        out += _side_by_side(rows, central["run"], causal.run, labels, keys)
    return _pair_frame(out, index_names, labels)


def epochs_comparison(long_table: pd.DataFrame, rule: str) -> pd.DataFrame:
    """What longer training bought: for each split and derivative with runs of
    different lengths, its shortest run beside its longest (``longest_runs``),
    one row per metric under ``rule``; ``longer - shorter`` below 0 means the
    longer run is better."""
    index_names = ["scene", "derivative", "shorter run", "longer run", "metric"]
    labels = ("shorter", "longer")
    rows, runs = _runs_of(long_table, rule)
    runs = runs.assign(rank=runs["scene"].map(_split_rank), causal=runs["derivative"] != "central")
    out = []
    for (_, _, scene, derivative), group in runs.groupby(["rank", "causal", "scene", "derivative"]):  # split order
        if group["epochs"].nunique() < 2:
            continue
        shorter = group.sort_values(["epochs", "run"]).iloc[0]
        longer = group.sort_values(["epochs", "run"], ascending=[False, True]).iloc[0]  # as longest_runs
        keys = {"scene": scene, "derivative": derivative,
                "shorter run": f"{shorter['run']} ({shorter['epochs']} epochs)",
                "longer run": f"{longer['run']} ({longer['epochs']} epochs)"}
        out += _side_by_side(rows, shorter["run"], longer["run"], labels, keys)
    return _pair_frame(out, index_names, labels)


def released_comparison(long_table: pd.DataFrame, released_table: pd.DataFrame, rule: str) -> pd.DataFrame:
    """The authors' released weights, evaluated by riskpred exactly as our runs
    (``riskpred eth-ucy --checkpoint``), beside the published numbers and our
    central run of the same split with the most epochs; one row per (scene,
    metric) under ``rule``. Where the released weights miss a published
    number too, the gap is the evaluation's, not our training's; ``ours -
    released`` is what training still has to close."""
    columns = ["published", "released", "target released", "our run", "ours", "ours - released", "target ours"]
    empty = pd.DataFrame(columns=columns, index=pd.MultiIndex.from_tuples([], names=["scene", "metric"]))
    if released_table.empty:
        return empty
    _check_long(released_table)
    released = released_table[released_table["rule"] == rule]
    ours = long_table[(long_table["rule"] == rule) & (long_table["derivative"] == "central")] \
        if not long_table.empty else long_table
    out = []
    for scene in sorted(set(released["scene"]), key=_split_rank):
        rel = released[released["scene"] == scene]
        if rel["run"].nunique() > 1:
            raise ValueError(f"released results: split {scene!r} has {rel['run'].nunique()} runs "
                             f"({sorted(set(rel['run']))}); expected one per split")
        rel = rel.set_index("metric")
        mine = ours[ours["scene"] == scene] if len(ours) else ours
        run = longest_runs(mine)["run"].iloc[0] if len(mine) else None
        mine = mine[mine["run"] == run].set_index("metric") if run is not None else None
        for key in METRIC_KEYS:
            if key not in rel.index:
                continue
            r = rel.loc[key]
            row = {"scene": scene, "metric": METRIC_LABELS[key], "published": float(r["published"]),
                   "released": float(r["ours"]), "target released": _mark(r["within_target"]),
                   "our run": None, "ours": np.nan, "ours - released": np.nan, "target ours": NO_REFERENCE}
            if mine is not None and key in mine.index:
                m = mine.loc[key]
                row.update({"our run": f"{run} ({int(m['epochs'])} epochs)", "ours": float(m["ours"]),
                            "ours - released": float(m["ours"]) - float(r["ours"]),
                            "target ours": _mark(m["within_target"])})
            out.append(row)
    if not out:
        return empty
    return pd.DataFrame(out).set_index(["scene", "metric"])[columns]


# Best-of-20 ADE/FDE (m, 20 samples, 4.8 s) that an independent retraining of the authors' `eccv2020` code
# reported for every split (Trajectron++ issue #53, 2021-11-17; the authors called them reasonable), with the
# published central differences and with the later backward-difference fix (our `--derivative causal`):
# https://github.com/StanfordASL/Trajectron-plus-plus/issues/53
RERUN_BEST_OF_20 = {
    "central": {"eth": (0.43, 0.86), "hotel": (0.12, 0.19), "univ": (0.22, 0.43), "zara1": (0.17, 0.32),
                "zara2": (0.12, 0.25)},
    "causal": {"eth": (0.67, 1.18), "hotel": (0.18, 0.28), "univ": (0.30, 0.54), "zara1": (0.25, 0.41),
               "zara2": (0.18, 0.32)},
}


def rerun_comparison(long_table: pd.DataFrame, rule: str) -> pd.DataFrame:
    """Each split's longest run per derivative (``longest_runs``) beside the
    issue-#53 retraining of the authors' code with the same derivative
    (``RERUN_BEST_OF_20``): best-of-20 ADE/FDE under ``rule``, ours minus
    the rerun's, and ✓ where ours is within 5 % of it or better. For the
    causal variant this is the only reference: the published table was
    computed with central differences."""
    columns = ["run", "ours", "rerun", "ours - rerun", "target rerun"]
    index_names = ["scene", "derivative", "metric"]
    rows, _ = _runs_of(long_table, rule)
    judged = longest_runs(rows)
    out = []
    for run in judged.drop_duplicates("run").itertuples():
        reference = RERUN_BEST_OF_20.get(run.derivative, {}).get(run.scene)
        if reference is None:
            continue
        mine = judged[judged["run"] == run.run].set_index("metric")["ours"]
        for key, ref in zip(("best_of_20_ade", "best_of_20_fde"), reference):
            if key in mine.index:
                ours = float(mine[key])
                out.append({"scene": run.scene, "derivative": run.derivative, "metric": METRIC_LABELS[key],
                            "run": f"{run.run} ({int(run.epochs)} epochs)", "ours": ours, "rerun": ref,
                            "ours - rerun": ours - ref, "target rerun": _mark(meets_target(key, ours, ref))})
    if not out:
        return pd.DataFrame(columns=columns, index=pd.MultiIndex.from_tuples([], names=index_names))
    frame = pd.DataFrame(out)
    frame = frame.iloc[sorted(range(len(frame)), key=lambda i: (_split_rank(frame["scene"].iat[i]),
                                                                frame["derivative"].iat[i] != "central", i))]
    return frame.set_index(index_names)[columns]


def rerun_summary(comparison: pd.DataFrame) -> str:
    """How many cells of ``rerun_comparison`` meet the rerun's numbers, per derivative."""
    if comparison.empty:
        return "No run has a reference in the issue-#53 rerun."
    parts = []
    for derivative, group in comparison.groupby(level="derivative", sort=False):
        met = int((group["target rerun"] == MET).sum())
        splits = group.index.get_level_values("scene").nunique()
        parts.append(f"{derivative}: {met} of {len(group)} cells over {splits} split(s)")
    return (f"Best-of-20 cells within {ERROR_TOLERANCE * 100:g} % of the issue-#53 rerun of the authors' code or "
            "better (each split by its longest-trained run): " + "; ".join(parts) + ".")


def plot_epoch_losses(runs: Sequence[EthUcyRun], columns: int = 3) -> Figure:
    """The training loss of every epoch (the Trajectron++ objective averaged
    over the epoch's batches, ``metrics.json`` ``epoch_losses``), one panel per
    run; a single note when there are no runs."""
    if not runs:
        fig, (ax,) = page_figure(1, panel_height_in=1.2)
        ax.axis("off")
        ax.text(0.5, 0.5, "no ETH/UCY runs found: no training losses to plot", ha="center", va="center")
        return fig
    fig, axes = page_figure(len(runs), columns=columns, panel_height_in=2.2)
    for ax, run in zip(axes, runs):
        losses = [float(v) for v in run.metrics["epoch_losses"]]
        ax.plot(range(1, len(losses) + 1), losses, marker="o")
        ax.set(title=f"{run.name}\n({run.scene}, {run.derivative}, {run.epochs} of {PUBLISHED_EPOCHS} epochs)",
               xlabel="epoch", ylabel="mean batch loss")
        ax.set_xlim(0.5, len(losses) + 0.5)
        if len(losses) <= 10:  # MaxNLocator falls back to fractions on a span below one epoch
            ax.set_xticks(range(1, len(losses) + 1))
        else:
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.title.set_fontsize(MIN_FONT_PT)
    return fig
