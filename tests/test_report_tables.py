"""Slices, paired bootstrap and Tables I-IV on small synthetic result tables with known numbers."""
import numpy as np
import pandas as pd
import pytest

from riskpred.report import (
    BootstrapConfig,
    SliceConfig,
    build_paper_tables,
    build_table,
    location_category,
    paired_bootstrap,
    per_example,
    slice_masks,
    tables_html,
    tables_markdown,
    to_html,
    to_markdown,
)
from riskpred.report.slices import SLICE_LABEL_COLUMNS, slice_labels
from riskpred.report.tables import TABLE_SPECS, best_cells
from riskpred.schema.results import RESULT_COLUMNS, read_results, write_results

SCHEMES = {"baseline": 0.0, "location_risk": -0.1, "non_stationary": 0.05, "location_risk+non_stationary": 0.02}
HORIZONS = (1.0, 2.0, 3.0, 4.0)

# vehicles: (path_length m, max_hist_speed m/s, location_weight, baseline fde @1s)
VEHICLES = [(0.2, 0.0, 1.5, 0.02), (0.5, 0.3, 4.0, 0.04), (5.0, 8.0, 2.0, 0.30), (12.0, 15.0, 6.0, 0.50),
            (20.0, 16.0, 9.0, 0.70), (3.0, 5.0, 3.25, 0.10), (8.0, 13.9, 5.5, 0.20), (30.0, 20.0, 1.0, 0.90)]
PEDESTRIANS = [(2.0, 1.2, 1.0, 0.01), (3.0, 1.5, 3.3, 0.02), (1.0, 1.0, 8.0, 0.03)]


def known_results() -> pd.DataFrame:
    """Every scheme's error = baseline + its shift; the error grows linearly with the horizon."""
    rows = []
    for node_type, agents in (("VEHICLE", VEHICLES), ("PEDESTRIAN", PEDESTRIANS)):
        for i, (path, speed, weight, err) in enumerate(agents):
            for scheme, shift in SCHEMES.items():
                for h in HORIZONS:
                    fde = err * h + shift
                    rows.append({"scheme": scheme, "seed": 0, "node_type": node_type, "scene": f"scene-{i % 2}",
                                 "t": i, "agent": f"{node_type[0]}{i}", "map_name": "north", "x": 10.0 * i,
                                 "y": 5.0 * i, "path_length": path, "max_hist_speed": speed,
                                 "location_weight": weight, "horizon_s": h, "ade_ml": fde / 2, "fde_ml": fde,
                                 "kde_nll": -4.0 + h + shift, "ade_best": fde / 3, "fde_best": fde / 2})
    return pd.DataFrame(rows, columns=list(RESULT_COLUMNS))


def test_location_categories_and_speed_slices():
    np.testing.assert_array_equal(location_category([1.0, 3.249, 3.25, 5.49, 5.5, 9.0], "VEHICLE"),
                                  ["L", "L", "M", "M", "H", "H"])
    np.testing.assert_array_equal(location_category([1.0, 3.25, 9.0], "PEDESTRIAN"), ["L", "H", "H"])
    np.testing.assert_array_equal(location_category([2.0, 3.0], "VEHICLE", edges=(2.5, 5.0, 7.5)), ["L", "M"])
    ex = per_example(known_results(), "fde_ml", "VEHICLE", 1.0)
    masks = slice_masks(ex, "VEHICLE", "speed", SliceConfig())
    assert masks["stat"].sum() == 2 and masks["no-stat"].sum() == 6 and masks[">14m/s"].sum() == 3


def test_slice_labels_are_the_slices_the_tables_take():
    table = known_results()
    labels = slice_labels(table)
    assert list(labels.columns) == list(SLICE_LABEL_COLUMNS) and labels.index.equals(table.index)
    for node_type in ("VEHICLE", "PEDESTRIAN"):
        rows = (table["node_type"] == node_type).to_numpy()
        speed = slice_masks(table[rows], node_type, "speed", SliceConfig())
        np.testing.assert_array_equal(labels["speed_slice"][rows] == "stat", speed["stat"])
        np.testing.assert_array_equal(labels["high_speed"][rows], speed[">14m/s"])
        location = slice_masks(table[rows], node_type, "location", SliceConfig())
        for name in set(location) - {"all"}:
            np.testing.assert_array_equal(labels["location_category"][rows] == name, location[name])
    assert set(labels["location_category"][table["node_type"] == "PEDESTRIAN"]) <= {"L", "H"}
    # other thresholds give other labels
    assert (slice_labels(table, SliceConfig(stationary_path_length_m=1e9))["speed_slice"] == "stat").all()


