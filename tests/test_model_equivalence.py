"""Numerical equivalence with the original Trajectron++ (eccv2020) code, same
released weights, same synthetic inputs: training loss, most-likely-z and
full-mixture-mode predictions, and in float64 the loss and every parameter's
gradient early and late in the annealing (what training follows).

Needs a checkout of the original's ``trajectron/`` folder made importable on
Python 3.11 (``collections.abc.Sequence`` in environment/data_structures.py,
``np.float`` -> ``float`` in environment/scene_graph.py); point
``RISKPRED_ORIGINAL_TRAJECTRON`` at it. Skips otherwise. Its data-only
dependencies (ncls, orjson, dill) are stubbed: the model code never uses them.
"""
import json
import os
import sys
import types
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from model_factory import make_batch

from riskpred.model.config import ModelConfig
from riskpred.model.names import original_name_table
from riskpred.model.trajectron import Trajectron

ORIGINAL = os.environ.get("RISKPRED_ORIGINAL_TRAJECTRON")

# A developer check, not part of the default run (the original's code is not
# ours to ship): `pytest -m original_code` with the variable above set.
pytestmark = pytest.mark.original_code


@pytest.fixture(scope="module")
def original():
    if not ORIGINAL or not (Path(ORIGINAL) / "model" / "mgcvae.py").is_file():
        pytest.skip("set RISKPRED_ORIGINAL_TRAJECTRON to the original's patched trajectron/ folder")
    import torch.utils.data  # noqa: F401  (before the dill stub: torch probes for dill)

    for name in ("ncls", "orjson", "dill"):
        sys.modules.setdefault(name, types.ModuleType(name))
    sys.modules["ncls"].NCLS = None
    sys.path.insert(0, ORIGINAL)
    import model.mgcvae as mgcvae
    from environment.node_type import NodeTypeEnum
    from model.model_registrar import ModelRegistrar

    return mgcvae, NodeTypeEnum, ModelRegistrar


def _zeros(*args, size=None, device=None, **_):
    shape = size if size is not None else (args[0] if len(args) == 1 and not isinstance(args[0], int) else args)
    return torch.zeros(*shape, device=device) if isinstance(shape, tuple) else torch.zeros(shape, device=device)


CASES = [
    ("int_ee_me", "nuscenes/trajectron_int_ee_me", ("VEHICLE", "PEDESTRIAN"), 0.5),
    ("eth_ucy", "eth_ucy/zara1_attention_radius_3", ("PEDESTRIAN",), 0.4),
]


def _models(original, shared_data, preset, stem, env_types, dt, dtype=torch.float32):
    """riskpred's model and the original's, one per node type, from the same
    released weights, without dropout, with ``dtype`` parameters."""
    mgcvae, NodeTypeEnum, ModelRegistrar = original
    root = shared_data / "trajectron_weights"
    weights_file = root / (stem + ("-12.npz" if preset == "int_ee_me" else "-100.npz"))
    hp = json.loads((root / (stem + ".config.json")).read_text())
    hp["rnn_kwargs"]["dropout_keep_prob"] = 1.0  # no dropout in either: deterministic
    hp["MLP_dropout_keep_prob"] = 1.0
    for v in hp["map_encoder"].values():
        v["dropout"] = 0.0
    arrays = np.load(weights_file)
    cfg = getattr(ModelConfig, preset)(rnn_dropout_keep_prob=1.0, mlp_dropout_keep_prob=1.0)
    cfg = replace(cfg, node_types=tuple(
        replace(nt, map_encoder=replace(nt.map_encoder, dropout=0.0)) if nt.map_encoder else nt
        for nt in cfg.node_types))
    mine = Trajectron(cfg).to(dtype)
    params = dict(mine.named_parameters())
    with torch.no_grad():
        for k, o in original_name_table(mine).items():
            params[k].copy_(torch.from_numpy(arrays[o]))
    NT = NodeTypeEnum(list(env_types))
    env = types.SimpleNamespace(scenes=[types.SimpleNamespace(dt=dt)], robot_type=None, NodeType=NT)
    registrar = ModelRegistrar(None, "cpu")
    origs = {}
    for nt in NT:
        orig = mgcvae.MultimodalGenerativeCVAE(env, nt, registrar, hp, "cpu", [(a, b) for a in NT for b in NT])
        with torch.no_grad():
            for key in arrays.files:
                mod, pname = key.split("::")
                if mod in registrar.model_dict:
                    dict(registrar.model_dict[mod].named_parameters())[pname].copy_(torch.from_numpy(arrays[key]))
        orig.set_annealing_params()
        origs[nt.name] = orig
    return cfg, mine, origs, registrar


def _batch(cfg, orig, node_type, dtype=torch.float32):
    """The synthetic batch of both tests, as riskpred's Batch and as the original's arguments."""
    return original_arguments(orig, make_batch(cfg, node_type, B=6, N=3, seed=4), dtype)


