"""Training-loop equivalence with the original Trajectron++ (eccv2020) code:
both trained from the same released nuScenes weights on the same real batches
of the sample city, each with its own loop (riskpred's ``train_step``, the
original's train.py loop body), for 2 epochs of 60 batches of both node
types: 240 optimisation steps, VEHICLE with map patches, neighbours of both
types. Compared at every step: the KL weight, temperature, z-logit clip and
learning rates (both Adam groups) the step used, its loss, and every
parameter after it; at the end: the annealers' iteration counts and values,
the learning rates, and Adam's step count and moments of every parameter.

What one-step comparisons (``test_model_equivalence``) leave out and this
covers: the annealers and their count per node type, both Adam groups per
node type (the map encoder's own at lr 0.0008) with the ExponentialLR decay
per batch, gradient clipping by value (active: VEHICLE gradients exceed it
at every step), the optimiser steps and their state over hundreds of steps.
In float64 with noise-free decoding (torch.randn zeroed as in
``test_model_equivalence``), so that the two codes differ by rounding only.

Lock-step: each step starts both models from the same parameters (riskpred's
are set to the original's after the comparison), while everything else, the
optimisers' moments and step counts, the schedulers and the annealers, runs
on in each code on its own. Left to run freely, the two trainings part
chaotically, as any two roundings of this training do: the PEDESTRIAN loss
difference grows from 4e-16 at the first step to 1e-7 after 60 steps and
1e-2 after 120, the VEHICLE one from 3e-12 to 1e-1 within 60 steps, and
riskpred against itself with its weights perturbed by 1e-15 (relative) parts
about as fast (PEDESTRIAN: 2e-9 after 50 steps). Free-running parameters after 240 steps therefore say nothing at a
tight tolerance; step by step, a difference in what a step does (a learning
rate, an annealed value, a missed clip, an optimiser's state) shows at once,
far above rounding, at the first step where it occurs.

The original's loop is trajectron/train.py: per node type an Adam over all
of the registrar's parameters with the map encoders' in their own group at
lr 0.0008, ExponentialLR(learning_decay_rate); per batch ``set_curr_iter``,
``step_annealers(node_type)``, ``zero_grad``, loss, backward,
``clip_grad_value_``, optimiser step, scheduler step; per epoch all batches
of one node type, then of the other (env.NodeType order, VEHICLE first).
Reproduced below on the original's own model objects, as train.py drives
them (its Trajectron wrapper only forwards these calls).

Needs RISKPRED_ORIGINAL_TRAJECTRON (see ``test_model_equivalence``), the
shared data's released weights, and the built sample city in the cache
(``riskpred`` builds it on first use; this test only reads it). Run with
``pytest -m original_code tests/test_loop_equivalence.py`` (about 80 s at
one thread).
"""
from __future__ import annotations

import itertools
import json
import math
from dataclasses import replace

import pytest
import test_model_equivalence as equivalence
import torch
from test_model_equivalence import _float64_factories, _models, _zeros, original_arguments
from torch import nn, optim

from riskpred.model.names import original_name_table
from riskpred.runtime import paths
from riskpred.training.config import TrainConfig
from riskpred.training.loop import make_optimizers, train_step

pytestmark = pytest.mark.original_code
original = equivalence.original  # the fixture: the original's modules, or a skip without them

PRESET, STEM, ENV_TYPES, DT = equivalence.CASES[0]  # nuScenes int_ee_me; ENV_TYPES: the original's NodeType order
VERSION = "v1.0-sumo"
BATCH_SIZE = 16
BATCHES_PER_TYPE = 60  # per epoch and node type: 2 epochs x 2 types x 60 = 240 optimisation steps
EPOCHS = 2
MIN_EXAMPLES = BATCH_SIZE * BATCHES_PER_TYPE
ANNEAL_RTOL = 1e-12  # the annealed values and learning rates: the same float64 formulas (6e-16 seen)
# Relative tolerances per node type of each step's loss, of each parameter's update (the norm of riskpred's
# parameter minus the original's after the step, over the norm of the original's update) and, at the end, of
# Adam's moments. Seen: PEDESTRIAN 1.2e-13, 2.1e-12, 1.2e-13; VEHICLE 1.3e-10, 1.4e-8, 1e-9. The unicycle's
# control Jacobian cancels for heading rates just above 0.01 (the two codes' orderings of its terms differ by
# 4e-10 relative there) and its position covariances are near-singular (correlations reach 1, 1 - rho^2 its
# 1e-5 clamp): control GMMs that agree to 1e-14 give position sigmas and correlations that differ by 2e-9.
TOLERANCES = {"PEDESTRIAN": (1e-11, 1e-10, 1e-11), "VEHICLE": (1e-8, 1e-6, 1e-7)}


