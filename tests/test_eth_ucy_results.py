"""The committed ETH/UCY results are reproducible from their committed
checkpoints: re-evaluating a run's last checkpoint gives the most-likely
ADE/FDE its metrics.json records (deterministic; the sampled metrics are
not re-drawn here, they take minutes)."""
from __future__ import annotations

import json

import pytest

from riskpred import paths
from riskpred.eth_ucy_eval import EthUcyEvalConfig, evaluate_eth_ucy
from riskpred.eth_ucy_experiment import HISTORY_RULES, PRIMARY_RULE
from riskpred.experiment import load_run
from riskpred.data.config import eth_ucy_config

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
