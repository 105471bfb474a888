"""riskpred's Trajectron++ against the original eccv2020 code, side by side in one process.

Both models get the same weights (the authors' released zara1 model) and the
same batches, built once by riskpred from the zara1 split before any clock
starts; each side is then timed on its own model code:

* training: batch 256 from the shuffled, rotation-augmented zara1 train
  split, ``--batches`` optimisation steps after two warm-up steps (annealers,
  loss, backward, gradient clipping by value, Adam) -- examples/s; with a
  roofline line for each code's step and the speed-up caps over the
  original (its step's time over the floor of riskpred's, or its own,
  matrix products at the measured matmul peak: a ratio no code doing those
  products can exceed on the machine);
* most-likely evaluation of every zara1 test agent with a full history (the
  mode of the full 25-latent mixture, each code's own grid search) -- s;
* sampled evaluation of the same agents (with a roofline line for riskpred's,
  ``bench/roofline.py``): 2000 samples per agent and the KDE
  NLL over them, best-of-20 ADE/FDE (the original as its evaluation script
  does it: a draw of 20 for best-of-20, one of 2000 and ``compute_kde_nll``
  per agent, in batches of ``--original-sample-batch`` agents, as its script
  predicts one scene time step at a time: 2000 samples of 256 agents do not
  fit its memory; riskpred as ``riskpred eth-ucy`` does it: batches of 256,
  the first 20 of the 2000 for best-of-20, the batched KDE of
  ``riskpred.metrics``) -- s.

Each measurement is repeated ``--repeats`` times, alternating the two codes;
the table gives min / median / max and the ratio of the medians (original
time / riskpred time). Not timed on either side: reading the data and the
original's own batch collation (its dill-pickled scene graphs), since both
sides here read the same prepared batches.

The original: the ``trajectron/`` folder of the eccv2020 branch of
https://github.com/StanfordASL/Trajectron-plus-plus, made importable on
Python 3.11 by two edits (``Sequence`` from ``collections.abc`` in
environment/data_structures.py, ``dtype=float`` for ``np.float`` in
environment/scene_graph.py); point ``RISKPRED_ORIGINAL_TRAJECTRON`` at it
(as the opt-in equivalence test, tests/test_model_equivalence.py):

    git clone -b eccv2020 https://github.com/StanfordASL/Trajectron-plus-plus original
    RISKPRED_ORIGINAL_TRAJECTRON=original/trajectron .venv/bin/python bench/bench_vs_original.py \\
        [--threads 2] [--batches 20] [--repeats 3] [--eval-batches 0] [--measures training most_likely sampled]

Needs the public data (``riskpred fetch-data``): zara1 and the released zara1 weights.
"""
from __future__ import annotations

import argparse
import itertools
import json
import os
import statistics
import sys
import time
import types
from pathlib import Path

import numpy as np
import torch

from riskpred.data.config import eth_ucy_config
from riskpred.data.eth_ucy import load_eth_ucy
from riskpred.data.examples import ExampleBuilder, iterate_batches
from riskpred.experiments.eth_ucy_eval import load_test_files
from riskpred.metrics import ade_best_of_n, fde_best_of_n, kde_nll
from riskpred.model.config import ModelConfig
from riskpred.model.names import original_name_table
from riskpred.model.trajectron import Trajectron
from riskpred.runtime import paths
from riskpred.schema.eth_ucy import HISTORY_RULES, PRIMARY_RULE
from riskpred.training.config import TrainConfig
from riskpred.training.loop import make_optimizers, train_step

sys.path.insert(0, str(Path(__file__).resolve().parent))
from roofline import counted_flops, matmul_gflops, roofline_line, speedup_cap_line  # noqa: E402

STEM = "zara1_attention_radius_3"
HORIZON = 12  # steps of 0.4 s
SAMPLES, BEST_OF = 2000, 20
MEASURES = ("training", "most_likely", "sampled")