@pytest.fixture(scope="module")
def city_batches():
    """{node type: BATCHES_PER_TYPE batches of BATCH_SIZE} from the first
    train scenes of the built sample city that hold MIN_EXAMPLES of each
    node type, shuffled with seed 0, no augmentation."""
    from riskpred.data.config import nuscenes_config
    from riskpred.data.examples import ExampleBuilder, example_index, iterate_batches
    from riskpred.experiments.data import load_scenes

    city = paths.cache_dir() / "sample_city"
    if not (city / VERSION).is_dir():
        pytest.skip(f"the sample city is not built at {city} (any riskpred command on it builds it)")
    scenes, _ = load_scenes(city, VERSION, "train")
    config = nuscenes_config()
    chosen, counts = [], dict.fromkeys(ENV_TYPES, 0)
    for scene in scenes:
        if min(counts.values()) >= MIN_EXAMPLES:
            break
        chosen.append(scene)
        for nt in ENV_TYPES:
            counts[nt] += len(example_index([scene], nt, config))
    assert min(counts.values()) >= MIN_EXAMPLES, counts
    out = {}
    for nt in ENV_TYPES:
        builder = ExampleBuilder(chosen, nt, config)
        stream = iterate_batches(chosen, nt, config, batch_size=BATCH_SIZE, shuffle=True, seed=0, builder=builder)
        out[nt] = list(itertools.islice(stream, BATCHES_PER_TYPE))
        for b in out[nt]:
            assert b.size == BATCH_SIZE and bool((b.fut_len == config.prediction_horizon).all())
        for other in ENV_TYPES:  # neighbours of both types take part
            assert sum(int(b.neigh_mask[f"{nt}->{other}"].sum()) for b in out[nt]) > 0, (nt, other)
    assert all(b.map_patch is not None for b in out["VEHICLE"])
    return out


def _as_original(orig, batch):
    """``batch`` in float64 (a copy: the fixture's batches stay as built) and as the original's arguments."""
    copy = replace(batch, neigh_hist_st=dict(batch.neigh_hist_st), neigh_edge_value=dict(batch.neigh_edge_value))
    return original_arguments(orig, copy, torch.float64)


def _float64_annealer_constants(mp):
    """The original's annealers (model_utils.sigmoid_anneal, exp_anneal) build
    their constants as float32 tensors: ``1 / steps_lo_to_hi`` rounds to
    float32, and the KL weight of the first step differs from the float64
    value by 9e-8 (relative), which 240 steps of training would compound.
    Build them in float64 too, as ``_float64_factories`` does the unicycle's."""
    real = torch.tensor

    def in_float64(*args, **kwargs):
        if kwargs.get("dtype") is torch.float32:
            kwargs["dtype"] = torch.float64
        return real(*args, **kwargs)
    mp.setattr(torch, "tensor", in_float64)


def _relative(a: float, b: float) -> float:
    return abs(a - b) / max(abs(b), 1e-300)


@pytest.mark.filterwarnings("ignore:<class 'model.components.gmm2d.GMM2D'> does not define:UserWarning")
def test_training_matches_original(original, shared_data, city_batches, one_thread, monkeypatch):
    hp = json.loads((shared_data / "trajectron_weights" / (STEM + ".config.json")).read_text())
    tcfg = TrainConfig.int_ee_me()
    # the recipe riskpred's loop is configured with is the original's
    assert (tcfg.learning_rate, tcfg.learning_decay_rate, tcfg.grad_clip) == (
        hp["learning_rate"], hp["learning_decay_rate"], hp["grad_clip"])
    assert hp["learning_rate_style"] == "exp" and tcfg.map_encoder_learning_rate == 0.0008
    with monkeypatch.context() as mp:
        mp.setattr(torch, "randn", _zeros)  # decoder feedback without noise in both
        mp.setattr(torch, "randn_like", lambda t, **k: torch.zeros_like(t))
        _float64_factories(mp)
        _float64_annealer_constants(mp)
        torch.set_default_dtype(torch.float64)
        try:
            _train_and_compare(original, shared_data, city_batches, hp, tcfg)
        finally:
            torch.set_default_dtype(torch.float32)


