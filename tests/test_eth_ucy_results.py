"""The committed ETH/UCY results are reproducible from their committed
checkpoints. Each run keeps its per-agent most-likely table
(``per_agent_full_history.csv``), whose means are the ADE/FDE that
``metrics.json`` records; re-evaluating the checkpoint on every k-th batch
of the evaluation pass gives those agents' errors again (deterministic up to
near-ties of the most-likely grid search, see below; k is
``AUDIT_STRIDE``, or more for a run whose table holds more than
``AUDIT_STRIDE * AUDIT_AGENTS`` agents, so each audit re-evaluates about
``AUDIT_AGENTS``: the whole pass, univ's 24k agents, takes minutes on CI's CPU,
and the sampled metrics more). A committed checkpoint of a run not yet at
its epochs (``results/eth_ucy_in_progress``) is one the protocol's command
resumes."""
from __future__ import annotations

import json
import re

import numpy as np
import pandas as pd
import pytest

from riskpred.data.config import eth_ucy_config
from riskpred.data.eth_ucy import SPLITS
from riskpred.experiments.config import EthUcyEvalConfig, EthUcyRunConfig
from riskpred.experiments.eth_ucy_eval import evaluate_eth_ucy, key_columns
from riskpred.experiments.eth_ucy_run import training_data
from riskpred.model.config import ModelConfig
from riskpred.runtime import paths
from riskpred.schema.eth_ucy import HISTORY_RULES, PRIMARY_RULE
from riskpred.training.checkpoints import checkpoint_segments, load_checkpoint, load_model, resolved_config

RESULTS = paths.REPO_ROOT / "results" / "eth_ucy"
RUNS = sorted(p.parent.parent for p in RESULTS.glob("*/checkpoints/epoch_*.pt"))
TABLE = f"per_agent_{PRIMARY_RULE}.csv"
AUDIT_STRIDE = 10  # at least: batches 0, 10, 20, ... of the evaluation pass
AUDIT_AGENTS = 600  # about this many agents per audit where the table is larger
NEAR_TIE_SHARE = 0.01  # audited agents whose grid-search mode may flip to a tied neighbouring cell