def import_original(folder: str):
    """The original's model modules; its data-only dependencies (ncls, orjson, dill) and the
    plotting package its evaluation module imports (seaborn) are stubbed: nothing timed uses them."""
    if not (Path(folder) / "model" / "mgcvae.py").is_file():
        raise SystemExit(f"RISKPRED_ORIGINAL_TRAJECTRON={folder}: no model/mgcvae.py (see this script's docstring)")
    import torch.utils.data  # noqa: F401  (before the dill stub: torch probes for dill)

    for name in ("ncls", "orjson", "dill", "visualization"):
        sys.modules.setdefault(name, types.ModuleType(name))
    sys.modules["ncls"].NCLS = None
    sys.path.insert(0, folder)
    import evaluation.evaluation as original_evaluation
    import model.mgcvae as mgcvae
    from environment.node_type import NodeTypeEnum
    from model.model_registrar import ModelRegistrar

    return types.SimpleNamespace(mgcvae=mgcvae, NodeTypeEnum=NodeTypeEnum, ModelRegistrar=ModelRegistrar,
                                 evaluation=original_evaluation)


def original_model(original, hyperparams: dict, arrays):
    """The original's PEDESTRIAN node model with the released weights, and its registrar."""
    node_types = original.NodeTypeEnum(["PEDESTRIAN"])
    env = types.SimpleNamespace(scenes=[types.SimpleNamespace(dt=0.4)], robot_type=None, NodeType=node_types)
    registrar = original.ModelRegistrar(None, "cpu")
    pedestrian = node_types[0]
    model = original.mgcvae.MultimodalGenerativeCVAE(env, pedestrian, registrar, hyperparams, "cpu",
                                                     [(pedestrian, pedestrian)])
    with torch.no_grad():
        for key in arrays.files:
            module, name = key.split("::")
            if module in registrar.model_dict:
                dict(registrar.model_dict[module].named_parameters())[name].copy_(torch.from_numpy(arrays[key]))
    model.set_annealing_params()
    return model, registrar


def riskpred_model(arrays) -> Trajectron:
    model = Trajectron(ModelConfig.eth_ucy())
    params = dict(model.named_parameters())
    with torch.no_grad():
        for ours, theirs in original_name_table(model).items():
            params[ours].copy_(torch.from_numpy(arrays[theirs]))
    return model


def original_inputs(model, batch) -> dict:
    """The original node model's keyword inputs for a riskpred batch (neighbours as its per-example lists)."""
    neighbours, values = {}, {}
    for edge in model.edge_types:
        key = f"{edge[0].name}->{edge[1].name}"
        mask = batch.neigh_mask[key]
        neighbours[edge] = [[batch.neigh_hist_st[key][i, j] for j in range(mask.shape[1]) if mask[i, j]]
                            for i in range(batch.size)]
        values[edge] = [batch.neigh_edge_value[key][i][mask[i]] for i in range(batch.size)]
    return dict(inputs=batch.hist, inputs_st=batch.hist_st, first_history_indices=batch.first_history_index,
                neighbors=neighbours, neighbors_edge_value=values, robot=None, map=None)


def time_it(work) -> float:
    start = time.perf_counter()
    work()
    return time.perf_counter() - start


# ----------------------------------------------------------------- training
def original_training(model, registrar, hyperparams) -> callable:
    optimizer = torch.optim.Adam(registrar.parameters(), lr=hyperparams["learning_rate"])
    scheduler = torch.optim.lr_scheduler.ExponentialLR(optimizer, gamma=hyperparams["learning_decay_rate"])
    step = itertools.count()

    def one(batch, kwargs):
        model.set_curr_iter(next(step))
        model.step_annealers()
        optimizer.zero_grad()
        loss = model.train_loss(labels=batch.fut, labels_st=batch.fut_st, prediction_horizon=HORIZON, **kwargs)
        loss.backward()
        torch.nn.utils.clip_grad_value_(registrar.parameters(), hyperparams["grad_clip"])
        optimizer.step()
        scheduler.step()

    return one


def riskpred_training(model):
    opts, scheds = make_optimizers(model, TrainConfig.eth_ucy())

    def one(batch, _kwargs):
        train_step(model, batch, opts, scheds, 1.0)

    return one


def training_rate(step, batches, inputs) -> float:
    """Examples/s of ``step`` over ``batches`` after the first two (warm-up)."""
    for batch, kwargs in zip(batches[:2], inputs[:2]):
        step(batch, kwargs)
    timed = list(zip(batches[2:], inputs[2:]))
    seconds = time_it(lambda: [step(batch, kwargs) for batch, kwargs in timed])
    return sum(batch.size for batch, _ in timed) / seconds