def _original_optimisers(registrar, hp):
    """train.py's: per node type an Adam over every registered parameter, the
    map encoders' in their own group at lr 0.0008, and its ExponentialLR."""
    opt, sched = {}, {}
    for nt in ENV_TYPES:
        opt[nt] = optim.Adam([{"params": registrar.get_all_but_name_match("map_encoder").parameters()},
                              {"params": registrar.get_name_match("map_encoder").parameters(), "lr": 0.0008}],
                             lr=hp["learning_rate"])
        sched[nt] = optim.lr_scheduler.ExponentialLR(opt[nt], gamma=hp["learning_decay_rate"])
    return opt, sched


def _train_and_compare(original, shared_data, city_batches, hp, tcfg):
    cfg, mine, origs, registrar = _models(original, shared_data, PRESET, STEM, ENV_TYPES, DT, torch.float64)
    theirs = {f"{m}::{n}": p for m, module in registrar.model_dict.items() for n, p in module.named_parameters()}
    ours = dict(mine.named_parameters())
    table = original_name_table(mine)
    assert sorted(table.values()) == sorted(theirs), "the two models' parameters do not pair up"
    released = {k: p.detach().clone() for k, p in ours.items()}
    data = {nt: [_as_original(origs[nt], b) for b in city_batches[nt]] for nt in ENV_TYPES}
    opt, sched = _original_optimisers(registrar, hp)
    opts, scheds = make_optimizers(mine, tcfg)
    mine.train()

    steps = []  # per step: what both used and computed
    curr_iter = dict.fromkeys(ENV_TYPES, 0)
    for epoch in range(1, EPOCHS + 1):
        for nt in ENV_TYPES:
            orig = origs[nt]
            for i, (b, kw) in enumerate(data[nt]):
                before = {k: p.detach().clone() for k, p in theirs.items()}
                # the original: train.py's loop body
                for model in origs.values():  # Trajectron.set_curr_iter
                    model.set_curr_iter(curr_iter[nt])
                orig.step_annealers()  # Trajectron.step_annealers(node_type)
                lr_theirs = [g["lr"] for g in opt[nt].param_groups]
                opt[nt].zero_grad()
                lo = orig.train_loss(labels=b.fut, labels_st=b.fut_st, prediction_horizon=hp["prediction_horizon"],
                                     **kw)
                lo.backward()
                largest = max(float(p.grad.abs().max()) for p in registrar.parameters() if p.grad is not None)
                nn.utils.clip_grad_value_(registrar.parameters(), hp["grad_clip"])
                opt[nt].step()
                sched[nt].step()
                curr_iter[nt] += 1
                # riskpred: its loop's step, from the same parameters
                lr_ours = [g["lr"] for g in opts[nt].param_groups]
                parts = train_step(mine, b, opts, scheds, tcfg.grad_clip)
                ann = mine.annealed(nt)
                step = dict(
                    where=f"step {len(steps)} (epoch {epoch}, {nt} batch {i}, {nt} iteration {curr_iter[nt]})",
                    node_type=nt, clipped=largest > hp["grad_clip"],
                    loss=(float(parts["loss"]), lo.item()),
                    kl_weight=(float(parts["kl_weight"]), float(orig.kl_weight)),
                    temperature=(ann.temperature, float(orig.latent.temp)),
                    z_logit_clip=(ann.z_logit_clip, float(orig.latent.z_logit_clip)),
                    lr=(lr_ours[0], lr_theirs[0]))
                if nt == "VEHICLE":
                    step["lr_map_encoder"] = (lr_ours[1], lr_theirs[1])
                # each parameter's update: riskpred's against the original's
                worst = (0.0, None, 0.0, 0.0)
                with torch.no_grad():
                    for key, other in table.items():
                        update = float((theirs[other] - before[other]).norm())
                        diff = float((ours[key] - theirs[other]).norm())
                        ratio = diff / update if update > 0 else (math.inf if diff > 0 else 0.0)
                        if ratio > worst[0] or worst[1] is None:
                            worst = (ratio, key, diff, update)
                        ours[key].copy_(theirs[other])  # the next step starts from the same parameters again
                step["update"] = worst
                steps.append(step)
    _check_steps(steps)
    for nt in ENV_TYPES:  # clipping by value took part (VEHICLE: every step; PEDESTRIAN: some)
        assert any(s["clipped"] for s in steps if s["node_type"] == nt), f"no {nt} gradient beyond the clip value"

    assert len(steps) == EPOCHS * len(ENV_TYPES) * BATCHES_PER_TYPE >= 200
    # the end: annealers (count and values), learning rates, Adam's state of every parameter
    for nt in ENV_TYPES:
        orig = origs[nt]
        assert int(mine.node_models[nt].annealer_step) == curr_iter[nt] == EPOCHS * BATCHES_PER_TYPE
        assert orig.kl_weight_scheduler.last_epoch == curr_iter[nt]
        ann = mine.annealed(nt)
        for ours_v, theirs_v in ((ann.kl_weight, orig.kl_weight), (ann.temperature, orig.latent.temp),
                                 (ann.z_logit_clip, orig.latent.z_logit_clip)):
            assert _relative(ours_v, float(theirs_v)) <= ANNEAL_RTOL, (nt, ours_v, float(theirs_v))
        lrs = [g["lr"] for g in opts[nt].param_groups]
        expected = hp["learning_rate"] * hp["learning_decay_rate"] ** curr_iter[nt]
        assert _relative(lrs[0], opt[nt].param_groups[0]["lr"]) <= ANNEAL_RTOL
        assert _relative(lrs[0], expected) <= 1e-9
        if nt == "VEHICLE":
            assert len(lrs) == 2 and _relative(lrs[1], opt[nt].param_groups[1]["lr"]) <= ANNEAL_RTOL
    stepped = 0
    for key, other in table.items():
        nt = key.split(".")[1]
        mine_state, their_state = opts[nt].state.get(ours[key], {}), opt[nt].state.get(theirs[other], {})
        for other_nt in ENV_TYPES:  # another node type's optimiser never stepped it
            if other_nt != nt:
                assert ours[key] not in opts[other_nt].state and theirs[other] not in opt[other_nt].state, key
        if not their_state:  # never a gradient: the one-component GMM's mixture weights, normalised to 1
            assert not mine_state and "proj_to_GMM_log_pis" in key, key
            assert torch.equal(ours[key], released[key]) and torch.equal(theirs[other], released[key]), key
            continue
        assert float(mine_state["step"]) == float(their_state["step"]) == curr_iter[nt], key
        for name in ("exp_avg", "exp_avg_sq"):
            scale = float(their_state[name].norm())
            diff = float((mine_state[name] - their_state[name]).norm())
            assert diff <= TOLERANCES[nt][2] * scale, f"Adam's {name} of {key}: differs by {diff:.3g}, norm {scale:.3g}"
        assert not torch.equal(ours[key], released[key]), f"{key} never moved"
        stepped += 1
    assert stepped >= len(table) - 4, (stepped, len(table))


def _check_steps(steps):
    """Every step in order: the annealed values and learning rates it used, its loss, its updates."""
    for s in steps:
        for name in ("kl_weight", "temperature", "z_logit_clip", "lr", "lr_map_encoder"):
            if name in s:
                ours_v, theirs_v = s[name]
                assert _relative(ours_v, theirs_v) <= ANNEAL_RTOL, (
                    f"{s['where']}: {name} riskpred {ours_v!r}, original {theirs_v!r}")
        loss_rtol, update_rtol, _ = TOLERANCES[s["node_type"]]
        ours_v, theirs_v = s["loss"]
        assert math.isfinite(ours_v) and _relative(ours_v, theirs_v) <= loss_rtol, (
            f"{s['where']}: loss riskpred {ours_v!r}, original {theirs_v!r} "
            f"(relative {_relative(ours_v, theirs_v):.3g})")
        ratio, key, diff, update = s["update"]
        assert ratio <= update_rtol, (
            f"{s['where']}: {key} after the step differs by {diff:.3g} (norm) from the original's, "
            f"whose update was {update:.3g}")
