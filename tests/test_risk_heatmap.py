"""Heatmaps from hand-made scenes, the count -> weight normalisation, and the saved format."""
import numpy as np
import pytest

from riskpred.risk import ROLE_MOVING_VEHICLE as V
from riskpred.risk import ROLE_OTHER as O
from riskpred.risk import ROLE_VRU as U
from riskpred.risk import (
    Grid,
    HeatmapConfig,
    InteractionLocation,
    build_heatmap,
    closest_interactions,
    load_heatmaps,
    normalize_counts,
    save_heatmaps,
)

# frame, x, y, role: a 100 m x 100 m map, 10 x 10 bins of 10 m
HAND_SCENE = [
    # frame 10: v(0,0)-u(3,4) is 5 m, v(48,50)-u(51,50) is 3 m -> the second wins
    (10, 0.0, 0.0, V), (10, 48.0, 50.0, V), (10, 3.0, 4.0, U), (10, 51.0, 50.0, U), (10, 50.0, 50.5, O),
    (20, 10.0, 10.0, V), (20, 12.0, 10.0, V),  # vehicles only: no interaction
    (30, 90.0, 10.0, V), (30, 95.0, 15.0, U), (30, 80.0, 10.0, U),  # 7.07 m beats 10 m
    (40, 5.0, 95.0, V), (40, 5.0, 99.0, U), (40, 5.0, 95.5, O),  # the 'other' road user is ignored
    (50, 150.0, 50.0, V), (50, 151.0, 50.0, U),  # off the map: counted as outside
    (60, 30.0, 30.0, U),  # VRU alone
]


def hand_scene(seed=0):
    rows = np.array(HAND_SCENE, dtype=np.float64)
    rows = rows[np.random.default_rng(seed).permutation(len(rows))]  # input order must not matter
    return rows[:, 0].astype(np.int64), rows[:, 1:3], rows[:, 3].astype(np.int8)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_hand_scene_vru_location(seed):
    frame_id, xy, role = hand_scene(seed)
    heat = build_heatmap("hand", frame_id, xy, role, (0.0, 100.0, 0.0, 100.0), HeatmapConfig(n_bins=10))
    expected = np.zeros((10, 10), dtype=np.int64)
    expected[5, 5] = 1  # VRU at (51, 50): row = y // 10, col = x // 10
    expected[1, 9] = 1  # VRU at (95, 15)
    expected[9, 0] = 1  # VRU at (5, 99)
    np.testing.assert_array_equal(heat.counts, expected)
    assert heat.meta["n_interactions"] == 4 and heat.meta["n_outside"] == 1
    assert heat.weights.max() == 10.0 and heat.weights.min() == 1.0
    assert heat.weights[5, 5] == 10.0 and heat.weights[0, 0] == 1.0


def test_hand_scene_midpoint_location():
    frame_id, xy, role = hand_scene()
    config = HeatmapConfig(n_bins=10, location=InteractionLocation.MIDPOINT)
    heat = build_heatmap("hand", frame_id, xy, role, (0.0, 100.0, 0.0, 100.0), config)
    expected = np.zeros((10, 10), dtype=np.int64)
    expected[5, 4] = 1  # midpoint (49.5, 50) falls west of the VRU's cell
    expected[1, 9] = 1  # (92.5, 12.5)
    expected[9, 0] = 1  # (5, 97)
    np.testing.assert_array_equal(heat.counts, expected)


def test_closest_pairs_match_brute_force():
    rng = np.random.default_rng(3)
    m = 600
    frame_id = rng.integers(0, 40, m)
    xy = rng.uniform(0, 200, (m, 2))
    role = rng.choice([O, V, U], m, p=[0.2, 0.5, 0.3]).astype(np.int8)
    # a tiny chunk bound forces many chunks; the result must not depend on it
    inter = closest_interactions(frame_id, xy, role, max_pairs_per_chunk=7)
    expected = {}
    for f in np.unique(frame_id):
        best = None
        for i in np.flatnonzero((frame_id == f) & (role == V)):
            for j in np.flatnonzero((frame_id == f) & (role == U)):
                d = np.hypot(*(xy[i] - xy[j]))
                if best is None or d < best[0]:
                    best = (d, i, j)
        if best is not None:
            expected[int(f)] = best
    assert inter.frame_id.tolist() == sorted(expected)
    for f, i, j, d in zip(inter.frame_id, inter.vehicle_index, inter.vru_index, inter.distance):
        assert (i, j) == expected[int(f)][1:]
        assert d == pytest.approx(expected[int(f)][0])