# --------------------------------------------------------------- evaluation
def original_most_likely(model, inputs):
    with torch.no_grad():
        for kwargs in inputs:
            model.predict(prediction_horizon=HORIZON, num_samples=1, z_mode=False, gmm_mode=True, full_dist=True,
                          **kwargs)


def riskpred_most_likely(model, batches):
    with torch.no_grad():
        for batch in batches:
            model.predict(batch, HORIZON, 1, "full_dist_mode")


def original_sampled(model, evaluation, batches, inputs):
    with torch.no_grad():
        for batch, kwargs in zip(batches, inputs):
            common = dict(prediction_horizon=HORIZON, z_mode=False, gmm_mode=False, full_dist=True, **kwargs)
            best = model.predict(num_samples=BEST_OF, **common).numpy()  # [S, B, T, 2]
            draws = model.predict(num_samples=SAMPLES, **common).numpy()
            truth = batch.fut.numpy()
            for agent in range(batch.size):
                evaluation.compute_ade(best[:, agent][None], truth[agent]).min()
                evaluation.compute_fde(best[:, agent][None], truth[agent]).min()
                evaluation.compute_kde_nll(draws[:, agent][None], truth[agent])


def riskpred_sampled(model, batches):
    with torch.no_grad():
        for batch in batches:
            draws = model.predict(batch, HORIZON, SAMPLES, "samples")  # [S, B, T, 2]
            ade_best_of_n(draws[:BEST_OF], batch.fut)
            fde_best_of_n(draws[:BEST_OF], batch.fut)
            kde_nll(draws, batch.fut)