def test_table_one_values_counts_and_bold():
    table = build_table(known_results(), TABLE_SPECS[0], bootstrap=BootstrapConfig(n_resamples=200))
    base = np.array([v[3] for v in VEHICLES])
    stat = np.array([v[0] < 1.0 for v in VEHICLES])
    fast = np.array([v[1] > 14.0 for v in VEHICLES])
    for h in HORIZONS:
        assert table.values.loc["baseline", (h, "all")] == pytest.approx(np.mean(base * h))
        assert table.values.loc["baseline", (h, "stat")] == pytest.approx(np.mean(base[stat] * h))
        assert table.values.loc["location_risk", (h, "no-stat")] == pytest.approx(np.mean(base[~stat] * h) - 0.1)
        assert table.values.loc["non_stationary", (h, ">14m/s")] == pytest.approx(np.mean(base[fast] * h) + 0.05)
        assert table.counts.loc["baseline", (h, "stat")] == 2 and table.counts.loc["baseline", (h, ">14m/s")] == 3
        # the paired difference is exactly the shift, and so is every bootstrap mean
        assert table.diff.loc["location_risk", (h, "all")] == pytest.approx(-0.1)
        assert table.ci_low.loc["location_risk", (h, "all")] == pytest.approx(-0.1)
        assert table.diff_counts.loc["non_stationary", (h, "no-stat")] == 6
    best = best_cells(table)
    assert best.loc["location_risk"].all() and not best.drop(index="location_risk").any().any()
    md = to_markdown(table)
    cell = f"**{table.values.loc['location_risk', (3.0, 'stat')]:.2f}** (n=2)"
    row = next(line for line in md.splitlines() if line.startswith("| Location-Risk |"))
    assert cell in row and "**" not in next(line for line in md.splitlines() if line.startswith("| Baseline |"))
    assert "-0.100* [-0.100, -0.100] (n=8)" in md
    html = to_html(table)  # the paper's layout: one number per cell, the counts and intervals in their own tables
    assert f"<td><b>{table.values.loc['location_risk', (1.0, 'all')]:.2f}</b></td>" in html
    assert "<tr><th>examples, all</th><td>8</td>" in html
    assert "<td>-0.100*<br><small>[-0.100, -0.100]</small></td>" in html


def test_location_tables_match_the_categories():
    tables = build_paper_tables(known_results(), bootstrap=BootstrapConfig(n_resamples=100))
    assert set(tables) == {"I", "II", "III", "IV"}
    weights = np.array([v[2] for v in VEHICLES])
    base = np.array([v[3] for v in VEHICLES])
    t2 = tables["II"]
    assert list(t2.values.columns.get_level_values("slice")[:4]) == ["all", "L", "M", "H"]
    for name, mask in {"L": weights < 3.25, "M": (weights >= 3.25) & (weights < 5.5), "H": weights >= 5.5}.items():
        assert t2.values.loc["baseline", (2.0, name)] == pytest.approx(np.mean(base[mask] * 2.0))
        assert t2.counts.loc["location_risk", (2.0, name)] == mask.sum()
    t3 = tables["III"]
    assert t3.values.loc["location_risk", (4.0, "H")] == pytest.approx(-0.1)
    t4 = tables["IV"]
    assert list(t4.values.columns.get_level_values("slice")[:3]) == ["all", "L", "H"]
    assert t4.counts.loc["baseline", (1.0, "L")] == 1 and t4.counts.loc["baseline", (1.0, "H")] == 2
    assert "0.010 (n=1)" in to_markdown(t4)  # pedestrian baseline L @1s, 3 decimals as the paper


def test_the_tables_are_written_in_the_papers_order_whatever_the_dicts():
    tables = build_paper_tables(known_results(), bootstrap=BootstrapConfig(n_resamples=50))
    shuffled = {key: tables[key] for key in ("IV", "II", "I")}  # Table III left out, the rest out of order
    assert tables_html(shuffled) == to_html(tables["I"]) + to_html(tables["II"]) + to_html(tables["IV"])
    assert [page.split(".**")[0] for page in tables_markdown(shuffled)] == ["**Table I", "**Table II", "**Table IV"]
    # every markdown row has as many cells as the header: the slice row and the difference rows too
    rows = [line for line in tables_markdown(tables)[0].splitlines() if line.startswith("|")]
    assert len({line.count(" | ") for line in rows if not line.startswith("|---")}) == 1


