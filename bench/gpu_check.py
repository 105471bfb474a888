"""The prepared GPU check: CUDA training throughput, the sampled evaluation, and torchrun with NCCL.

A GPU machine has PyTorch but neither SUMO nor the devkit, and no network, so
the inputs are made here first and travel with the working tree:

    .venv/bin/python bench/gpu_check.py --prepare .gpu_inputs     # here: ~10 MB of scene arrays

then on the GPU machine, from the repository root, ``bench/gpu_check.sh``
(which runs this script twice: once alone, once under ``torchrun
--nproc_per_node=1``). Measured, each after warm-up and synchronised:

* training examples/s, batch 256: the sample city's VEHICLE examples
  (int_ee_me with its map encoder) and zara1's pedestrians (the ETH/UCY model);
* the sampled evaluation of zara1's test agents: 2000 samples, best-of-20,
  KDE NLL (s);
* ``--ddp-steps`` training steps on the same zara1 batches in one process and
  under ``torchrun`` in a one-rank NCCL process group, each loss all-reduced
  over the group: the losses must agree. (riskpred trains a group of one rank
  as one process, so this checks the launch, the NCCL group and its
  collectives on the machine; the data-parallel steps themselves are checked
  with two gloo ranks by tests/test_ddp.py.)

``--device cpu`` runs the same measurements here, a dry run of the script.
"""
from __future__ import annotations

import argparse
import itertools
import json
import os
import shutil
import statistics
import time
from pathlib import Path

import torch

from riskpred.data.cache import read_scene_set, write_scene_set
from riskpred.data.config import eth_ucy_config, nuscenes_config
from riskpred.data.eth_ucy import load_eth_ucy
from riskpred.data.examples import ExampleBuilder, iterate_batches
from riskpred.experiments.eth_ucy_eval import load_test_files
from riskpred.metrics import ade_best_of_n, fde_best_of_n, kde_nll
from riskpred.model.config import ModelConfig
from riskpred.model.trajectron import Trajectron
from riskpred.runtime import paths
from riskpred.schema.eth_ucy import HISTORY_RULES, PRIMARY_RULE
from riskpred.training import distributed
from riskpred.training.config import TrainConfig
from riskpred.training.loop import make_optimizers, train_step

CITY = "city_train"  # the sample city's train split as scene arrays
ETH_UCY = "eth_ucy"  # the zara1 folder of the public ETH/UCY release


def prepare(out: Path) -> None:
    """The check's inputs under ``out``: the sample city's train scene arrays and zara1's text files."""
    from riskpred.experiments.data import load_experiment_data

    data = load_experiment_data()
    if out.exists():
        shutil.rmtree(out)
    write_scene_set(out / CITY, data.train_scenes, {"split": data.train_split}, nuscenes_config())
    shutil.copytree(paths.shared_data() / ETH_UCY / "zara1", out / ETH_UCY / "zara1")
    size = sum(f.stat().st_size for f in out.rglob("*") if f.is_file())
    print(f"prepared {out}: {len(data.train_scenes)} city scenes and zara1, {size / 1e6:.1f} MB")


