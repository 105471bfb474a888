"""Paired bootstrap confidence intervals of a mean difference, vectorized over resamples."""
from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np


@dataclass
class BootstrapConfig:
    n_resamples: int = 2000  # bootstrap replicates
    confidence: float = 0.95  # two-sided percentile interval
    seed: int = 0  # combined with a per-cell key, so every cell is reproducible on its own
    max_elements: int = 4_000_000  # resamples * n drawn per block, bounds memory


@dataclass
class BootstrapResult:
    mean: float  # mean paired difference
    low: float  # lower end of the percentile interval
    high: float  # upper end
    n: int  # paired examples


def paired_bootstrap(diff, config: BootstrapConfig | None = None, key: str = "") -> BootstrapResult:
    """Percentile CI of ``mean(diff)``, ``diff`` [n] the per-example differences of matched examples.

    Examples are resampled with replacement (the pairs stay together because
    the difference is taken first). ``key`` names the cell: the generator is
    seeded by (seed, crc32(key)). n = 0 gives NaNs; n = 1 a zero-width interval.
    """
    config = config or BootstrapConfig()
    if not 0.0 < config.confidence < 1.0:
        raise ValueError(f"bootstrap confidence must lie in (0, 1), got {config.confidence}")
    diff = np.asarray(diff, dtype=np.float64).ravel()
    diff = diff[np.isfinite(diff)]
    n = diff.size
    if n == 0:
        return BootstrapResult(float("nan"), float("nan"), float("nan"), 0)
    rng = np.random.default_rng([config.seed, zlib.crc32(key.encode())])
    per_block = max(1, config.max_elements // n)
    means = np.empty(config.n_resamples)
    for lo in range(0, config.n_resamples, per_block):  # blocks of replicates, each vectorized
        hi = min(lo + per_block, config.n_resamples)
        idx = rng.integers(0, n, size=(hi - lo, n), dtype=np.int32)  # [R_block, n] resampled examples
        means[lo:hi] = diff[idx].sum(axis=1) / n  # [R_block]
    alpha = 1.0 - config.confidence
    low, high = np.quantile(means, [alpha / 2, 1 - alpha / 2])
    return BootstrapResult(float(diff.mean()), float(low), float(high), n)


def interval_side(low: float, high: float) -> int:
    """Where a difference interval [low, high] lies: -1 wholly below 0, +1
    wholly above, 0 when it holds 0 or is not finite (the verdicts of the claims
    check and of the constant-velocity check both read it)."""
    if not (np.isfinite(low) and np.isfinite(high)):
        return 0
    return -1 if high < 0 else 1 if low > 0 else 0