def test_seeds_are_averaged_and_missing_examples_counted(tmp_path):
    table = known_results()
    second = table[table["scheme"] == "location_risk"].copy()
    second["seed"] = 1
    second["fde_ml"] += 0.2  # seed 1 is 0.2 worse: the mean over seeds is +0.1 from seed 0
    dropped = table[~((table["scheme"] == "non_stationary") & (table["agent"] == "V0"))]
    combined = pd.concat([dropped, second], ignore_index=True)
    path = write_results(combined, tmp_path / "results.csv")
    t1 = build_table(read_results(path), TABLE_SPECS[0], bootstrap=BootstrapConfig(n_resamples=50))
    assert t1.diff.loc["location_risk", (1.0, "all")] == pytest.approx(0.0)
    assert (t1.counts.loc["non_stationary", (1.0, "all")] == 7
            and t1.diff_counts.loc["non_stationary", (1.0, "stat")] == 1)


def test_bootstrap_ci_contains_a_synthetic_shift():
    rng = np.random.default_rng(1)
    baseline = rng.gamma(2.0, 1.0, 4000)
    scheme = baseline - 0.1 + rng.normal(0, 0.5, 4000)  # true mean difference -0.1
    res = paired_bootstrap(scheme - baseline, BootstrapConfig(n_resamples=1000, seed=3), key="cell")
    assert res.low < -0.1 < res.high and res.high < 0 and res.n == 4000
    sd = np.std(scheme - baseline) / np.sqrt(4000)
    assert (res.high - res.low) == pytest.approx(2 * 1.96 * sd, rel=0.15)
    again = paired_bootstrap(scheme - baseline, BootstrapConfig(n_resamples=1000, seed=3, max_elements=10_000),
                             key="cell")
    assert (again.low, again.high) == (res.low, res.high)  # blocking does not change the draws
    empty = paired_bootstrap([], BootstrapConfig())
    assert empty.n == 0 and np.isnan(empty.mean)


def test_errors_name_the_problem():
    with pytest.raises(ValueError, match="lacks columns"):
        build_table(known_results().drop(columns=["kde_nll"]), TABLE_SPECS[2])
    with pytest.raises(ValueError, match="baseline scheme"):
        build_table(known_results().query("scheme != 'baseline'"), TABLE_SPECS[0])


def test_seed_spread_of_each_cell():
    table = known_results()
    second = table[table["scheme"] == "location_risk"].copy()
    second["seed"] = 1
    second["fde_ml"] += 0.2  # every example 0.2 worse in seed 1: cell means differ by 0.2
    t1 = build_table(pd.concat([table, second], ignore_index=True), TABLE_SPECS[0],
                     bootstrap=BootstrapConfig(n_resamples=50))
    assert t1.seed_std.loc["location_risk", (3.0, "all")] == pytest.approx(0.2 / np.sqrt(2))
    assert t1.seeds.loc["location_risk", (3.0, "all")] == 2 and t1.seeds.loc["baseline", (3.0, "all")] == 1
    assert np.isnan(t1.seed_std.loc["baseline", (3.0, "all")])  # one seed: no spread
    # seed 0 is 0.1 below the baseline in every cell, seed 1 0.1 above: their mean is the baseline's
    mean = t1.values.loc["location_risk", (1.0, "all")]
    assert f"{mean:.2f} ± 0.14 (n=8, 2 seeds)" in to_markdown(t1).replace("**", "")  # tied: bold
    assert "± their standard deviation" in to_markdown(t1)
    assert "<tr><th>Location-Risk ±, all</th><td>±0.14</td>" in to_html(t1) and "Baseline ±" not in to_html(t1)


def test_a_gzipped_result_table_reads_back_and_has_the_same_bytes_each_time(tmp_path):
    table = known_results()
    first = write_results(table, tmp_path / "a" / "per_example.csv.gz").read_bytes()
    second = write_results(table, tmp_path / "b" / "per_example.csv.gz").read_bytes()
    assert first[:2] == b"\x1f\x8b" and first == second  # gzip, no time stamp in its header
    again = write_results(read_results(tmp_path / "a" / "per_example.csv.gz"), tmp_path / "c" / "per_example.csv.gz")
    assert again.read_bytes() == first  # a table read back writes the same bytes: nothing is lost twice


def test_a_stored_result_table_keeps_every_float_to_eight_significant_digits(tmp_path):
    rng = np.random.default_rng(0)
    table = known_results().assign(fde_ml=lambda t: rng.lognormal(0.0, 3.0, len(t)),
                                   kde_nll=lambda t: rng.normal(0.0, 5.0, len(t)))
    back = read_results(write_results(table, tmp_path / "per_example.csv.gz"))
    for column in ("fde_ml", "kde_nll", "x", "y"):
        np.testing.assert_allclose(back[column], table[column], rtol=5.0e-8, atol=0, err_msg=column)
    assert not np.array_equal(back["fde_ml"], table["fde_ml"])  # the digits past the eighth are gone