def spread(values: list[float]) -> tuple[float, float, float]:
    return min(values), statistics.median(values), max(values)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--batches", type=int, default=20, help="timed training steps per repeat (after 2 warm-up)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--eval-batches", type=int, default=0,
                    help="evaluate the first N test batches of 256 agents (0: the whole test split)")
    ap.add_argument("--measures", nargs="+", choices=MEASURES, default=list(MEASURES),
                    help="what to time (default: all three)")
    ap.add_argument("--original-sample-batch", type=int, default=32,
                    help="agents per batch of the original's sampled evaluation")
    args = ap.parse_args()
    folder = os.environ.get("RISKPRED_ORIGINAL_TRAJECTRON")
    if not folder:
        raise SystemExit("set RISKPRED_ORIGINAL_TRAJECTRON to the original's trajectron/ folder (see the docstring)")
    weights = paths.shared_data() / "trajectron_weights" / "eth_ucy"
    eth_ucy = paths.shared_data() / "eth_ucy"
    if not (weights / f"{STEM}-100.npz").is_file() or not eth_ucy.is_dir():
        raise SystemExit(f"public data missing under {paths.shared_data()} (run riskpred fetch-data)")
    torch.set_num_threads(args.threads)
    original = import_original(folder)
    hyperparams = json.loads((weights / f"{STEM}.config.json").read_text())
    arrays = np.load(weights / f"{STEM}-100.npz")

    config = eth_ucy_config()
    train_scenes, _ = load_eth_ucy(eth_ucy, "zara1", "train", config)
    builder = ExampleBuilder(train_scenes, "PEDESTRIAN", config)
    train_batches = list(itertools.islice(
        iterate_batches(train_scenes, "PEDESTRIAN", config, 256, shuffle=True, seed=0, augment=True, builder=builder),
        args.batches + 2))
    test_scenes, _ = load_test_files(eth_ucy, "zara1", config)
    test_batches = list(iterate_batches(test_scenes, "PEDESTRIAN", config, 256, min_history=HISTORY_RULES[PRIMARY_RULE],
                                        min_future=HORIZON))
    if args.eval_batches:
        test_batches = test_batches[: args.eval_batches]
    agents = sum(b.size for b in test_batches)
    small_batches = list(itertools.islice(  # the same agents in the same order, in smaller batches
        iterate_batches(test_scenes, "PEDESTRIAN", config, args.original_sample_batch,
                        min_history=HISTORY_RULES[PRIMARY_RULE], min_future=HORIZON),
        -(-agents // args.original_sample_batch)))

    torch.manual_seed(0)
    theirs, registrar = original_model(original, hyperparams, arrays)
    ours = riskpred_model(arrays)
    train_inputs = [original_inputs(theirs, b) for b in train_batches]
    test_inputs = [original_inputs(theirs, b) for b in test_batches]
    small_inputs = [original_inputs(theirs, b) for b in small_batches]
    results: dict[str, dict[str, list[float]]] = {k: {"original": [], "riskpred": []} for k in args.measures}
    def measure(key: str, code: str, value: float) -> None:
        results[key][code].append(value)
        print(f"{key} {code} {value:.2f}", flush=True)  # as it ends: the original's side takes minutes

    for _ in range(args.repeats):  # alternating, so a slow spell of the machine hits both
        if "training" in args.measures:
            registrar.train(), ours.train()  # the original's modules live in its registrar
            original_step = original_training(theirs, registrar, hyperparams)
            measure("training", "original", training_rate(original_step, train_batches, train_inputs))
            measure("training", "riskpred", training_rate(riskpred_training(ours), train_batches, train_inputs))
        registrar.eval(), ours.eval()
        if "most_likely" in args.measures:
            measure("most_likely", "original", time_it(lambda: original_most_likely(theirs, test_inputs)))
            measure("most_likely", "riskpred", time_it(lambda: riskpred_most_likely(ours, test_batches)))
        if "sampled" in args.measures:
            measure("sampled", "original", time_it(
                lambda: original_sampled(theirs, original.evaluation, small_batches, small_inputs)))
            measure("sampled", "riskpred", time_it(lambda: riskpred_sampled(ours, test_batches)))

    print(f"zara1, released weights, torch threads {args.threads}, {args.repeats} repeats; training: "
          f"{args.batches} steps of batch 256 after 2 warm-up; evaluation: {agents} test agents "
          f"({len(test_batches)} batches), {SAMPLES} samples, best-of-{BEST_OF}")
    print(f"| {'measure':32s} | {'code':8s} | {'min':>9s} | {'median':>9s} | {'max':>9s} |")
    print(f"|{'-' * 34}|{'-' * 10}|{'-' * 11}|{'-' * 11}|{'-' * 11}|")
    units = {key: label for key, label in (("training", "training (examples/s)"),
                                           ("most_likely", "most-likely evaluation (s)"),
                                           ("sampled", "sampled evaluation (s)")) if key in args.measures}
    ratios = {}
    for key, label in units.items():
        for code in ("original", "riskpred"):
            lo, med, hi = spread(results[key][code])
            print(f"| {label:32s} | {code:8s} | {lo:9.2f} | {med:9.2f} | {hi:9.2f} |")
        med_o, med_r = (statistics.median(results[key][c]) for c in ("original", "riskpred"))
        ratios[key] = med_r / med_o if key == "training" else med_o / med_r
    shown = ", ".join(f"{units[k].split(' (')[0]} {v:.1f}x" for k, v in ratios.items())
    print(f"speed-up of riskpred (ratio of the medians): {shown}")
    peak = matmul_gflops()
    if "training" in args.measures:
        # one step of batch 256 each, forward and backward (the timed steps' products, counted on the next batch)
        batch, kwargs = train_batches[-1], train_inputs[-1]
        registrar.train(), ours.train()
        step_s = {code: batch.size / statistics.median(results["training"][code]) for code in ("original", "riskpred")}
        flops = {"riskpred": counted_flops(lambda: riskpred_training(ours)(batch, kwargs)),
                 "original": counted_flops(lambda: original_training(theirs, registrar, hyperparams)(batch, kwargs))}
        print(roofline_line("riskpred training step", flops["riskpred"], step_s["riskpred"], peak))
        print(roofline_line("original training step", flops["original"], step_s["original"], peak))
        for code in ("riskpred", "original"):
            print(speedup_cap_line(f"training over the original, {code}'s products", flops[code], step_s["original"],
                                   peak))
    if "sampled" in args.measures:
        flops = counted_flops(lambda: riskpred_sampled(ours, test_batches))
        print(roofline_line("riskpred sampled evaluation", flops, statistics.median(results["sampled"]["riskpred"]),
                            peak))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
