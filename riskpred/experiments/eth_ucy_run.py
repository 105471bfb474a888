"""Train and evaluate Trajectron++ on one ETH/UCY leave-one-out split.

The published protocol (Trajectron++ eccv2020, ``attention_radius_3``
models): train on ``<scene>/train`` (the four other scenes; examples with at
least 1 history and 12 future steps, rotation augmentation in 15 degree
steps), batch 256, Adam lr 0.001 with 0.9999 decay per batch, 100 epochs;
evaluate on ``<scene>/test`` 12 steps (4.8 s) ahead. Evaluation runs under two
history rules, because the original's published numbers used one and its
authors later said another was meant (Trajectron++ issue #10):

* ``full_history`` (``min_history`` 7: 8 observed points), the rule as meant,
  and the primary result;
* ``original_rule`` (``min_history`` 1: the default of the original's
  ``predict``, which its evaluation script left in place), as published.

"Most likely" is the original's pedestrian one, the mode of the full
25-latent mixture (``full_dist_mode``); best-of-20 is chosen per agent from
20 of the samples; KDE NLL uses ``kde_samples`` (2000 in the original) on the
agents with the full 12-step future. By default one evaluation pass over the
original rule's agents serves both rules (``shared_evaluation``): the input of
an agent is the same under either rule, so each rule's table is the subset of
that pass with enough history.
"""
from __future__ import annotations

import dataclasses
import json
import re
import time
from pathlib import Path
from typing import Optional

import pandas as pd
import torch

from riskpred.data.config import DataConfig
from riskpred.data.eth_ucy import EthUcyReader
from riskpred.data.examples import ExampleBuilder
from riskpred.experiments.config import EthUcyEvalConfig, EthUcyRunConfig
from riskpred.experiments.eth_ucy_eval import evaluate_eth_ucy, published_eth_ucy_table, require_eth_ucy_model
from riskpred.model.config import ModelConfig
from riskpred.model.trajectron import Trajectron
from riskpred.report.validation import EthUcyRun
from riskpred.runtime import paths
from riskpred.runtime.paths import atomic_write_json
from riskpred.schema.eth_ucy import HISTORY_RULES, METRIC_KEYS, PRIMARY_RULE
from riskpred.schema.results import column_means
from riskpred.training import distributed
from riskpred.training.checkpoints import load_model
from riskpred.training.loop import TrainResult, train
from riskpred.training.provenance import command_line, invocation, source_commit


def _epoch_batches(scenes, data_config: DataConfig, cfg: EthUcyRunConfig, builder: ExampleBuilder):
    """Epoch -> this process's pedestrian training batches (``distributed.training_batches``)."""
    def batches(epoch: int):
        return distributed.training_batches(scenes, "PEDESTRIAN", data_config, builder, batch_size=cfg.batch_size,
                                            shuffle=True, seed=cfg.seed * 1000 + epoch, augment=cfg.augment)

    return batches


def training_data(cfg: EthUcyRunConfig) -> dict:
    """What the batches of ``cfg`` are drawn from, beyond the model and
    training configs: stored in the checkpoints, so a run copied into another
    out_dir cannot be resumed on another split, derivative or batching."""
    return {"dataset": "eth_ucy", "scene": cfg.scene, "derivative": cfg.derivative,
            "batch_size": cfg.batch_size, "augment": cfg.augment}


def train_eth_ucy(cfg: EthUcyRunConfig, out_dir: Path, root: Path | str | None = None,
                progress: bool = True, commit: dict | None = None,
                tensorboard_dir: Path | str | None = None) -> tuple[TrainResult, dict]:
    """Train on ``<root>/<scene>/train`` into ``out_dir/checkpoints`` (resumed
    when present; the epochs this call trains are recorded with ``commit`` and
    the machine, ``provenance.invocation``; per-step TensorBoard scalars go to
    ``tensorboard_dir`` when given); returns the training result and a report
    of the data."""
    root = Path(root) if root else paths.shared_data() / "eth_ucy"
    data_config = cfg.data_config()
    scenes, report = EthUcyReader(root, cfg.scene).read("train", data_config)
    builder = ExampleBuilder(scenes, "PEDESTRIAN", data_config)
    report = {**report, "train_examples": len(builder.index())}
    torch.manual_seed(cfg.seed)
    model = Trajectron(ModelConfig.eth_ucy())
    result = train(model, _epoch_batches(scenes, data_config, cfg, builder), cfg.train_config(),
                   Path(out_dir) / "checkpoints", device=cfg.device, progress=progress,
                   provenance=invocation(cfg.device, commit), data=training_data(cfg),
                   tensorboard_dir=tensorboard_dir)
    return result, report


