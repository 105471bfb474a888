"""The sampled ETH/UCY evaluation with and without huge pages for torch's large tensors.

``riskpred`` sets ``THP_MEM_ALLOC_ENABLE=1`` (riskpred/runtime/allocator.py): torch
then puts allocations of 2 MB and more on transparent huge pages, so the
per-step tensors of 2000 samples fault in 2 MiB at a time instead of 4 KiB.
torch reads the variable once per process, so each timing is a child process,
``off`` (0) and ``on`` (1) alternating, all in this one command. Each child
evaluates a committed checkpoint (``results/eth_ucy/<scene>``) with the
protocol's samples (best-of-20, KDE NLL from 2000) on every ``--batch-stride``-th
batch and reports its wall time, CPU times, minor page faults and a digest of
its per-agent numbers; the digests of ``off`` and ``on`` must agree.

    .venv/bin/python bench/bench_huge_pages.py [--scene zara1] [--threads 2] [--repeats 3] [--batch-stride 1]
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys

from riskpred.runtime import paths
from riskpred.runtime.allocator import HUGE_PAGES_VARIABLE

CHILD = """
import hashlib, json, resource, sys, time, torch
from riskpred.experiments.config import EthUcyEvalConfig
from riskpred.experiments.eth_ucy_eval import evaluate_eth_ucy
from riskpred.training.checkpoints import load_model
run, scene, threads, stride = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
torch.set_num_threads(threads)
model, _ = load_model(run)
cfg = EthUcyEvalConfig(best_of=20, kde_samples=2000, batch_stride=stride)
before, t0 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
table = evaluate_eth_ucy(model.eval(), scene, cfg, progress=False)
wall, after = time.perf_counter() - t0, resource.getrusage(resource.RUSAGE_SELF)
numbers = table[["ade", "fde", "ade_best", "fde_best", "kde_nll"]].astype("float64").to_numpy()
print(json.dumps({"wall": wall, "user": after.ru_utime - before.ru_utime, "sys": after.ru_stime - before.ru_stime,
                  "minflt": after.ru_minflt - before.ru_minflt, "agents": len(table),
                  "digest": hashlib.sha256(numbers.tobytes()).hexdigest()[:16]}))
"""


def child(value: str, run: str, scene: str, threads: int, stride: int) -> dict:
    env = {**os.environ, HUGE_PAGES_VARIABLE: value}
    done = subprocess.run([sys.executable, "-c", CHILD, run, scene, str(threads), str(stride)], env=env,
                          capture_output=True, text=True)
    if done.returncode:
        raise SystemExit(f"child ({HUGE_PAGES_VARIABLE}={value}) failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="zara1")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--batch-stride", type=int, default=1)
    args = ap.parse_args()
    run = paths.REPO_ROOT / "results" / "eth_ucy" / args.scene
    if not (run / "checkpoints").is_dir():
        raise SystemExit(f"{run}/checkpoints: missing; expected a committed ETH/UCY run of scene {args.scene!r}")
    results = {"off": [], "on": []}
    for _ in range(args.repeats):
        for label, value in (("off", "0"), ("on", "1")):
            results[label].append(child(value, str(run), args.scene, args.threads, args.batch_stride))
    digests = {r["digest"] for rs in results.values() for r in rs}
    print(f"sampled evaluation of results/eth_ucy/{args.scene} (best-of-20, KDE NLL from 2000 samples), "
          f"{results['off'][0]['agents']} agents (batch stride {args.batch_stride}), torch threads "
          f"{args.threads}, {args.repeats} repeats each, alternating")
    print(f"{'huge pages':10s} {'min s':>7s} {'median s':>9s} {'max s':>7s} {'user s':>7s} {'sys s':>7s} "
          f"{'minor faults':>13s}")
    for label, rs in results.items():
        walls = [r["wall"] for r in rs]
        print(f"{label:10s} {min(walls):7.1f} {statistics.median(walls):9.1f} {max(walls):7.1f} "
              f"{statistics.median(r['user'] for r in rs):7.1f} {statistics.median(r['sys'] for r in rs):7.1f} "
              f"{statistics.median(r['minflt'] for r in rs):13.0f}")
    ratios = [off["wall"] / on["wall"] for off, on in zip(results["off"], results["on"])]
    print(f"off / on wall time, per alternating pair: min {min(ratios):.2f}, median {statistics.median(ratios):.2f}, "
          f"max {max(ratios):.2f}")
    print(f"per-agent numbers identical in all {2 * args.repeats} runs: {len(digests) == 1}")
    return 0 if len(digests) == 1 else 1


if __name__ == "__main__":
    raise SystemExit(main())
