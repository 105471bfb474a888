"""The baseline-validation chapter's tables: ours beside published per run and
metric, the target marks (both ways), causal beside central runs, the
reproducing command, and an empty results folder."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from matplotlib.figure import Figure

from riskpred.experiments.eth_ucy_run import reproduce_command
from riskpred.report import validation
from riskpred.report.validation import validation_table
from riskpred.schema.eth_ucy import METRIC_KEYS

PUBLISHED = {"ml_ade": 0.30, "ml_fde": 0.79, "best_of_20_ade": 0.15, "best_of_20_fde": 0.33, "kde_nll": -1.13}


def _long_rows(run, scene, derivative, epochs, rule, ours, published, within):
    return [{"run": run, "scene": scene, "epochs": epochs, "derivative": derivative, "rule": rule, "metric": key,
             "ours": ours[key], "published": published.get(key, np.nan), "within_target": within.get(key),
             "commit": "abc"} for key in METRIC_KEYS]


def _write_run(root: Path, name: str, scene: str, epochs: int, derivative: str, values: dict,
               published: dict | None = PUBLISHED, run_config: dict | None = None) -> None:
    """A results folder as `riskpred eth-ucy` writes it; both rules get ``values``
    (the original rule 0.1 worse in every metric)."""
    folder = root / name
    folder.mkdir(parents=True)
    rules = {"full_history": {"agents": 10, "kde_agents": 10, "min_history": 7, **values},
             "original_rule": {"agents": 14, "kde_agents": 14, "min_history": 1,
                               **{k: v + 0.1 for k, v in values.items()}}}
    metrics = {"scene": scene, "epochs": epochs, "derivative": derivative, "epoch_losses": [3.0, 2.0][:epochs],
               "primary_rule": "full_history", "rules": rules, **values, "published": published,
               "commit": "0123456789abcdef", "dirty": False}
    (folder / "metrics.json").write_text(json.dumps(metrics))
    config = {"scene": scene, "epochs": epochs, "derivative": derivative, **(run_config or {})}
    (folder / "config.json").write_text(json.dumps({"run": config}))


def test_wide_table_puts_ours_beside_published_per_run_and_metric():
    ours_a = {k: 1.0 + i for i, k in enumerate(METRIC_KEYS)}
    ours_b = {k: 2.0 + i for i, k in enumerate(METRIC_KEYS)}
    within = {k: i % 2 == 0 for i, k in enumerate(METRIC_KEYS)}
    rows = (_long_rows("zara1", "zara1", "central", 100, "full_history", ours_b, PUBLISHED, within)
            + _long_rows("eth", "eth", "central", 20, "full_history", ours_a, {"ml_ade": 0.71}, {"ml_ade": False})
            + _long_rows("eth", "eth", "central", 20, "original_rule", ours_b, PUBLISHED, within))
    wide = validation.wide_validation_table(pd.DataFrame(rows), "full_history")
    assert wide.shape == (2, 3 * len(METRIC_KEYS))
    assert list(wide.index.names) == ["scene", "run", "derivative", "epochs"]
    assert list(wide.index.get_level_values("scene")) == ["eth", "zara1"]  # split order, not input order
    assert list(wide.columns[:3]) == [("ML ADE", "ours"), ("ML ADE", "published"), ("ML ADE", "target")]
    assert wide.columns[-1] == ("KDE NLL", "target")
    zara1 = wide.xs("zara1", level="scene").iloc[0]
    assert zara1[("ML FDE", "ours")] == ours_b["ml_fde"] and zara1[("ML FDE", "published")] == 0.79
    assert [zara1[(validation.METRIC_LABELS[k], "target")] for k in METRIC_KEYS] == ["✓", "✗", "✓", "✗", "✓"]
    eth = wide.xs("eth", level="scene").iloc[0]
    assert eth[("ML ADE", "target")] == "✗" and eth[("ML ADE", "ours")] == ours_a["ml_ade"]
    assert np.isnan(eth[("KDE NLL", "published")]) and eth[("KDE NLL", "target")] == "n/a"
    assert wide.xs("eth", level="scene").index.get_level_values("epochs")[0] == 20  # each row says its epochs


def test_wide_table_rejects_bad_input():
    rows = pd.DataFrame(_long_rows("eth", "eth", "central", 1, "full_history", dict.fromkeys(METRIC_KEYS, 1.0),
                                   PUBLISHED, {}))
    with pytest.raises(ValueError, match="rule: expected one of"):
        validation.wide_validation_table(rows, "min_history_3")
    with pytest.raises(ValueError, match=r"missing column\(s\) \['ours'\]"):
        validation.wide_validation_table(rows.drop(columns="ours"), "full_history")
    with pytest.raises(ValueError, match="has a metric twice"):
        validation.wide_validation_table(pd.concat([rows, rows]), "full_history")


@pytest.mark.parametrize("metric, ours, mark", [
    ("ml_ade", 0.30 * 1.04, "✓"), ("ml_ade", 0.30 * 1.06, "✗"), ("ml_ade", 0.20, "✓"),  # 5 %, better
    ("best_of_20_fde", 0.33 * 1.049, "✓"), ("best_of_20_fde", 0.33 * 1.051, "✗"),
    ("kde_nll", -1.13 + 0.14, "✓"), ("kde_nll", -1.13 + 0.16, "✗"), ("kde_nll", -2.5, "✓"),  # 0.15 nats, better
])
def test_target_from_result_files_both_ways(tmp_path, metric, ours, mark):
    values = {k: PUBLISHED[k] for k in METRIC_KEYS}
    values[metric] = ours
    _write_run(tmp_path, "zara1", "zara1", 100, "central", values)
    wide = validation.wide_validation_table(validation_table(tmp_path), "full_history")
    row = wide.iloc[0]
    assert row[(validation.METRIC_LABELS[metric], "target")] == mark
    assert row[(validation.METRIC_LABELS[metric], "ours")] == pytest.approx(ours)
    others = [row[(validation.METRIC_LABELS[k], "target")] for k in METRIC_KEYS if k != metric]
    assert others == ["✓"] * 4  # equal to published meets the target


def test_counts_and_summary_per_rule_and_derivative(tmp_path):
    worse = {k: PUBLISHED[k] + 1.0 for k in METRIC_KEYS}
    _write_run(tmp_path, "eth", "eth", 100, "central", {**worse, "ml_ade": 0.5}, {"ml_ade": 0.71})
    _write_run(tmp_path, "zara1", "zara1", 100, "central", {k: PUBLISHED[k] for k in METRIC_KEYS})
    _write_run(tmp_path, "zara1_causal", "zara1", 50, "causal", worse)
    _write_run(tmp_path, "zara1_short", "zara1", 20, "central", worse)  # a shorter run of a split: not counted
    counts = validation.target_counts(validation_table(tmp_path))
    central = counts.loc[("full_history", "central")]
    assert (central["splits"], central["cells"], central["met"]) == (2, 6, 6)
    assert counts.loc[("full_history", "causal"), "met"] == 0
    # the original rule is 0.1 worse everywhere: zara1's ADE/FDE (all but the NLL) miss, eth's 0.6 < 0.71 meets
    assert counts.loc[("original_rule", "central"), "met"] == 2
    line = validation.target_summary(validation_table(tmp_path), "full_history")
    assert line.index("full_history (primary), central: 6 of 6 (split, metric) cells over 2 split(s)") \
        < line.index("original_rule, central: 2 of 6")


def test_causal_run_beside_its_central_counterpart(tmp_path):
    central = {k: PUBLISHED[k] for k in METRIC_KEYS}
    _write_run(tmp_path, "zara1", "zara1", 100, "central", central)
    _write_run(tmp_path, "zara1_short", "zara1", 5, "central", {k: v + 5 for k, v in central.items()})
    _write_run(tmp_path, "zara1_causal", "zara1", 100, "causal", {k: v + 0.25 for k, v in central.items()})
    _write_run(tmp_path, "eth_causal", "eth", 100, "causal", central)  # no central eth run: not shown
    table = validation.derivative_comparison(validation_table(tmp_path), "full_history")
    assert len(table) == len(METRIC_KEYS)
    assert set(table.index.get_level_values("central run")) == {"zara1 (100 epochs)"}  # same epochs, not 5
    assert set(table.index.get_level_values("causal run")) == {"zara1_causal (100 epochs)"}
    assert np.allclose(table["causal - central"], 0.25)
    assert list(table["target central"]) == ["✓"] * 5 and table.loc[(slice(None),) * 3 + ("KDE NLL",),
                                                                    "target causal"].item() == "✗"


def test_longest_run_per_split_and_derivative_and_what_longer_training_bought(tmp_path):
    values = {k: PUBLISHED[k] for k in METRIC_KEYS}
    _write_run(tmp_path, "univ_20ep", "univ", 20, "central", {k: v + 0.3 for k, v in values.items()})
    _write_run(tmp_path, "univ", "univ", 100, "central", values)
    _write_run(tmp_path, "univ_60ep", "univ", 60, "central", {k: v + 0.1 for k, v in values.items()})
    _write_run(tmp_path, "eth", "eth", 20, "central", values)  # one length only: no comparison
    _write_run(tmp_path, "hotel", "hotel", 100, "central", values)
    _write_run(tmp_path, "hotel_20ep", "hotel", 20, "central", values)
    _write_run(tmp_path, "zara1_causal_a", "zara1", 40, "causal", values)
    _write_run(tmp_path, "zara1_causal_b", "zara1", 40, "causal", values)  # tie: the first name is kept
    long_table = validation_table(tmp_path)
    kept = validation.longest_runs(long_table).drop_duplicates("run")
    assert sorted(kept["run"]) == ["eth", "hotel", "univ", "zara1_causal_a"]
    table = validation.epochs_comparison(long_table, "full_history")
    assert list(table.index.get_level_values("scene").unique()) == ["hotel", "univ"]  # split order
    table = table.xs("univ", level="scene", drop_level=False)
    assert len(table) == len(METRIC_KEYS)
    assert set(table.index.get_level_values("shorter run")) == {"univ_20ep (20 epochs)"}  # shortest, not 60
    assert set(table.index.get_level_values("longer run")) == {"univ (100 epochs)"}
    assert np.allclose(table["longer - shorter"], -0.3)
    assert list(table["target longer"]) == ["✓"] * 5
    assert list(table.columns) == ["shorter", "longer", "longer - shorter", "published", "target shorter",
                                   "target longer"]
    assert validation.epochs_comparison(pd.DataFrame(), "full_history").empty


def test_runs_and_the_command_that_reproduces_each(tmp_path):
    _write_run(tmp_path, "zara1_causal", "zara1", 2, "causal", dict(PUBLISHED),
               run_config={"kde_samples": 20, "augment": False, "seed": 0, "batch_size": 256})
    _write_run(tmp_path, "eth", "eth", 100, "central", dict(PUBLISHED), run_config={"shared_evaluation": True})
    runs = validation.load_runs(tmp_path)
    assert [r.name for r in runs] == ["eth", "zara1_causal"]
    table = validation.runs_table(runs, [reproduce_command(run) for run in runs])
    assert table.loc["zara1_causal", "command"] == (
        f"riskpred eth-ucy --scene zara1 --epochs 2 --derivative causal --no-augment --kde-samples 20 "
        f"--separate-evaluation --out {(tmp_path / 'zara1_causal').resolve()}")  # no shared_evaluation: older run
    assert table.loc["eth", "command"].startswith("riskpred eth-ucy --scene eth --epochs 100 --out ")
    assert table.loc["eth", "agents full_history"] == 10 and table.loc["eth", "agents original_rule"] == 14
    assert table.loc["eth", "commit"] == "0123456789"
    message = validation.status_message(runs, "results/eth_ucy")
    assert message.startswith("Found 2 run(s) of 2 split(s) (eth, zara1)") and "zara1_causal" in message
    assert len(validation.plot_epoch_losses(runs).axes) == 2


def test_bad_result_files_are_named(tmp_path):
    _write_run(tmp_path, "eth", "eth", 1, "central", dict(PUBLISHED))
    (tmp_path / "eth" / "config.json").unlink()
    with pytest.raises(FileNotFoundError, match=r"eth/config\.json: missing"):
        validation.load_runs(tmp_path)
    metrics = tmp_path / "eth" / "metrics.json"
    metrics.write_text(json.dumps({"scene": "eth", "epochs": 1}))
    with pytest.raises(ValueError, match=r"eth/metrics\.json: missing field\(s\) \['derivative'"):
        validation.load_runs(tmp_path)


def test_empty_results_folder(tmp_path):
    empty = validation_table(tmp_path / "absent")
    wide = validation.wide_validation_table(empty, "full_history")
    assert wide.empty and wide.shape[1] == 3 * len(METRIC_KEYS)
    assert validation.derivative_comparison(empty, "full_history").empty
    assert validation.target_counts(empty).empty
    assert validation.target_summary(empty, "full_history").startswith("No (split, metric) cell")
    assert validation.load_runs(tmp_path / "absent") == []
    assert validation.runs_table([], []).empty
    message = validation.status_message([], "results/eth_ucy")
    assert "No result files found" in message and "riskpred eth-ucy --scene" in message
    assert isinstance(validation.plot_epoch_losses([]), Figure)


def test_released_comparison_sets_the_released_weights_beside_published_and_our_longest_run():
    released = {k: v * 1.02 for k, v in PUBLISHED.items()}
    ours_short = {k: v * 1.5 for k, v in PUBLISHED.items()}
    ours_long = {k: v * 1.2 for k, v in PUBLISHED.items()}
    yes = {k: True for k in METRIC_KEYS}
    no = {k: False for k in METRIC_KEYS}
    released_long = pd.DataFrame(_long_rows("zara1", "zara1", "central", 100, "full_history", released, PUBLISHED, yes)
                                 + _long_rows("eth", "eth", "central", 100, "full_history", released, {}, {}))
    ours = pd.DataFrame(_long_rows("zara1", "zara1", "central", 20, "full_history", ours_short, PUBLISHED, no)
                        + _long_rows("zara1_long", "zara1", "central", 60, "full_history", ours_long, PUBLISHED, no)
                        + _long_rows("zara1_causal", "zara1", "causal", 80, "full_history", released, PUBLISHED, yes))
    table = validation.released_comparison(ours, released_long, "full_history")
    assert list(table.index.get_level_values("scene").unique()) == ["eth", "zara1"]
    row = table.loc[("zara1", "ML FDE")]
    assert row["released"] == pytest.approx(0.79 * 1.02) and row["published"] == 0.79
    assert row["our run"] == "zara1_long (60 epochs)"  # the central run with the most epochs, never the causal one
    assert row["ours - released"] == pytest.approx(0.79 * (1.2 - 1.02))
    assert (row["target released"], row["target ours"]) == ("✓", "✗")
    eth = table.loc[("eth", "KDE NLL")]
    assert pd.isna(eth["our run"]) and np.isnan(eth["ours"]) and eth["target released"] == "n/a"
    assert validation.released_comparison(ours, pd.DataFrame(), "full_history").empty
    assert validation.released_comparison(pd.DataFrame(), released_long, "full_history")["our run"].isna().all()


def test_rerun_comparison_judges_each_derivative_by_the_issue_53_rerun_of_the_same_derivative(tmp_path):
    values = {k: PUBLISHED[k] for k in METRIC_KEYS}
    causal_ref = validation.RERUN_BEST_OF_20["causal"]["zara1"]
    central_ref = validation.RERUN_BEST_OF_20["central"]["zara1"]
    _write_run(tmp_path, "zara1", "zara1", 100, "central",
               {**values, "best_of_20_ade": central_ref[0] * 1.04, "best_of_20_fde": central_ref[1] * 1.06})
    _write_run(tmp_path, "zara1_causal_20ep", "zara1", 20, "causal", values)  # shorter: not judged
    _write_run(tmp_path, "zara1_causal", "zara1", 100, "causal",
               {**values, "best_of_20_ade": causal_ref[0] - 0.01, "best_of_20_fde": causal_ref[1] + 0.1})
    _write_run(tmp_path, "eth_causal", "eth", 20, "causal", values)
    table = validation.rerun_comparison(validation_table(tmp_path), "full_history")
    assert list(table.index) == [("eth", "causal", "best-of-20 ADE"), ("eth", "causal", "best-of-20 FDE"),
                                 ("zara1", "central", "best-of-20 ADE"), ("zara1", "central", "best-of-20 FDE"),
                                 ("zara1", "causal", "best-of-20 ADE"), ("zara1", "causal", "best-of-20 FDE")]
    zara1 = table.xs("zara1", level="scene")
    assert list(zara1["target rerun"]) == ["✓", "✗", "✓", "✗"]  # 4 % over meets, 6 % over misses; better meets
    assert zara1.loc[("causal", "best-of-20 ADE"), "ours - rerun"] == pytest.approx(-0.01)
    assert zara1.loc[("causal", "best-of-20 FDE"), "rerun"] == causal_ref[1]
    assert set(zara1.xs("causal", level="derivative")["run"]) == {"zara1_causal (100 epochs)"}
    # under the original rule every value is 0.1 worse, so all of zara1's miss
    original = validation.rerun_comparison(validation_table(tmp_path), "original_rule").xs("zara1", level="scene")
    assert (original["target rerun"] == "✗").all()
    line = validation.rerun_summary(table)
    assert "causal: 3 of 4 cells over 2 split(s)" in line and "central: 1 of 2 cells over 1 split(s)" in line
    assert validation.rerun_comparison(pd.DataFrame(), "full_history").empty
    assert "No run" in validation.rerun_summary(validation.rerun_comparison(pd.DataFrame(), "full_history"))


def test_rerun_reference_covers_every_split_and_derivative():
    from riskpred.data.eth_ucy import SPLITS
    for derivative in ("central", "causal"):
        assert sorted(validation.RERUN_BEST_OF_20[derivative]) == sorted(SPLITS)
        assert all(0 < ade < fde for ade, fde in validation.RERUN_BEST_OF_20[derivative].values())


def test_meets_target_is_five_percent_on_errors_and_015_nats_on_the_kde_nll():
    from riskpred.report.validation import meets_target
    assert meets_target("ml_ade", 0.104, 0.10) and not meets_target("ml_ade", 0.106, 0.10)
    assert meets_target("best_of_20_fde", 0.05, 0.10)  # better than the reference
    assert meets_target("kde_nll", -1.16, -1.30) and not meets_target("kde_nll", -1.14, -1.30)
    assert meets_target("kde_nll", -2.0, -1.30)