def evaluate_split(model: Trajectron, cfg: EthUcyRunConfig, root: Path | str | None = None,
                   progress: bool = True) -> dict[str, tuple[pd.DataFrame, float]]:
    """Per-agent tables and wall times (s) of the test split, one per history
    rule; with ``cfg.shared_evaluation`` one pass serves every rule and each
    rule reports that pass's time."""

    def one_pass(min_history: int) -> tuple[pd.DataFrame, float]:
        eval_cfg = EthUcyEvalConfig(mode="full_dist_mode", min_history=min_history, best_of=cfg.best_of,
                                    kde_samples=cfg.kde_samples, batch_size=cfg.eval_batch_size, seed=cfg.seed,
                                    device=cfg.device)
        start = time.perf_counter()
        table = evaluate_eth_ucy(model, cfg.scene, eval_cfg, root, cfg.data_config(), progress=progress)
        return table, time.perf_counter() - start

    if not cfg.shared_evaluation:
        return {rule: one_pass(min_history) for rule, min_history in HISTORY_RULES.items()}
    table, seconds = one_pass(min(HISTORY_RULES.values()))
    return {rule: (table[table["history_steps"] >= min_history].reset_index(drop=True), seconds)
            for rule, min_history in HISTORY_RULES.items()}


def rule_metrics(table: pd.DataFrame, seconds: float, min_history: int) -> dict:
    """Means of one per-agent table under the names of ``METRIC_KEYS`` (NaN
    for the sampled ones of a most-likely-only evaluation)."""
    means = column_means(table, dict(zip(METRIC_KEYS, ("ade", "fde", "ade_best", "fde_best", "kde_nll"))), "agents")
    kde_agents = int(table["kde_nll"].notna().sum()) if "kde_nll" in table else 0  # full futures only
    return {**means, "kde_agents": kde_agents, "min_history": min_history, "most_likely_mode": "full_dist_mode",
            "seconds": round(seconds, 2)}


def published_row(scene: str, readme: Path | str | None = None) -> Optional[dict]:
    """The published Trajectron++ numbers of ``scene`` under ``METRIC_KEYS``
    (``eth_ucy_eval.PUBLISHED_ETH_UCY``, or the table of a ``readme`` given),
    or None when that README is absent."""
    try:
        table = published_eth_ucy_table(readme)
    except FileNotFoundError:
        return None
    if scene not in table.index:
        return None
    row = table.loc[scene]
    names = dict(zip(("ML ADE", "ML FDE", "best-of-20 ADE", "best-of-20 FDE", "KDE NLL"), METRIC_KEYS))
    return {names[k]: float(v) for k, v in row.items() if k in names}


def run_eth_ucy(cfg: EthUcyRunConfig, out_dir: Path | str, root: Path | str | None = None,
                progress: bool = True, fresh: bool = False, tensorboard_dir: Path | str | None = None) -> dict:
    """Train (or resume) and evaluate one split; writes ``metrics.json``,
    ``config.json`` and ``per_agent_<rule>.csv`` to ``out_dir`` (and the
    training's TensorBoard scalars to ``tensorboard_dir`` when given)."""
    import shutil

    out_dir = Path(out_dir)
    if fresh and out_dir.exists():
        shutil.rmtree(out_dir)
    commit = source_commit(outputs=out_dir)  # the code as it is when the run starts (its modules are loaded by now)
    start = time.perf_counter()
    result, report = train_eth_ucy(cfg, out_dir, root, progress, commit, tensorboard_dir)
    train_seconds = time.perf_counter() - start
    if not distributed.is_rank_zero():
        return {}
    model, _ = load_model(out_dir / "checkpoints", device=cfg.device)
    training = {"epochs": len(result.epoch_losses),  # the history spans resumed epochs too
                "train_examples_per_epoch": report["train_examples"],
                "train_seconds_this_invocation": round(train_seconds, 1),
                # which invocation (commit, threads, start time) trained which epochs
                "training_segments": result.segments,
                "epoch_losses": [h["PEDESTRIAN"] for h in result.epoch_losses]}
    return _evaluate_and_write(model, cfg, out_dir, root, progress, training, commit)


