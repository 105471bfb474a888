"""Time the sample-city build (fresh builds into temp folders) and the reuse check.

    .venv/bin/python bench/bench_sample_city.py [--repeats 3] [--seed 0]

Prints one table: stage, min / median / max seconds over the repeats.
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from riskpred.data.sample_city import build_sample_city


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    fresh, reuse, loading = [], [], []
    for _ in range(args.repeats):
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "sample_city"
            start = time.perf_counter()
            summary = build_sample_city(out, seed=args.seed)
            fresh.append(time.perf_counter() - start)
            start = time.perf_counter()
            build_sample_city(out, seed=args.seed)
            reuse.append(time.perf_counter() - start)
            from nuscenes.nuscenes import NuScenes
            start = time.perf_counter()
            NuScenes(summary["version"], summary["dataroot"], verbose=False)
            loading.append(time.perf_counter() - start)
    print(f"{'stage':28s} {'min s':>8s} {'median s':>9s} {'max s':>8s}")
    for name, times in (("fresh build", fresh), ("reuse check", reuse), ("NuScenes(...) load", loading)):
        print(f"{name:28s} {min(times):8.2f} {statistics.median(times):9.2f} {max(times):8.2f}")


if __name__ == "__main__":
    main()
