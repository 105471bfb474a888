"""Figures 1-3 built from a small synthetic result table hold the expected numbers."""
import numpy as np
import pytest
from matplotlib.collections import PathCollection
from matplotlib.container import BarContainer
from matplotlib.figure import Figure
from test_report_tables import PEDESTRIANS, VEHICLES, known_results

from riskpred.report import BootstrapConfig, SliceConfig, binned_difference, map_bin_difference
from riskpred.report.figures import (
    plot_difference_by_bin,
    plot_fde_difference_map,
    plot_figure_1c,
    plot_figure_2,
    plot_figure_3,
    plot_heatmap,
    plot_high_risk_map,
    plot_paper_heatmaps,
    plot_speed_distribution,
    plot_weight_distribution,
)
from riskpred.risk import Grid, RiskHeatmap, normalize_counts


@pytest.fixture
def heatmap():
    counts = np.zeros((4, 4))
    counts[3, 3], counts[1, 2] = 8.0, 2.0
    return RiskHeatmap("north", Grid(0.0, 80.0, 0.0, 40.0, 4, 4), counts, normalize_counts(counts))


def test_map_bin_difference_and_figure_1c(heatmap):
    results = known_results()
    # vehicles sit at (10 i, 5 i): i = 0, 1 in bin (0, 0); 2, 3 in (1, 1)... on a 20 m x 10 m grid
    diff, counts = map_bin_difference(results, "location_risk", heatmap.grid, "north", horizon_s=3.0)
    expected_counts = np.zeros((4, 4), int)
    for i in range(len(VEHICLES)):
        expected_counts[min(int(5 * i // 10), 3), int(10 * i // 20)] += 1
    np.testing.assert_array_equal(counts, expected_counts)
    assert np.allclose(diff[counts > 0], -0.1) and np.isnan(diff[counts == 0]).all()
    fig = plot_fde_difference_map(results, "location_risk", heatmap, background=np.ones((8, 8)),
                                  background_extent=heatmap.grid.extent)
    dots = [c for c in fig.axes[0].collections if isinstance(c, PathCollection)][0]
    assert len(dots.get_offsets()) == (counts > 0).sum()
    colours = dots.get_array()
    assert np.allclose(colours, -0.1) and dots.norm.vmin == -1.0 and dots.norm.vmax == 1.0
    worse = results.copy()
    worse.loc[worse["scheme"] == "non_stationary", "fde_ml"] += 5.0  # clipped to red, not rescaled
    fig = plot_fde_difference_map(worse, "non_stationary", heatmap)
    dots = [c for c in fig.axes[0].collections if isinstance(c, PathCollection)][0]
    assert np.allclose(dots.cmap(dots.norm(dots.get_array())), dots.cmap(1.0))


def test_heatmap_figures(heatmap):
    fig = plot_heatmap(heatmap)
    image = fig.axes[0].get_images()[0]
    np.testing.assert_array_equal(image.get_array(), heatmap.weights)
    assert tuple(image.get_extent()) == heatmap.grid.extent
    fig = plot_high_risk_map(heatmap, threshold=5.5)
    high = fig.axes[0].get_images()[-1].get_array()
    assert (~high.mask).sum() == 1 and high[3, 3] == 10.0
    fig = plot_paper_heatmaps({"b": heatmap, "a": heatmap, "c": heatmap})
    assert [ax.get_title() for ax in fig.axes if ax.get_images()] == ["a", "b", "c"]


def test_distribution_figures():
    results = known_results()
    fig = plot_speed_distribution(results)
    ax = fig.axes[0]
    heights = [sum(p.get_height() for p in c) for c in ax.containers]
    assert heights == [2, 6]  # stationary, non-stationary examples
    assert any("> 14 m/s: 3" in t.get_text() for t in ax.get_legend().get_texts())
    fig = plot_weight_distribution(results, "VEHICLE")
    lines = sorted(line.get_xdata()[0] for line in fig.axes[0].get_lines())
    assert lines == [3.25, 5.5]
    assert sum(p.get_height() for p in fig.axes[0].patches) == len(VEHICLES)
    fig = plot_weight_distribution(results, "PEDESTRIAN", SliceConfig(weight_edges=(4.0, 6.0, 8.0)))
    assert [line.get_xdata()[0] for line in fig.axes[0].get_lines()] == [4.0]
    assert sum(p.get_height() for p in fig.axes[0].patches) == len(PEDESTRIANS)
    # Fig. 2: the same three histograms side by side, each example once whatever its schemes
    speeds, vehicles, pedestrians = plot_figure_2(results).axes
    assert [sum(p.get_height() for p in c) for c in speeds.containers] == [2, 6]
    assert sum(p.get_height() for p in vehicles.patches) == len(VEHICLES)
    assert sum(p.get_height() for p in pedestrians.patches) == len(PEDESTRIANS)
    assert [line.get_xdata()[0] for line in pedestrians.get_lines()] == [3.25]


def test_difference_by_bin_figure_3():
    results = known_results()
    edges = (0.0, 7.0, 14.0, 25.0)
    table = binned_difference(results, "non_stationary", "max_hist_speed", edges, "VEHICLE",
                              bootstrap=BootstrapConfig(n_resamples=100))
    speeds = np.array([v[1] for v in VEHICLES])
    assert table["n"].tolist() == [int(((speeds >= lo) & (speeds < hi)).sum()) for lo, hi in
                                   zip(edges[:-1], edges[1:])]
    assert np.allclose(table["mean_diff"], 0.05)
    fig = plot_difference_by_bin(results, "location_risk", "location_weight", (1.0, 3.25, 5.5, 10.0), "PEDESTRIAN",
                                 bootstrap=BootstrapConfig(n_resamples=100))
    assert isinstance(fig, Figure)
    bars = next(c for c in fig.axes[0].containers if isinstance(c, BarContainer))
    assert np.allclose([b.get_height() for b in bars.patches], [-0.1, -0.1, -0.1])
    assert [t.get_text() for t in fig.axes[0].texts] == ["1", "1", "1"]


def test_figure_3_has_its_three_panels_and_names_a_missing_scheme():
    results = known_results()
    boot = BootstrapConfig(n_resamples=100)
    fig = plot_figure_3(results, (1.0, 3.25, 5.5, 10.0), (0.0, 7.0, 14.0, 25.0), bootstrap=boot)
    assert len(fig.axes) == 3
    assert [ax.get_title() for ax in fig.axes] == ["Vehicle: non_stationary − baseline",
                                                   "Vehicle: location_risk − baseline",
                                                   "Pedestrian: location_risk − baseline"]
    assert [ax.get_xlabel() for ax in fig.axes] == ["maximum history speed (m/s)", "location weight",
                                                    "location weight"]
    bars = next(c for c in fig.axes[0].containers if isinstance(c, BarContainer))
    assert np.allclose([b.get_height() for b in bars.patches], 0.05)
    fig = plot_figure_3(results[results["scheme"] != "non_stationary"], bootstrap=boot)
    assert [t.get_text() for t in fig.axes[0].texts] == ["no non_stationary run"]
    assert fig.axes[1].get_title() == "Vehicle: location_risk − baseline"


def test_figure_1c_has_a_map_per_row_and_a_location_risk_scheme_per_column(heatmap):
    results = known_results()
    assert {"location_risk", "location_risk+non_stationary"} <= set(results["scheme"])
    south = RiskHeatmap("south", heatmap.grid, heatmap.counts, heatmap.weights)
    fig = plot_figure_1c(results, {"south": south, "north": heatmap})
    titles = [ax.get_title() for ax in fig.axes if ax.get_title()]
    assert titles == [f"{s}\nminus baseline, {m}" for m in ("north", "south")
                      for s in ("location_risk", "location_risk+non_stationary")]
    one = results[results["scheme"] != "location_risk+non_stationary"]
    titles = [ax.get_title() for ax in plot_figure_1c(one, {"north": heatmap}).axes if ax.get_title()]
    assert titles == ["location_risk\nminus baseline, north"]
    fig = plot_figure_1c(one[one["scheme"] != "location_risk"], {"north": heatmap})
    assert [t.get_text() for t in fig.axes[0].texts] == ["no location-risk run"]


def test_every_figure_is_drawn_at_the_books_width_with_readable_text(heatmap):
    """At the width the book shows it (report.figure_style), no text below MIN_FONT_PT."""
    from riskpred.report.figure_style import MIN_FONT_PT, TEXT_WIDTH_IN, smallest_text_pt

    results = known_results()
    boot = BootstrapConfig(n_resamples=50)
    figures = {
        "1c": plot_figure_1c(results, {"north": heatmap, "south": heatmap}),
        "2": plot_figure_2(results),
        "3": plot_figure_3(results, (1.0, 3.25, 5.5, 10.0), (0.0, 7.0, 14.0, 25.0), bootstrap=boot),
        "heatmaps": plot_paper_heatmaps({"a": heatmap, "b": heatmap, "c": heatmap}),
        "heatmap": plot_heatmap(heatmap),
    }
    for name, fig in figures.items():
        width, _ = fig.get_size_inches()
        assert width <= TEXT_WIDTH_IN + 1e-9, f"figure {name}: {width} in wide"
        assert smallest_text_pt(fig) >= MIN_FONT_PT, f"figure {name}: text of {smallest_text_pt(fig)} pt"
