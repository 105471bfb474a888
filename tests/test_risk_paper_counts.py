"""The paper's released counts: placement, grids by name, and the closing-note numbers.

Needs ../shared/data/nuscenes_risk_heatmaps (env RISKPRED_SHARED_DATA overrides the root).
"""
import csv
import os
from pathlib import Path

import numpy as np
import pytest

from riskpred.risk import PAPER_MAPS, paper_heatmaps, summarize_heatmaps

ROOT = Path(os.environ.get("RISKPRED_SHARED_DATA", Path(__file__).resolve().parents[1].parent / "shared" / "data"))
PAPER_DIR = ROOT / "nuscenes_risk_heatmaps"
pytestmark = pytest.mark.skipif(not PAPER_DIR.is_dir(), reason=f"paper heatmaps not found at {PAPER_DIR} "
                                "(set RISKPRED_SHARED_DATA to the shared data folder)")


def raw_lines(name):
    with open(PAPER_DIR / f"hist{name}_v1.0-trainval.csv") as f:
        return [float(line) for line in f]


def raw_grid_info():
    with open(PAPER_DIR / "grid_info_all.csv") as f:
        rows = list(csv.reader(f))
    return {name: [float(r[i]) for r in rows[1:]] for i, name in enumerate(rows[0])}


@pytest.fixture(scope="module")
def heatmaps():
    return paper_heatmaps(PAPER_DIR)


def test_grids_are_looked_up_by_name(heatmaps):
    info = raw_grid_info()
    for name in PAPER_MAPS:
        x_min, x_max, y_min, y_max = info[name][:4]
        assert heatmaps[name].grid.extent == pytest.approx((x_min, x_max, y_min, y_max))
    # the released training code's order would have given boston onenorth's extent
    assert heatmaps["boston-seaport"].grid.x_min == pytest.approx(128.7161535837927)


def test_placement_reproduces_their_numbering(heatmaps):
    for name in PAPER_MAPS:
        lines = raw_lines(name)
        counts = heatmaps[name].counts
        for k, value in enumerate(lines):
            x_index, y_index = (k + 1) % 100, 100 - (k + 1) // 100
            if y_index <= 99:
                assert counts[y_index, x_index] == value
            else:
                assert value == 0  # no released count falls off the grid
        assert counts[0, 1:].sum() == 0  # the southmost row is unreachable but for x_index 0


def test_closing_note_numbers_against_raw_csv(heatmaps):
    summary = summarize_heatmaps(heatmaps).set_index("map_name")
    for name in PAPER_MAPS:
        lines = raw_lines(name)
        lo, hi = min(lines), max(lines)
        weights = [1 + 9 * (c - lo) / (hi - lo) for c in lines]
        # the placed grid has the 9,901 on-grid lines plus 99 unreachable (zero-count) cells,
        # the file has 9,901 + 99 zero lines off the grid: the same multiset of weights
        assert summary.loc[name, "sum_weights"] == pytest.approx(sum(weights), rel=1e-12)
        assert summary.loc[name, "bins_above_3.25"] == sum(w > 3.25 for w in weights)
        assert summary.loc[name, "bins_above_7.75"] == sum(w > 7.75 for w in weights)
        assert summary.loc[name, "total_count"] == sum(lines)


def test_point_near_each_corner_lands_in_the_corner_cell(heatmaps):
    for name in PAPER_MAPS:
        heat = heatmaps[name]
        g = heat.grid
        cx, cy = g.cell_size
        corners = {(0, 0): (g.x_min + 0.1, g.y_min + 0.1), (0, 99): (g.x_max - 0.1, g.y_min + 0.1),
                   (99, 0): (g.x_min + 0.1, g.y_max - 0.1), (99, 99): (g.x_max - 0.1, g.y_max - 0.1)}
        for (row, col), (x, y) in corners.items():
            r, c, inside = g.cell_index(np.array([[x, y]]))
            assert inside[0] and (r[0], c[0]) == (row, col)
            assert heat.weight_at(np.array([[x, y]]))[0] == heat.weights[row, col]
        # one cell in from the corner, and just outside
        r, c, _ = g.cell_index(np.array([[g.x_min + 1.5 * cx, g.y_max - 1.5 * cy]]))
        assert (r[0], c[0]) == (98, 1)
        assert heat.weight_at(np.array([[g.x_min - 0.1, g.y_min + 1.0]]))[0] == 1.0


def test_paper_heatmaps_figure(heatmaps):
    from riskpred.report.figures import plot_paper_heatmaps

    fig = plot_paper_heatmaps(heatmaps)
    panels = [ax for ax in fig.axes if ax.get_images()]
    assert sorted(ax.get_title() for ax in panels) == sorted(PAPER_MAPS)
    for ax in panels:
        np.testing.assert_array_equal(ax.get_images()[0].get_array(), heatmaps[ax.get_title()].weights)



def test_top_bin_share_by_hand():
    from riskpred.risk.paper_counts import top_bin_share

    counts = np.zeros((10, 10))
    counts[0, :20 // 2] = 1.0  # 10 bins with 1
    counts[5, 5] = 30.0  # one bin with 30; 11 non-empty bins -> top 5% = 1 bin
    assert top_bin_share(counts) == 30.0 / 40.0
    assert top_bin_share(np.zeros(4)) == 0.0
