"""Training throughput on the sample city, this tree against an earlier commit, in one command.

What is timed is what an epoch of ``riskpred train`` does per batch: the
study's own batch stream (``experiments.study._train_batches``: the
shuffled, rotation-augmented, frequency-multiplied training examples of one
node type, built by that code's ``ExampleBuilder`` -- map patches included --
and weighted by the baseline scheme, with whatever batch prefetching that
code's ``ExperimentConfig`` defaults to) and one ``train_step`` per batch
(annealers, loss, backward, gradient clipping, Adam), at the city profile's
model. ``--batches`` batches are timed after two warm-up batches;
examples/s = examples / wall time. ``--work build`` times the batch stream
alone, without prefetching and without a model: what assembling the batches
(histories, neighbours, rotated map patches) costs a process that also
trains, as each of the study's runs side by side on a two-core machine does.

Each code runs in its own process: the working tree, and ``--before REV``
exported with ``git archive`` into a temporary folder (its package on
``PYTHONPATH``). With ``--numerics`` instead of ``--before``, the two codes are
this tree twice: with native numerics and with ``--portable-numerics``'s
(``riskpred.runtime.numerics.PORTABLE_CPU_NUMERICS``: torch, MKL and oneDNN capped at
AVX2), what the capped training of the study costs on this CPU. The two
alternate ``--repeats`` times; both read the same cached sample city
(``RISKPRED_CACHE``, default ``cache/``). The table gives
min / median / max per code and the ratio of the medians, then a roofline
line for this tree's step (``bench/roofline.py``: its matrix-product FLOPs,
counted on one more batch, against the matmul peak each worker measured).

    .venv/bin/python bench/bench_city_train.py (--before REV | --numerics) [--work train|build] \\
        [--node-type VEHICLE] [--threads 1] [--batches 10] [--repeats 3]

Needs the sample city (``make sample``).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "bench"))
from roofline import counted_flops, matmul_gflops, roofline_line  # noqa: E402


def worker(node_type: str, threads: int, batches: int, work: str = "train") -> dict:
    """Runs inside the code under test: examples/s of ``batches`` training
    batches (``work="train"``), or of building them (``"build"``)."""
    import itertools
    import time

    import torch

    from riskpred.data.config import nuscenes_config
    from riskpred.data.examples import ExampleBuilder
    from riskpred.experiments import study
    from riskpred.experiments.config import ExperimentConfig
    from riskpred.experiments.data import load_experiment_data
    from riskpred.model.trajectron import Trajectron
    from riskpred.training.config import TrainConfig
    from riskpred.training.loop import make_optimizers, train_step

    torch.set_num_threads(threads)
    try:
        data = load_experiment_data()  # the sample city
    except TypeError:  # a --before commit whose entry point takes the dataroot and version
        data = load_experiment_data(None, "v1.0-sumo")
    data_config = nuscenes_config()
    cfg = ExperimentConfig(node_types=(node_type,), **({"prefetch_batches": 0} if work == "build" else {}))
    builders = {node_type: ExampleBuilder(data.train_scenes, node_type, data_config)}
    stream = study._train_batches(data.train_scenes, {}, data_config, cfg, builders)(1)
    if work == "build":
        next(iter(stream))  # warm-up
        start = time.perf_counter()
        examples = sum(batch.size for batch in itertools.islice(stream, batches))
        seconds = time.perf_counter() - start
        return {"examples": examples, "seconds": seconds, "examples_per_s": examples / seconds}
    torch.manual_seed(0)
    model = Trajectron(cfg.model)
    model.train()
    train_cfg = TrainConfig.int_ee_me()
    opts, scheds = make_optimizers(model, train_cfg)
    for batch in itertools.islice(stream, 2):  # warm-up
        train_step(model, batch, opts, scheds, train_cfg.grad_clip)
    examples, start = 0, time.perf_counter()
    for batch in itertools.islice(stream, batches):
        train_step(model, batch, opts, scheds, train_cfg.grad_clip)
        examples += batch.size
    seconds = time.perf_counter() - start
    flops = counted_flops(lambda: train_step(model, next(iter(stream)), opts, scheds, train_cfg.grad_clip))
    return {"examples": examples, "seconds": seconds, "examples_per_s": examples / seconds,
            "step_flops": flops, "step_s": seconds / batches, "peak_gflops": matmul_gflops()}


def run_code(root: Path, args, pinned: dict[str, str]) -> dict:
    """One worker process on the code in ``root``, with the numerics variables of ``pinned``
    (those left empty are removed from the environment: the native numerics)."""
    env = {name: value for name, value in os.environ.items() if name not in pinned}
    env.update({"PYTHONPATH": str(root), "OMP_NUM_THREADS": str(args.threads),
                "RISKPRED_CACHE": os.environ.get("RISKPRED_CACHE", str(REPO / "cache"))})
    env.update({name: value for name, value in pinned.items() if value})
    command = [sys.executable, "-W", "ignore", __file__, "--worker", "--work", args.work, "--node-type",
               args.node_type, "--threads", str(args.threads), "--batches", str(args.batches)]
    done = subprocess.run(command, env=env, cwd=root, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"bench_city_train: the code in {root} failed:\n{done.stderr[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def export_commit(rev: str, folder: Path) -> str:
    """``rev``'s tree (its ``riskpred`` package) into ``folder``; returns the full hash."""
    commit = subprocess.run(["git", "rev-parse", "--verify", f"{rev}^{{commit}}"], cwd=REPO, capture_output=True,
                            text=True)
    if commit.returncode != 0:
        raise SystemExit(f"bench_city_train: --before {rev!r} is not a commit of this repository")
    archive = subprocess.run(["git", "archive", commit.stdout.strip(), "riskpred"], cwd=REPO, capture_output=True,
                             check=True)
    subprocess.run(["tar", "-x", "-C", str(folder)], input=archive.stdout, check=True)
    return commit.stdout.strip()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", help="the earlier commit (any git revision)")
    ap.add_argument("--numerics", action="store_true",
                    help="compare this tree with native numerics against --portable-numerics' capped ones")
    ap.add_argument("--work", default="train", choices=("train", "build"),
                    help="train: the training steps; build: assembling the batches only")
    ap.add_argument("--node-type", default="VEHICLE", choices=("VEHICLE", "PEDESTRIAN"))
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--batches", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        print(json.dumps(worker(args.node_type, args.threads, args.batches, args.work)))
        return 0
    if bool(args.before) == args.numerics:
        ap.error("give one of --before REV and --numerics")
    from riskpred.runtime.numerics import PORTABLE_CPU_NUMERICS  # here, not at the top: a worker may run older code

    native = dict.fromkeys(PORTABLE_CPU_NUMERICS, "")
    peer = "portable" if args.numerics else "before"
    rates: dict[str, list[float]] = {peer: [], "this tree": []}
    runs: list[dict] = []  # this tree's, for the roofline
    with tempfile.TemporaryDirectory() as tmp:
        if args.numerics:
            commit, codes = None, ((peer, REPO, PORTABLE_CPU_NUMERICS), ("this tree", REPO, native))
        else:
            commit = export_commit(args.before, Path(tmp))
            codes = ((peer, Path(tmp), native), ("this tree", REPO, native))
        for repeat in range(args.repeats):
            for code, root, pinned in codes:
                run = run_code(root, args, pinned)
                rates[code].append(run["examples_per_s"])
                if code == "this tree":
                    runs.append(run)
                print(f"repeat {repeat + 1}: {code} {rates[code][-1]:.1f} examples/s", flush=True)
    what = "training" if args.work == "train" else "batch building (no model, no prefetching)"
    warm_up = 2 if args.work == "train" else 1
    against = (f"portable = this tree under {', '.join(f'{k}={v}' for k, v in PORTABLE_CPU_NUMERICS.items())}, "
               "this tree = native numerics" if commit is None else f"before = {commit[:12]}")
    print(f"sample city, {args.node_type} {what}, batch 256, torch threads {args.threads}, {args.batches} batches "
          f"after {warm_up} warm-up, {args.repeats} repeats; {against}")
    print(f"| {'code':10s} | {'min ex/s':>9s} | {'median ex/s':>11s} | {'max ex/s':>9s} |")
    print(f"|{'-' * 12}|{'-' * 11}|{'-' * 13}|{'-' * 11}|")
    for code, values in rates.items():
        print(f"| {code:10s} | {min(values):9.1f} | {statistics.median(values):11.1f} | {max(values):9.1f} |")
    ratio = statistics.median(rates["this tree"]) / statistics.median(rates[peer])
    print(f"speed-up of this tree over {peer} (ratio of the medians): {ratio:.2f}x")
    if args.work == "train":
        print(roofline_line(f"this tree's {args.node_type} training step", runs[0]["step_flops"],
                            statistics.median(run["step_s"] for run in runs), max(run["peak_gflops"] for run in runs)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