def synchronise(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def training_rate(model: Trajectron, batches: list, device: torch.device, cfg: TrainConfig) -> float:
    """Examples/s over ``batches[2:]`` after two warm-up steps."""
    opts, scheds = make_optimizers(model, cfg)
    model.train()
    for batch in batches[:2]:
        train_step(model, batch, opts, scheds, cfg.grad_clip)
    synchronise(device)
    start = time.perf_counter()
    for batch in batches[2:]:
        train_step(model, batch, opts, scheds, cfg.grad_clip)
    synchronise(device)
    return sum(b.size for b in batches[2:]) / (time.perf_counter() - start)


def sampled_seconds(model: Trajectron, batches: list, device: torch.device) -> float:
    model.eval()
    synchronise(device)
    start = time.perf_counter()
    with torch.no_grad():
        for batch in batches:
            draws = model.predict(batch, 12, 2000, "samples")
            ade_best_of_n(draws[:20], batch.fut), fde_best_of_n(draws[:20], batch.fut), kde_nll(draws, batch.fut)
    synchronise(device)
    return time.perf_counter() - start


def ddp_losses(batches: list, device: torch.device, steps: int, group: bool = False) -> list[float]:
    """Losses of ``steps`` training steps from one seed, without dropout; with ``group``
    each loss is all-reduced (summed) over the process group torchrun set up."""
    torch.manual_seed(0)
    model = Trajectron(ModelConfig.eth_ucy(rnn_dropout_keep_prob=1.0, mlp_dropout_keep_prob=1.0)).to(device)
    opts, scheds = make_optimizers(model, TrainConfig.eth_ucy())
    losses = []
    for batch in batches[:steps]:
        loss = train_step(model, batch, opts, scheds, 1.0)["loss"].detach().reshape(1)
        if group:
            torch.distributed.all_reduce(loss)
        losses.append(float(loss))
    return losses


def pedestrian_batches(folder: Path, device: torch.device, count: int) -> list:
    config = eth_ucy_config()
    scenes, _ = load_eth_ucy(folder, "zara1", "train", config)
    builder = ExampleBuilder(scenes, "PEDESTRIAN", config)
    batches = iterate_batches(scenes, "PEDESTRIAN", config, 256, shuffle=True, seed=0, augment=True, builder=builder)
    return [b.to(device) for b in itertools.islice(batches, count)]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--prepare", default=None, help="write the inputs to this folder and stop")
    ap.add_argument("--inputs", default=".gpu_inputs")
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--steps", type=int, default=30, help="timed training steps (after 2 warm-up)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--eval-batches", type=int, default=0, help="zara1 test batches to evaluate (0: all)")
    ap.add_argument("--ddp-steps", type=int, default=5)
    ap.add_argument("--losses", default=None, help="a JSON file: write this run's single-process losses, "
                                                   "or (under torchrun) compare with them")
    args = ap.parse_args()
    if args.prepare:
        prepare(Path(args.prepare))
        return 0
    inputs = Path(args.inputs)
    if "RANK" in os.environ:  # under torchrun, of any size
        with distributed.process_group(args.device) as (_, device):
            losses = ddp_losses(pedestrian_batches(inputs / ETH_UCY, torch.device(device), args.ddp_steps),
                                torch.device(device), args.ddp_steps, group=True)
        single = json.loads(Path(args.losses).read_text())
        worst = max(abs(a - b) for a, b in zip(losses, single))
        print(f"| torchrun --nproc_per_node=1 ({args.device}) vs one process, {len(losses)} steps | "
              f"largest loss difference {worst:.2e} | {'agree' if worst < 1e-4 else 'DIFFER'} |")
        return 0 if worst < 1e-4 else 1
    device = torch.device(args.device)
    print(f"device {torch.cuda.get_device_name(device) if device.type == 'cuda' else 'cpu'}, torch {torch.__version__}")
    scenes, _, city_config = read_scene_set(inputs / CITY)
    city_builder = ExampleBuilder(scenes, "VEHICLE", city_config)
    city = [b.to(device) for b in itertools.islice(
        iterate_batches(scenes, "VEHICLE", city_config, 256, shuffle=True, seed=0, augment=True, builder=city_builder),
        args.steps + 2)]
    zara1 = pedestrian_batches(inputs / ETH_UCY, device, args.steps + 2)
    config = eth_ucy_config()
    test_scenes, _ = load_test_files(inputs / ETH_UCY, "zara1", config)
    tests = list(iterate_batches(test_scenes, "PEDESTRIAN", config, 256, min_history=HISTORY_RULES[PRIMARY_RULE],
                                 min_future=12))
    tests = [b.to(device) for b in (tests[: args.eval_batches] if args.eval_batches else tests)]
    rows = {"city VEHICLE training (examples/s)": [], "zara1 training (examples/s)": [],
            f"zara1 sampled evaluation, {sum(b.size for b in tests)} agents (s)": []}
    for _ in range(args.repeats):
        torch.manual_seed(0)
        rows["city VEHICLE training (examples/s)"].append(
            training_rate(Trajectron(ModelConfig.int_ee_me()).to(device), city, device, TrainConfig.int_ee_me()))
        model = Trajectron(ModelConfig.eth_ucy()).to(device)
        rows["zara1 training (examples/s)"].append(training_rate(model, zara1, device, TrainConfig.eth_ucy()))
        rows[list(rows)[2]].append(sampled_seconds(model, tests, device))
    print(f"| measure ({args.repeats} repeats, {args.steps} steps of batch 256) | min | median | max |")
    print("|---|---|---|---|")
    for label, values in rows.items():
        print(f"| {label} | {min(values):.2f} | {statistics.median(values):.2f} | {max(values):.2f} |")
    if args.losses:
        Path(args.losses).write_text(json.dumps(ddp_losses(zara1, device, args.ddp_steps)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