def audit_stride(agents: int) -> int:
    return max(AUDIT_STRIDE, agents // AUDIT_AGENTS)


def test_some_committed_run_has_its_checkpoint():
    assert RUNS, f"no committed checkpoint under {RESULTS}/*/checkpoints"


@pytest.mark.parametrize("run", RUNS, ids=[r.name for r in RUNS])
def test_committed_per_agent_table_gives_the_recorded_most_likely_errors(run):
    recorded = json.loads((run / "metrics.json").read_text())["rules"][PRIMARY_RULE]
    table = pd.read_csv(run / TABLE, dtype={"node": str})
    assert len(table) == recorded["agents"] and not table.duplicated(key_columns(table)).any()
    assert (table["history_steps"] >= HISTORY_RULES[PRIMARY_RULE]).all()
    assert float(table["ade"].mean()) == pytest.approx(recorded["ml_ade"], abs=1e-5)
    assert float(table["fde"].mean()) == pytest.approx(recorded["ml_fde"], abs=1e-5)


@pytest.mark.parametrize("run", RUNS, ids=[r.name for r in RUNS])
def test_committed_checkpoint_reproduces_its_per_agent_errors(run, shared_data, one_thread):
    metrics = json.loads((run / "metrics.json").read_text())
    config = json.loads((run / "config.json").read_text())
    model, path = load_model(run)
    assert path.name == f"epoch_{metrics['epochs']:04d}.pt"  # the checkpoint the metrics were computed from
    # the pass that wrote the table: one over the loosest rule's agents, each rule its subset
    table = pd.read_csv(run / TABLE, dtype={"node": str})
    stride = audit_stride(len(table))
    loosest = min(HISTORY_RULES.values())
    cfg = EthUcyEvalConfig(mode="full_dist_mode", min_history=loosest, batch_stride=stride)
    audit = evaluate_eth_ucy(model.eval(), metrics["scene"], cfg, shared_data / "eth_ucy",
                             eth_ucy_config(derivative=config["run"]["derivative"]), progress=False)
    audit = audit[audit["history_steps"] >= HISTORY_RULES[PRIMARY_RULE]]
    keys = key_columns(table)
    merged = audit.merge(table, on=keys, how="left", suffixes=("", "_committed"), validate="one_to_one")
    assert len(merged) >= len(table) / (2 * stride), f"the audit covers about 1/{stride} of the agents"
    assert merged["ade_committed"].notna().all(), "every audited agent is in the committed table"
    np.testing.assert_array_equal(merged["history_steps"], merged["history_steps_committed"])
    # The most-likely trajectory is the best cell of a grid search over the mixture (0.01 m cells): where
    # two cells' densities tie to float precision, a CPU with other floating-point kernels may pick the
    # neighbour. Such near-ties move an agent's error by less than one cell; every other agent must
    # agree within 1e-5 m.
    cell = model.cfg.mode_grid_resolution
    for column in ("ade", "fde"):
        diff = (merged[column] - merged[f"{column}_committed"]).abs()
        ties = diff > 1e-5
        assert ties.mean() <= NEAR_TIE_SHARE, f"{run.name}: {column} differs for {int(ties.sum())} agents"
        assert (diff <= cell).all(), f"{run.name}: {column} differs by {diff.max():.4f} m, more than one grid cell"


# One batch of 2000 samples per agent costs about a minute of CI's CPU, so the sampled audit re-checks one
# run of each derivative (the code path is the same for all); every run with sampled columns is listed.
SAMPLED = [r for r in RUNS if "kde_nll" in pd.read_csv(r / TABLE, nrows=0).columns]
SAMPLED_AUDITED = [r for r in SAMPLED if r.name in ("zara1", "zara1_causal")]
SAMPLED_TOLERANCE = {"ade_best": 1e-5, "fde_best": 1e-5, "kde_nll": 1e-4}  # m, m, nats


def test_the_sampled_audit_covers_both_derivatives():
    derivatives = [json.loads((r / "config.json").read_text())["run"]["derivative"] for r in SAMPLED_AUDITED]
    assert sorted(derivatives) == ["causal", "central"]


@pytest.mark.parametrize("run", SAMPLED_AUDITED, ids=[r.name for r in SAMPLED_AUDITED])
def test_committed_checkpoint_reproduces_its_sampled_metrics(run, shared_data, one_thread):
    """Best-of-20 ADE/FDE and KDE NLL of the first batch of the committed evaluation pass, drawn with
    the run's seed and sample counts (20 and 2000 per agent): the first batch's draws come first from
    the evaluation's generator, so an audit that stops after it draws the same samples."""
    metrics = json.loads((run / "metrics.json").read_text())
    config = json.loads((run / "config.json").read_text())["run"]
    model, _ = load_model(run)
    loosest = min(HISTORY_RULES, key=HISTORY_RULES.get)
    batches = -(-metrics["rules"][loosest]["agents"] // config["eval_batch_size"])
    cfg = EthUcyEvalConfig(mode="full_dist_mode", min_history=HISTORY_RULES[loosest], best_of=config["best_of"],
                           kde_samples=config["kde_samples"], batch_size=config["eval_batch_size"],
                           seed=config["seed"], batch_stride=batches)
    audit = evaluate_eth_ucy(model.eval(), metrics["scene"], cfg, shared_data / "eth_ucy",
                             eth_ucy_config(derivative=config["derivative"]), progress=False)
    audit = audit[audit["history_steps"] >= HISTORY_RULES[PRIMARY_RULE]]
    table = pd.read_csv(run / TABLE, dtype={"node": str})
    merged = audit.merge(table, on=key_columns(table), how="left", suffixes=("", "_committed"),
                         validate="one_to_one")
    assert len(merged) > 0 and merged["ade_committed"].notna().all(), "every audited agent is in the table"
    for column, tolerance in SAMPLED_TOLERANCE.items():
        np.testing.assert_allclose(merged[column], merged[f"{column}_committed"], atol=tolerance, rtol=0,
                                   err_msg=f"{run.name}: {column}")


IN_PROGRESS = paths.REPO_ROOT / "results" / "eth_ucy_in_progress"
UNFINISHED = sorted(IN_PROGRESS.glob("*/checkpoints/epoch_*.pt"))
RESULTS_README = paths.REPO_ROOT / "results" / "README.md"
NOTHING_IN_PROGRESS = "No run is in progress now"


def test_results_readme_lists_exactly_the_runs_in_progress():
    """results/README.md's in-progress section names one bullet per folder under eth_ucy_in_progress,
    or says that none is in progress when the folder is absent or empty."""
    text = RESULTS_README.read_text()
    start = text.index("## eth_ucy_in_progress/<run>/")
    section = text[start:text.index("\n## ", start + 1)]
    listed = re.findall(r"^- `([a-z0-9_]+)/`:", section, flags=re.MULTILINE)
    folders = sorted(p.name for p in IN_PROGRESS.iterdir() if p.is_dir()) if IN_PROGRESS.exists() else []
    assert listed == folders, f"{RESULTS_README}: bullets {listed}, folders {folders} in {IN_PROGRESS}"
    assert (NOTHING_IN_PROGRESS in section) == (not folders), f"{RESULTS_README}: '{NOTHING_IN_PROGRESS}'"
    assert sorted(p.parent.parent.name for p in UNFINISHED) == folders, "each folder holds one checkpoint"


@pytest.mark.parametrize("path", UNFINISHED, ids=[p.parent.parent.name for p in UNFINISHED])
def test_an_unfinished_run_is_resumable_by_the_protocol_and_says_what_trained_it(path):
    """A committed checkpoint of a run still short of its epochs, or trained to them with its evaluation
    still to run (results/README.md): the documented `riskpred eth-ucy --scene S --epochs 100` resume
    accepts it (at the last epoch it only evaluates), and its segments cover every epoch."""
    run = path.parent.parent.name
    scene, _, derivative = run.partition("_")
    assert scene in SPLITS and derivative in ("", "causal"), f"{run}: expected <scene> or <scene>_causal"
    cfg = EthUcyRunConfig(scene=scene, derivative=derivative or "central")
    state = load_checkpoint(path)
    assert path.name == f"epoch_{state['epoch']:04d}.pt" and state["epoch"] <= cfg.epochs
    assert state["config"] == resolved_config(ModelConfig.eth_ucy(), cfg.train_config())  # epochs: 100 too
    assert state.get("data", training_data(cfg)) == training_data(cfg)  # older checkpoints lack it
    assert len(state["history"]) == state["epoch"]
    segments = checkpoint_segments(state)
    assert [s["first_epoch"] for s in segments] == [1] + [s["last_epoch"] + 1 for s in segments[:-1]]
    assert segments[-1]["last_epoch"] == state["epoch"]
    assert all(s.get("recorded", True) and s["dirty"] is False and len(s["commit"]) == 40 for s in segments)


if not UNFINISHED:  # pytest would report the empty parameter set as a skip; the README test covers this state
    del test_an_unfinished_run_is_resumable_by_the_protocol_and_says_what_trained_it
