"""Metrics against hand computation, brute-force loops and scipy.stats.gaussian_kde."""
import numpy as np
import pytest
import torch
from scipy.stats import gaussian_kde

from riskpred.metrics import (
    ade,
    ade_best_of_n,
    ade_most_likely,
    fde,
    fde_best_of_n,
    fde_most_likely,
    kde_log_density,
    kde_nll,
    miss,
    road_violation_rate,
)


def test_ade_fde_by_hand():
    truth = np.zeros((1, 3, 2))
    pred = np.array([[[3.0, 4.0], [0.0, 1.0], [6.0, 8.0]]])  # errors 5, 1, 10
    assert ade(pred, truth) == pytest.approx([16 / 3])
    assert fde(pred, truth) == pytest.approx([10.0])
    assert isinstance(ade_most_likely(torch.tensor(pred), torch.tensor(truth)), torch.Tensor)
    assert fde_most_likely(pred, truth) == pytest.approx([10.0])


def test_best_of_n_is_chosen_independently_per_agent():
    rng = np.random.default_rng(0)
    samples, truth = rng.normal(size=(20, 7, 6, 2)), rng.normal(size=(7, 6, 2))
    want_ade, want_fde = np.empty(7), np.empty(7)
    for b in range(7):  # the original: per agent, min over samples of each error separately
        errs = [np.linalg.norm(samples[s, b] - truth[b], axis=-1) for s in range(20)]
        want_ade[b] = min(e.mean() for e in errs)
        want_fde[b] = min(e[-1] for e in errs)
    np.testing.assert_allclose(ade_best_of_n(samples, truth), want_ade)
    np.testing.assert_allclose(fde_best_of_n(samples, truth), want_fde)
    # the two minima come from different samples for some agent in this draw
    arg_ade = np.linalg.norm(samples - truth, axis=-1).mean(-1).argmin(0)
    arg_fde = np.linalg.norm(samples - truth, axis=-1)[..., -1].argmin(0)
    assert (arg_ade != arg_fde).any()


def scipy_kde_nll(samples, truth):
    s, b, t, _ = samples.shape
    out = np.empty(b)
    for i in range(b):
        lp = [max(gaussian_kde(samples[:, i, k].T).logpdf(truth[i, k])[0], -20.0) for k in range(t)]
        out[i] = -np.mean(lp)
    return out


@pytest.mark.parametrize("n_samples", [50, 2000])
def test_kde_nll_equals_scipy(n_samples):
    rng = np.random.default_rng(n_samples)
    b, t = 6, 5
    scale = rng.uniform(0.05, 3.0, (1, b, t, 2))
    shear = rng.normal(size=(1, b, t, 1))
    z = rng.normal(size=(n_samples, b, t, 2))
    samples = np.stack([z[..., 0], z[..., 1] + shear[..., 0] * z[..., 0]], -1) * scale + rng.normal(size=(b, t, 2))
    truth = rng.normal(size=(b, t, 2)) * 2
    truth[0, 0] += 100.0  # far away: clipped at -20
    want = scipy_kde_nll(samples, truth)
    got = kde_nll(torch.tensor(samples, dtype=torch.float32), torch.tensor(truth, dtype=torch.float32))
    np.testing.assert_allclose(got.numpy(), want, atol=1e-3)
    np.testing.assert_allclose(kde_nll(samples, truth), want, atol=1e-9)
    assert kde_log_density(samples, truth)[0, 0] == -20.0


def test_kde_chunking_does_not_change_the_result():
    rng = np.random.default_rng(5)
    samples, truth = rng.normal(size=(40, 9, 3, 2)), rng.normal(size=(9, 3, 2))
    np.testing.assert_allclose(kde_log_density(samples, truth, max_elements=1),
                               kde_log_density(samples, truth), rtol=1e-12)


def test_kde_singular_samples_give_nan():
    samples = np.zeros((10, 2, 1, 2))
    samples[:, 1, 0] = np.random.default_rng(0).normal(size=(10, 2))
    out = kde_nll(samples, np.zeros((2, 1, 2)))
    assert np.isnan(out[0]) and np.isfinite(out[1])


def test_road_violation_rate_on_a_hand_raster():
    # 4 x 4 cells of 1 m from origin (10, 20); the west column (col 0) is off-road
    drivable = np.ones((4, 4), bool)
    drivable[:, 0] = False
    base = np.array([[11.5, 20.5], [12.5, 21.5]])  # on road
    samples = np.stack([
        np.stack([base, base]),  # agent 0 and 1 both on road
        np.stack([base, [[10.5, 20.5], [12.5, 21.5]]]),  # agent 1 touches col 0
        np.stack([[[11.5, 20.5], [15.5, 21.5]], base]),  # agent 0 leaves the raster (x = 15.5)
    ])  # [S=3, B=2, T=2, 2]
    np.testing.assert_allclose(road_violation_rate(samples, drivable, (10.0, 20.0), 1.0), [1 / 3, 1 / 3])
    np.testing.assert_allclose(road_violation_rate(samples, drivable, (10.0, 20.0), 1.0,
                                                   outside_is_violation=False), [0.0, 1 / 3])
    # a one-cell margin makes col 1 off-road too: every sample of both agents touches it
    np.testing.assert_allclose(road_violation_rate(samples, drivable, (10.0, 20.0), 1.0, margin_cells=1), [1.0, 1.0])
    tensor_rate = road_violation_rate(torch.tensor(samples), torch.tensor(drivable), (10.0, 20.0), 1.0)
    assert isinstance(tensor_rate, torch.Tensor) and torch.allclose(tensor_rate, torch.tensor([1 / 3, 1 / 3]).double())