def original_arguments(orig, b, dtype=torch.float32):
    """``b`` with its float tensors in ``dtype`` (in place), and the original's
    keyword arguments for the same examples (neighbours as per-example lists)."""
    for name in ("hist", "hist_st", "fut", "fut_st", "map_patch"):
        if getattr(b, name) is not None:
            setattr(b, name, getattr(b, name).to(dtype))
    for table in (b.neigh_hist_st, b.neigh_edge_value):
        for key in table:
            table[key] = table[key].to(dtype)
    neighbours, values = {}, {}
    for et in orig.edge_types:
        key = f"{et[0].name}->{et[1].name}"
        m = b.neigh_mask[key]
        neighbours[et] = [[b.neigh_hist_st[key][i, j] for j in range(m.shape[1]) if m[i, j]] for i in range(b.size)]
        values[et] = [b.neigh_edge_value[key][i][m[i]] for i in range(b.size)]
    kw = dict(inputs=b.hist, inputs_st=b.hist_st, first_history_indices=b.first_history_index,
              neighbors=neighbours, neighbors_edge_value=values, robot=None, map=b.map_patch)
    return b, kw


def _anneal(orig, mine, node_type, steps):
    for step in range(steps):  # annealers stepped before each iteration in both
        orig.set_curr_iter(step)
        orig.step_annealers()
        mine.step_annealers(node_type)


@pytest.mark.parametrize("preset,stem,env_types,dt", CASES)
def test_matches_original(original, shared_data, monkeypatch, preset, stem, env_types, dt):
    cfg, mine, origs, _ = _models(original, shared_data, preset, stem, env_types, dt)
    for name, orig in origs.items():
        b, kw = _batch(cfg, orig, name)
        _anneal(orig, mine, name, 3)
        with monkeypatch.context() as mp:  # decoder feedback without noise in both
            mp.setattr(torch, "randn", _zeros)
            mp.setattr(torch, "randn_like", lambda t, **k: torch.zeros_like(t))
            lo = orig.train_loss(labels=b.fut, labels_st=b.fut_st, prediction_horizon=cfg.prediction_horizon, **kw)
            mine.train()
            lm, _ = mine.loss(b)
        # float32: the unicycle's covariance products round differently in the two codes (1.2e-4 of the
        # VEHICLE loss under the tests' AVX2 numerics); in float64 they agree to 1e-9 (the test below)
        assert abs(float(lo) - float(lm)) < 5e-4 * max(1.0, abs(float(lo))), (name, float(lo), float(lm))
        with torch.no_grad():
            po = orig.predict(prediction_horizon=8, num_samples=1, z_mode=True, gmm_mode=True, full_dist=False, **kw)
            assert torch.allclose(po, mine.predict(b, 8, 1, "most_likely_z"), atol=1e-3)
            po = orig.predict(prediction_horizon=8, num_samples=1, z_mode=False, gmm_mode=True, full_dist=True, **kw)
            assert torch.allclose(po, mine.predict(b, 8, 1, "full_dist_mode"), atol=1e-3)


def _float64_factories(mp):
    """The original's unicycle builds its Jacobians as float32 whatever its
    inputs: run those factories in float64 too."""
    for name in ("zeros", "eye", "ones"):
        real = getattr(torch, name)

        def in_float64(*args, _real=real, **kwargs):
            if kwargs.get("dtype") is torch.float32:
                kwargs["dtype"] = torch.float64
            return _real(*args, **kwargs)
        mp.setattr(torch, name, in_float64)


@pytest.mark.parametrize("steps", [3, 5000])
@pytest.mark.parametrize("preset,stem,env_types,dt", CASES)
def test_loss_and_every_gradient_match_original_in_float64(original, shared_data, monkeypatch, preset, stem,
                                                           env_types, dt, steps):
    """What training follows: the loss and the gradient of every parameter,
    in float64 (no rounding between the codes to hide a difference), early
    (step 3) and late (step 5000, every annealer at its final value)."""
    with monkeypatch.context() as mp:
        mp.setattr(torch, "randn", _zeros)
        mp.setattr(torch, "randn_like", lambda t, **k: torch.zeros_like(t))
        _float64_factories(mp)
        torch.set_default_dtype(torch.float64)
        try:
            cfg, mine, origs, registrar = _models(original, shared_data, preset, stem, env_types, dt, torch.float64)
            theirs = {f"{m}::{n}": p for m, module in registrar.model_dict.items()
                      for n, p in module.named_parameters()}
            ours = dict(mine.named_parameters())
            for name, orig in origs.items():
                b, kw = _batch(cfg, orig, name, torch.float64)
                _anneal(orig, mine, name, steps)
                mine.train()
                mine.zero_grad()
                for p in theirs.values():
                    p.grad = None
                lo = orig.train_loss(labels=b.fut, labels_st=b.fut_st, prediction_horizon=cfg.prediction_horizon, **kw)
                lm, _ = mine.loss(b)
                assert abs(float(lo) - float(lm)) < 1e-9 * max(1.0, abs(float(lo))), (name, float(lo), float(lm))
                lo.backward()
                lm.backward()
                compared = 0
                for key, other in original_name_table(mine).items():
                    g_ours, g_theirs = ours[key].grad, theirs[other].grad
                    if g_ours is None and g_theirs is None:
                        continue
                    g_ours = torch.zeros_like(ours[key]) if g_ours is None else g_ours
                    g_theirs = torch.zeros_like(ours[key]) if g_theirs is None else g_theirs
                    scale = max(float(g_theirs.norm()), 1e-12)
                    assert float((g_ours - g_theirs).norm()) <= 1e-6 * scale, (name, key, steps)
                    compared += 1
                assert compared >= 20, (name, compared)  # the node type's whole model took part
        finally:
            torch.set_default_dtype(torch.float32)
