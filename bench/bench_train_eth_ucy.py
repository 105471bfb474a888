"""End-to-end training throughput on a real ETH/UCY split, as the original was timed.

Examples per second of the whole training loop (shuffled, rotation-augmented
batch assembly from the scene arrays, forward, backward, gradient clipping,
Adam) with the ETH/UCY attention-radius-3 config at batch 256, over
``--batches`` batches after two warm-up batches, repeated. For the original
Trajectron++ beside it, in one run, see ``bench/bench_vs_original.py``.

    .venv/bin/python bench/bench_train_eth_ucy.py [--scene zara1] [--threads 2] [--batches 30] [--repeats 3]
"""
from __future__ import annotations

import argparse
import itertools
import statistics
import time

import torch

from riskpred.data.config import eth_ucy_config
from riskpred.data.eth_ucy import load_eth_ucy
from riskpred.data.examples import ExampleBuilder, iterate_batches
from riskpred.model.config import ModelConfig
from riskpred.model.trajectron import Trajectron
from riskpred.runtime import paths
from riskpred.training.config import TrainConfig
from riskpred.training.loop import make_optimizers, train_step


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="zara1")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--batches", type=int, default=30)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    config = eth_ucy_config()
    root = paths.shared_data() / "eth_ucy"
    if not root.is_dir():
        raise SystemExit(f"ETH/UCY not found at {root} (run riskpred fetch-data, or set RISKPRED_SHARED_DATA)")
    scenes, _ = load_eth_ucy(root, args.scene, "train", config)
    builder = ExampleBuilder(scenes, "PEDESTRIAN", config)
    torch.manual_seed(0)
    model = Trajectron(ModelConfig.eth_ucy())
    opts, scheds = make_optimizers(model, TrainConfig.eth_ucy())
    model.train()
    rates = []
    for repeat in range(args.repeats):
        batches = iterate_batches(scenes, "PEDESTRIAN", config, 256, shuffle=True, seed=repeat, augment=True,
                                  builder=builder)
        for batch in itertools.islice(batches, 2):  # warm-up
            train_step(model, batch, opts, scheds, 1.0)
        examples, start = 0, time.perf_counter()
        for batch in itertools.islice(batches, args.batches):
            train_step(model, batch, opts, scheds, 1.0)
            examples += batch.size
        rates.append(examples / (time.perf_counter() - start))
    lo, med, hi = min(rates), statistics.median(rates), max(rates)
    print(f"training on {args.scene} train ({len(builder.index())} examples per epoch), batch 256, "
          f"torch threads {args.threads}, {args.batches} batches x {args.repeats} repeats")
    print(f"{'':24s} {'min':>8s} {'median':>8s} {'max':>8s}")
    print(f"{'riskpred examples/s':24s} {lo:8.0f} {med:8.0f} {hi:8.0f}")
    print(f"epoch of {len(builder.index())} examples: {len(builder.index()) / med:.0f} s at the median rate")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