def test_shape_errors_are_clear():
    with pytest.raises(ValueError, match=r"samples must have shape \[S, B, T, 2\]"):
        kde_nll(np.zeros((3, 4, 2)), np.zeros((3, 4, 2)))
    with pytest.raises(ValueError, match="does not end in truth's shape"):
        ade(np.zeros((2, 5, 2)), np.zeros((2, 4, 2)))


def test_errors_cover_only_the_valid_steps_of_a_future_that_ends():
    """As the original prunes NaN futures: ADE over each agent's known steps, FDE at its last one; the
    best-of-N variants take the same per-sample errors."""
    from riskpred.metrics import valid_steps

    truth = torch.zeros(2, 3, 2)
    truth[1, 2] = float("nan")  # second agent: 2 valid steps
    pred = torch.tensor([[[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]]] * 2)
    valid = valid_steps(torch.tensor([3, 2]), 3)
    assert valid.tolist() == [[True, True, True], [True, True, False]]
    assert torch.allclose(ade(pred, truth, valid), torch.tensor([2.0, 1.5], dtype=torch.float64))
    assert torch.allclose(fde(pred, truth, valid), torch.tensor([3.0, 2.0], dtype=torch.float64))
    samples = torch.stack([pred, pred + 1.0])  # [S=2, B, T, 2]: the first sample is the better one
    assert torch.allclose(ade_best_of_n(samples, truth, valid), ade(pred, truth, valid))
    assert torch.allclose(fde_best_of_n(samples, truth, valid), fde(pred, truth, valid))
    assert torch.isnan(ade(pred, truth)).any()  # without the mask a NaN truth step is an error


def test_min_k_and_miss_equal_the_nuscenes_devkit():
    """minADE_k / minFDE_k (best-of-N over the first k) and the miss flag against
    the devkit's own challenge metrics, with probabilities that rank the
    predictions in their order (so its top k are our first k)."""
    from nuscenes.eval.prediction import metrics as devkit

    rng = np.random.default_rng(3)
    samples = rng.normal(scale=1.5, size=(10, 7, 12, 2))  # [S, B, T, 2]
    truth = rng.normal(size=(7, 12, 2))
    truth[2] = samples[4, 2] + 0.1  # one example hit within 2 m by its fifth prediction only
    probs = np.linspace(1.0, 0.1, 10)
    for b in range(7):
        stacked = devkit.stack_ground_truth(truth[b], 10)
        d_miss = devkit.miss_rate_top_k(samples[:, b], stacked, probs, 2.0)[0]  # [S] over top k
        d_ade = devkit.min_ade_k(samples[:, b], stacked, probs)[0]
        d_fde = devkit.min_fde_k(samples[:, b], stacked, probs)[0]
        for k in (1, 5, 10):
            assert miss(samples[:k], truth)[b] == float(d_miss[k - 1])
            np.testing.assert_allclose(ade_best_of_n(samples[:k], truth)[b], d_ade[k - 1], rtol=1e-12)
            np.testing.assert_allclose(fde_best_of_n(samples[:k], truth)[b], d_fde[k - 1], rtol=1e-12)
    assert miss(samples[:4], truth)[2] == 1.0 and miss(samples[:5], truth)[2] == 0.0


def test_miss_reads_only_the_valid_steps():
    truth = np.zeros((1, 4, 2))
    truth[0, 3] = np.nan  # the track ends after three steps
    pred = np.zeros((1, 1, 4, 2))
    pred[0, 0, 3] = 50.0  # far off where there is no truth
    valid = torch.tensor([[True, True, True, False]])
    assert miss(pred, truth, valid=valid)[0] == 0.0
    pred[0, 0, 2] = 2.0
    assert miss(pred, truth, valid=valid)[0] == 1.0  # exactly the tolerance counts as a miss


def test_miss_tolerance_is_two_metres_by_default():
    truth = np.zeros((4, 3, 2))
    pred = np.zeros((1, 4, 3, 2))
    pred[0, :, 1, 1] = [1.5, 1.99, 2.0, 2.5]  # the largest pointwise error, at the middle step
    np.testing.assert_array_equal(miss(pred, truth), [0.0, 0.0, 1.0, 1.0])
