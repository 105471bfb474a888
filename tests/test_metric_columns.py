"""The per-example metric columns: the standard ones are consistent with the
paper's, and the off-road test reads the scene raster as the model does."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import torch

from riskpred.experiments.metric_columns import (
    MIN_K,
    OFF_ROAD_MARGIN_CELLS,
    STANDARD_COLUMNS,
    DrivableMasks,
    horizon_columns,
    off_road_shares,
)
from riskpred.metrics import ade, fde


def _draws(seed=0, s=20, b=6, t=8):
    g = torch.Generator().manual_seed(seed)
    truth = torch.cumsum(torch.randn(b, t, 2, generator=g, dtype=torch.float64), dim=1)
    samples = truth[None] + 2.0 * torch.randn(s, b, t, 2, generator=g, dtype=torch.float64)
    ml = truth + 0.5 * torch.randn(b, t, 2, generator=g, dtype=torch.float64)
    return ml, samples, truth


def test_standard_columns_are_consistent_with_the_paper_columns():
    ml, samples, truth = _draws()
    cols = horizon_columns(ml, samples, truth, truth.clone(), 6, 20, None)
    assert set(STANDARD_COLUMNS) <= set(cols)
    np.testing.assert_allclose(cols["min_ade_1"], ade(samples[0, :, :6], truth[:, :6]).numpy())
    np.testing.assert_allclose(cols["min_fde_1"], fde(samples[0, :, :6], truth[:, :6]).numpy())
    for metric in ("ade", "fde"):
        ks = [cols[f"min_{metric}_{k}"] for k in MIN_K] + [cols[f"{metric}_best"]]  # best of 20 last
        assert all((a >= b).all() for a, b in zip(ks, ks[1:]))
        assert (ks[0] > ks[-1]).any()  # more draws do help somewhere
    misses = [cols[f"miss_{k}"] for k in MIN_K]
    assert all((a >= b).all() for a, b in zip(misses, misses[1:]))
    assert set(np.unique(np.concatenate(misses))) <= {0.0, 1.0}
    np.testing.assert_allclose(cols["fde_cv"], 0.0)  # the constant-velocity path given here is the truth
    assert np.isnan(cols["off_road"]).all() and np.isnan(cols["off_road_ml"]).all()  # no map given


def test_off_road_share_reads_the_scene_raster_with_the_originals_margin():
    res = 2.0  # px per metre
    raster = np.zeros((3, 100, 60), np.uint8)  # [C, X, Y]: road where x < 30 m (60 px)
    raster[0, :60, :] = 255
    scenes = [SimpleNamespace(map_vehicle=raster, map_resolution=res), SimpleNamespace(map_vehicle=None)]
    masks = DrivableMasks(scenes)
    edge = 30.0 - 4 / res  # the grown obstacle starts here (m): Trajectron++'s margin of 4 cells
    assert OFF_ROAD_MARGIN_CELLS == 4
    xs = [10.0, edge - 0.25, edge + 0.25, 40.0]  # well inside, just inside, inside the margin, off the road
    paths = torch.zeros(len(xs), 2, 3, 2, dtype=torch.float64)  # [S, B, T, 2]
    for i, x in enumerate(xs):
        paths[i, :, -1] = torch.tensor([x, 10.0])  # the last step decides
    shares = off_road_shares(paths, torch.tensor([0, 1]), scenes, masks)
    assert shares[0] == 0.5  # the margin point and the off-road point violate
    assert np.isnan(shares[1])  # a scene without a vehicle raster
    one = off_road_shares(paths[:1], torch.tensor([0, 0]), scenes, masks)
    np.testing.assert_array_equal(one, [0.0, 0.0])


def test_a_miss_is_a_largest_pointwise_error_of_two_metres_or_more():
    """The challenge's MissRateTopK_2 by hand: one example per largest
    pointwise error (m), reached at a middle step while the final step is hit."""
    largest = [1.5, 1.99, 2.0, 2.5]
    truth = torch.zeros(len(largest), 6, 2, dtype=torch.float64)
    path = truth.clone()
    path[:, 2, 0] = torch.tensor(largest, dtype=torch.float64)
    samples = path[None].expand(10, -1, -1, -1).clone()  # [S=10, B, T, 2]: every sample the same path
    cols = horizon_columns(path, samples, truth, truth.clone(), 6, 10, None)
    for name in ("miss_ml", "miss_1", "miss_5", "miss_10"):
        np.testing.assert_array_equal(cols[name], [0.0, 0.0, 1.0, 1.0], err_msg=name)
    np.testing.assert_array_equal(cols["fde_ml"], 0.0)  # the final step alone would never miss
    # one sample within 2 m among the first 5 (not the first one): a hit from k = 5 on
    samples[3, 3, 2, 0] = 1.0
    cols = horizon_columns(path, samples, truth, truth.clone(), 6, 10, None)
    assert (cols["miss_1"][3], cols["miss_5"][3], cols["miss_10"][3]) == (1.0, 0.0, 0.0)
    assert MIN_K == (1, 5, 10)  # the challenge's k
