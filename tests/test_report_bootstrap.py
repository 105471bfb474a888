"""The paired bootstrap's interval against the percentiles of its own resamples, redrawn by hand."""
import zlib

import numpy as np
import pytest

from riskpred.report.bootstrap import BootstrapConfig, interval_side, paired_bootstrap


def _assert_interval(res, means, quantiles):
    """``res``'s ends are the ``quantiles`` of ``means``, up to the rounding of 1 - confidence."""
    np.testing.assert_allclose([res.low, res.high], np.quantile(means, quantiles), rtol=1e-13, atol=0)


def _resample_means(diff: np.ndarray, n_resamples: int, seed: int, key: str) -> np.ndarray:
    """The resample means as ``paired_bootstrap`` draws them: one block of
    [n_resamples, n] indices from a generator seeded by (seed, crc32(key))."""
    rng = np.random.default_rng([seed, zlib.crc32(key.encode())])
    idx = rng.integers(0, diff.size, size=(n_resamples, diff.size), dtype=np.int32)
    return diff[idx].sum(axis=1) / diff.size


def test_the_default_interval_is_the_95_percent_percentile_interval_of_2000_resamples():
    diff = np.random.default_rng(4).normal(-0.1, 0.5, 60)
    res = paired_bootstrap(diff, key="cell")
    means = _resample_means(diff, 2000, 0, "cell")
    _assert_interval(res, means, [0.025, 0.975])
    assert res.mean == diff.mean() and res.n == 60
    # the level is the config's: 90 % is the 5th to the 95th percentile of the same resamples
    res90 = paired_bootstrap(diff, BootstrapConfig(confidence=0.90), key="cell")
    _assert_interval(res90, means, [0.05, 0.95])
    assert res.low < res90.low < res90.high < res.high


def test_another_seed_or_key_draws_other_resamples():
    diff = np.random.default_rng(4).normal(-0.1, 0.5, 60)
    res = paired_bootstrap(diff, BootstrapConfig(n_resamples=500, seed=3), key="other")
    means = _resample_means(diff, 500, 3, "other")
    _assert_interval(res, means, [0.025, 0.975])
    assert res.low != paired_bootstrap(diff, key="cell").low


def test_nonfinite_differences_are_left_out_and_one_example_gives_a_point():
    res = paired_bootstrap([0.3, np.nan, np.inf])
    assert (res.mean, res.low, res.high, res.n) == (0.3, 0.3, 0.3, 1)
    with pytest.raises(ValueError, match="confidence must lie in"):
        paired_bootstrap([1.0], BootstrapConfig(confidence=1.0))


def test_interval_side():
    assert (interval_side(-0.3, -0.1), interval_side(0.1, 0.3), interval_side(-0.1, 0.1)) == (-1, 1, 0)
    assert interval_side(0.0, 0.2) == 0 and interval_side(np.nan, 1.0) == 0  # 0 on its edge: not excluded
