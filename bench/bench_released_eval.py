"""Wall time of the ETH/UCY evaluation with the released weights.

riskpred's pedestrian "most likely" (mode of the full 25-latent mixture,
vectorised grid search) on the released weights' test splits, end to end
(data loading, batching, prediction, errors), checked against the original's
per-agent reference where one exists. With ``--samples`` the timed
evaluation is the sampled one instead: 2000 samples per agent, best-of-20
ADE/FDE and the KDE NLL, with a roofline line (``bench/roofline.py``). For the original beside it, in one run, see
``bench/bench_vs_original.py``.

    .venv/bin/python bench/bench_released_eval.py [--scenes zara1 eth] [--threads 1] [--repeats 3] [--samples]
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch

from riskpred.experiments.config import EthUcyEvalConfig
from riskpred.experiments.eth_ucy_eval import compare_to_reference, evaluate_eth_ucy
from riskpred.runtime import paths
from riskpred.training.checkpoints import load_model
from riskpred.training.import_weights import import_released_models

sys.path.insert(0, str(Path(__file__).resolve().parent))
from roofline import counted_flops, matmul_gflops, roofline_line  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="+", default=["zara1"])
    ap.add_argument("--mode", default="full_dist_mode", choices=["full_dist_mode", "most_likely_z"])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--samples", action="store_true",
                    help="time the sampled evaluation (2000 samples, best-of-20, KDE NLL) instead")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    weights = paths.shared_data() / "trajectron_weights"
    if not weights.is_dir():
        raise SystemExit(f"released weights not found at {weights} "
                         "(run riskpred fetch-data, or set RISKPRED_SHARED_DATA)")
    rows, lines = [], []
    with tempfile.TemporaryDirectory() as tmp:
        dirs = import_released_models(weights, tmp, args.scenes)
        for scene in args.scenes:
            model, _ = load_model(dirs[scene], device=args.device)
            cfg = EthUcyEvalConfig(mode=args.mode, device=args.device, best_of=20 if args.samples else 0,
                                   kde_samples=2000 if args.samples else 0)
            times, table = [], None
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                table = evaluate_eth_ucy(model, scene, cfg, progress=False)
                times.append(time.perf_counter() - t0)
            ref = weights / "reference" / f"ml_{scene}.csv"
            share = compare_to_reference(table, ref)["share_fde_within_tol"] if ref.is_file() else float("nan")
            rows.append((scene, len(table), min(times), statistics.median(times), max(times), share))
            if args.samples:
                flops = counted_flops(lambda: evaluate_eth_ucy(model, scene, cfg, progress=False))
                lines.append(roofline_line(f"{scene} sampled evaluation", flops, statistics.median(times),
                                           matmul_gflops()))
    what = "2000 samples + best-of-20 + KDE NLL" if args.samples else f"most likely ({args.mode})"
    print(f"{what}, torch threads {args.threads}, device {args.device}, {args.repeats} repeats")
    print(f"{'scene':8s} {'agents':>7s} {'min s':>8s} {'median s':>9s} {'max s':>8s} {'FDE<=0.02':>10s}")
    for scene, n, lo, med, hi, share in rows:
        print(f"{scene:8s} {n:7d} {lo:8.2f} {med:9.2f} {hi:8.2f} {share:10.4f}")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