def test_no_pairs_gives_empty_heatmap():
    heat = build_heatmap("empty", np.array([1, 2]), np.zeros((2, 2)), np.array([V, V], np.int8), (0, 1, 0, 1))
    assert heat.counts.sum() == 0 and np.all(heat.weights == 1.0)


def test_bad_input_is_rejected():
    with pytest.raises(ValueError, match="role"):
        closest_interactions(np.array([0]), np.zeros((1, 2)), np.array([5]))
    with pytest.raises(ValueError, match="xy"):
        closest_interactions(np.array([0, 1]), np.zeros((3, 2)), np.array([1, 2]))


def test_normalize_counts_min_max():
    counts = np.array([[0, 5], [10, 2.5]])
    np.testing.assert_allclose(normalize_counts(counts), [[1.0, 5.5], [10.0, 3.25]])
    np.testing.assert_allclose(normalize_counts([2, 4, 6], low=0.0, high=1.0), [0.0, 0.5, 1.0])
    cube = np.arange(24.0).reshape(2, 3, 4)
    out = normalize_counts(cube)
    assert out.shape == cube.shape and out.min() == 1.0 and out.max() == 10.0


def test_normalize_counts_all_equal_is_low_everywhere():
    np.testing.assert_array_equal(normalize_counts(np.full((3, 3), 7.0)), np.ones((3, 3)))
    np.testing.assert_array_equal(normalize_counts(np.zeros(4), low=2.0, high=5.0), np.full(4, 2.0))
    assert normalize_counts(np.zeros(0)).shape == (0,)


def test_normalize_counts_errors():
    with pytest.raises(ValueError, match="finite"):
        normalize_counts([1.0, np.nan])
    with pytest.raises(ValueError, match="low <= high"):
        normalize_counts([1.0, 2.0], low=3.0, high=1.0)


def test_grid_cells_and_edges():
    grid = Grid(10.0, 20.0, -5.0, 5.0, n_x=4, n_y=2)
    row, col, inside = grid.cell_index(np.array([[10.0, -5.0], [20.0, 5.0], [12.6, 0.1], [9.99, 0.0],
                                                 [np.nan, 0.0]]))
    assert row.tolist()[:3] == [0, 1, 1] and col.tolist()[:3] == [0, 3, 1]
    assert inside.tolist() == [True, True, True, False, False]


def test_save_load_round_trip(tmp_path):
    frame_id, xy, role = hand_scene()
    heat = build_heatmap("hand", frame_id, xy, role, (0.0, 100.0, 0.0, 100.0), HeatmapConfig(n_bins=10))
    path = save_heatmaps({"hand": heat}, tmp_path / "heat.npz")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["heat.npz"]  # no temp file left
    back = load_heatmaps(path)["hand"]
    assert back.grid == heat.grid and back.location == "vru" and back.meta == heat.meta
    np.testing.assert_array_equal(back.counts, heat.counts)
    np.testing.assert_array_equal(back.weights, heat.weights)
    with pytest.raises(FileNotFoundError, match="missing.npz"):
        load_heatmaps(tmp_path / "missing.npz")


def test_the_default_heatmap_has_the_papers_100_by_100_bins_weighted_1_to_10():
    frame_id, xy, role = hand_scene()
    heat = build_heatmap("hand", frame_id, xy, role, (0.0, 100.0, 0.0, 100.0))
    assert heat.counts.shape == heat.weights.shape == (100, 100)  # bins of 1 m here
    assert heat.counts[50, 51] == 1 and heat.weights[50, 51] == 10.0  # the VRU at (51, 50)
    assert heat.weights.min() == 1.0