def evaluate_checkpoint(cfg: EthUcyRunConfig, checkpoint_dir: Path | str, out_dir: Path | str,
                        root: Path | str | None = None, progress: bool = True) -> dict:
    """Evaluate a trained checkpoint (e.g. the authors' released weights, after
    ``riskpred import-weights``, or a run folder) exactly as ``run_eth_ucy``
    evaluates its own model, without training; the same files, ``epochs`` read from the
    checkpoint's name and ``checkpoint`` naming it."""
    commit = source_commit()
    checkpoint_dir = Path(checkpoint_dir)
    model, path = load_model(checkpoint_dir, device=cfg.device)
    require_eth_ucy_model(model, f"checkpoint {checkpoint_dir}")
    run_config = checkpoint_dir / "config.json"  # a run folder of riskpred eth-ucy says how it was trained
    trained = json.loads(run_config.read_text()).get("run") if run_config.is_file() else None
    if isinstance(trained, dict) and trained.get("derivative", cfg.derivative) != cfg.derivative:
        raise ValueError(f"{run_config}: the model was trained with derivative {trained['derivative']!r}, "
                         f"the evaluation asks for {cfg.derivative!r} (pass --derivative {trained['derivative']})")
    epoch = re.fullmatch(r"epoch_(\d+)\.pt", path.name)
    training = {"epochs": int(epoch.group(1)) if epoch else None, "epoch_losses": [],
                "checkpoint": paths.portable(path)}
    return _evaluate_and_write(model, cfg, Path(out_dir), root, progress, training, commit)


def _evaluate_and_write(model: Trajectron, cfg: EthUcyRunConfig, out_dir: Path, root, progress: bool,
                        training: dict, commit: dict) -> dict:
    from riskpred.schema.results import write_csv

    evaluations = evaluate_split(model, cfg, root, progress)
    metrics: dict = {"scene": cfg.scene, "derivative": cfg.derivative, **training,
                     "primary_rule": PRIMARY_RULE, "shared_evaluation": cfg.shared_evaluation, "rules": {}}
    for rule, (table, seconds) in evaluations.items():
        write_csv(table, out_dir / f"per_agent_{rule}.csv")
        metrics["rules"][rule] = rule_metrics(table, seconds, HISTORY_RULES[rule])
    metrics.update({k: metrics["rules"][PRIMARY_RULE][k] for k in METRIC_KEYS})
    metrics["published"] = published_row(cfg.scene)
    metrics.update(commit)
    metrics["command"] = command_line()
    atomic_write_json(out_dir / "metrics.json", metrics)
    atomic_write_json(out_dir / "config.json", {"run": dataclasses.asdict(cfg), "data": cfg.data_config().to_dict(),
                                         "model": json.loads(model.cfg.to_json()),
                                         # an evaluated checkpoint was trained elsewhere: its own config says how
                                         "train": None if "checkpoint" in training
                                         else dataclasses.asdict(cfg.train_config()),
                                         "checkpoint": training.get("checkpoint"),
                                         "history_rules": HISTORY_RULES, **commit})
    return metrics


# run-config field -> the `riskpred eth-ucy` option that sets it (the others have no option or no effect on results)
_OPTIONS = {"seed": "--seed", "batch_size": "--batch-size", "learning_rate": "--learning-rate",
            "best_of": "--best-of", "kde_samples": "--kde-samples"}


def reproduce_command(run: EthUcyRun) -> str:
    """The ``riskpred eth-ucy`` command line that retrains and re-evaluates
    ``run`` into its folder (options left at their defaults are omitted)."""
    settings = run.config["run"]
    defaults = {f.name: f.default for f in dataclasses.fields(EthUcyRunConfig) if f.default is not dataclasses.MISSING}
    parts = ["riskpred eth-ucy", f"--scene {run.scene}", f"--epochs {run.epochs}"]
    if run.derivative != defaults["derivative"]:
        parts.append(f"--derivative {run.derivative}")
    if settings.get("augment", defaults["augment"]) is False:
        parts.append("--no-augment")
    for field_name, option in _OPTIONS.items():
        value = settings.get(field_name, defaults[field_name])
        if value != defaults[field_name]:
            parts.append(f"{option} {value}")
    if not settings.get("shared_evaluation", False):  # a config without the field predates the shared pass
        parts.append("--separate-evaluation")
    parts.append(f"--out {paths.portable(run.directory)}")
    return " ".join(parts)
