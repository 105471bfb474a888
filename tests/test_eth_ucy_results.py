"""The committed ETH/UCY results are reproducible from their committed
checkpoints: re-evaluating a run's last checkpoint gives the most-likely
ADE/FDE its metrics.json records (deterministic; the sampled metrics are
not re-drawn here, they take minutes). A committed checkpoint of a run not
yet at its epochs (``results/eth_ucy_in_progress``) is one the protocol's
command resumes."""
from __future__ import annotations

import json

import pytest

from riskpred import paths
from riskpred.eth_ucy_eval import EthUcyEvalConfig, evaluate_eth_ucy
from riskpred.data.config import eth_ucy_config
from riskpred.data.eth_ucy import SPLITS
from riskpred.eth_ucy_experiment import HISTORY_RULES, PRIMARY_RULE, EthUcyRunConfig, training_data
from riskpred.experiment import load_run
from riskpred.model.config import ModelConfig
from riskpred.train import checkpoint_segments, load_checkpoint, resolved_config

RESULTS = paths.REPO_ROOT / "results" / "eth_ucy"
RUNS = sorted(p.parent.parent for p in RESULTS.glob("*/checkpoints/epoch_*.pt"))


def test_some_committed_run_has_its_checkpoint():
    assert RUNS, f"no committed checkpoint under {RESULTS}/*/checkpoints"


@pytest.mark.parametrize("run", RUNS, ids=[r.name for r in RUNS])
def test_committed_checkpoint_reproduces_the_committed_most_likely_errors(run, shared_data, one_thread):
    metrics = json.loads((run / "metrics.json").read_text())
    config = json.loads((run / "config.json").read_text())
    model, path = load_run(run)
    assert path.name == f"epoch_{metrics['epochs']:04d}.pt"  # the checkpoint the metrics were computed from
    cfg = EthUcyEvalConfig(mode="full_dist_mode", min_history=HISTORY_RULES[PRIMARY_RULE])
    table = evaluate_eth_ucy(model.eval(), metrics["scene"], cfg, shared_data / "eth_ucy",
                             eth_ucy_config(derivative=config["run"]["derivative"]), progress=False)
    recorded = metrics["rules"][PRIMARY_RULE]
    assert len(table) == recorded["agents"]
    assert float(table["ade"].mean()) == pytest.approx(recorded["ml_ade"], abs=1e-5)
    assert float(table["fde"].mean()) == pytest.approx(recorded["ml_fde"], abs=1e-5)


IN_PROGRESS = paths.REPO_ROOT / "results" / "eth_ucy_in_progress"
UNFINISHED = sorted(IN_PROGRESS.glob("*/checkpoints/epoch_*.pt"))


@pytest.mark.parametrize("path", UNFINISHED, ids=[p.parent.parent.name for p in UNFINISHED])
def test_an_unfinished_run_is_resumable_by_the_protocol_and_says_what_trained_it(path):
    """A committed checkpoint of a run still short of its epochs (results/README.md): the documented
    `riskpred eth-ucy --scene S --epochs 100` resume accepts it, and its segments cover every epoch."""
    run = path.parent.parent.name
    scene, _, derivative = run.partition("_")
    assert scene in SPLITS and derivative in ("", "causal"), f"{run}: expected <scene> or <scene>_causal"
    cfg = EthUcyRunConfig(scene=scene, derivative=derivative or "central")
    state = load_checkpoint(path)
    assert path.name == f"epoch_{state['epoch']:04d}.pt" and state["epoch"] < cfg.epochs
    assert state["config"] == resolved_config(ModelConfig.eth_ucy(), cfg.train_config())  # epochs: 100 too
    assert state.get("data", training_data(cfg)) == training_data(cfg)  # older checkpoints lack it
    assert len(state["history"]) == state["epoch"]
    segments = checkpoint_segments(state)
    assert [s["first_epoch"] for s in segments] == [1] + [s["last_epoch"] + 1 for s in segments[:-1]]
    assert segments[-1]["last_epoch"] == state["epoch"]
    assert all(s.get("recorded", True) and s["dirty"] is False and len(s["commit"]) == 40 for s in segments)
