"""One run of the study trained again with a switch changed, beside the study.

A variant (``results/city_weights_normalised`` is one: ``location_risk`` seed 0
with ``--loss-normalisation weights``) lives in a folder laid out as the
study's (``report.study.run_folder``) and sees the same data, seed, batches and
numerics as the study's run of that scheme and seed, so the difference between
the two is the switch's, example by example. The comparison below pairs every
test example of the three models (the baseline of that seed, the study's run
and the variant), gives both paired differences with their bootstrap
intervals, and puts the variant beside the range of the study's seeds of the
scheme: a switch whose effect stays within what another seed does is not told
apart from a seed by one run.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from riskpred.report.bootstrap import BootstrapConfig, interval_side, paired_bootstrap
from riskpred.report.markdown import frame_markdown
from riskpred.report.slices import paired_difference, per_example
from riskpred.report.study import evaluated_results, study_status
from riskpred.risk.schemes import PAPER_SCHEMES
from riskpred.schema.results import RESULT_FILE, read_results
from riskpred.schema.runs import STUDY_SEEDS, config_differences, run_evaluated, run_folder

# (node type, result column) compared: the measures of Tables I-IV, and the pedestrians' KDE NLL
VARIANT_MEASURES = (("VEHICLE", "fde_ml"), ("VEHICLE", "kde_nll"), ("PEDESTRIAN", "fde_ml"),
                    ("PEDESTRIAN", "kde_nll"))
VARIANT_COLUMNS = ("node_type", "metric", "examples", "baseline", "study", "variant",
                   "variant_minus_study", "low", "high", "variant_minus_baseline", "baseline_low", "baseline_high",
                   "study_seed_min", "study_seed_max", "study_seeds", "verdict")


def variant_runs(variant_dir: str | Path) -> list[tuple[str, int]]:
    """The (scheme, seed) of every started run in ``variant_dir`` (a run
    folder of the study's layout with its resolved config), in the study's order."""
    return [(scheme, seed) for scheme in PAPER_SCHEMES for seed in STUDY_SEEDS
            if (run_folder(variant_dir, scheme, seed) / "checkpoints" / "config.json").is_file()]


def variant_markdown(study_dir: str | Path, variant_dir: str | Path, label: str, horizon_s: float = 3.0,
                     bootstrap: BootstrapConfig | None = None) -> list[str]:
    """Lines of markdown for the page of ``riskpred study --report --variant``:
    per started run of ``variant_dir`` (named ``label``), its state, what it
    changed against the study's run and, once both are evaluated, the table
    of ``variant_comparison``; ValueError when ``variant_dir`` holds no run."""
    runs = variant_runs(variant_dir)
    if not runs:
        raise ValueError(f"{label}: no run folder (<scheme>/seed<k>/checkpoints/config.json) in it; "
                         "expected a study run trained again with a switch changed")
    lines = []
    for scheme, seed in runs:
        lines += [f"## Variant: `{label}`, {scheme} seed {seed}", "",
                  variant_state(study_dir, variant_dir, scheme, seed) + ".", ""]
        compared = variant_comparison(study_dir, variant_dir, scheme, seed, horizon_s, bootstrap)
        lines += ([f"At {horizon_s:g} s, paired by example (FDE in m, KDE NLL in nats):", "",
                   frame_markdown(compared), ""] if len(compared) else
                  ["No comparison yet: the variant, the study's run and the baseline of its seed are not all "
                   "evaluated.", ""])
    return lines


def variant_state(study_dir: str | Path, variant_dir: str | Path, scheme: str, seed: int) -> str:
    """One line: the variant run's state (``report.study.study_status``) and
    what it changed against the study's run of its scheme and seed."""
    state = study_status(variant_dir, (scheme,), (seed,)).iloc[0]["state"]
    changed = ", ".join(f"`{line}`" for line in variant_change(study_dir, variant_dir, scheme, seed))
    return f"{state}; changed against the study's run: {changed or 'nothing'}"


def variant_change(study_dir: str | Path, variant_dir: str | Path, scheme: str, seed: int) -> list[str]:
    """What the variant changed: ``field: study -> variant`` for every setting
    of the two runs' resolved configs (``checkpoints/config.json``) that
    differs; FileNotFoundError naming the config that is not there."""
    configs = []
    for folder in (run_folder(study_dir, scheme, seed), run_folder(variant_dir, scheme, seed)):
        path = folder / "checkpoints" / "config.json"
        if not path.is_file():
            raise FileNotFoundError(f"{path}: not there; expected the resolved config of a started run")
        configs.append(json.loads(path.read_text()))
    return config_differences(*configs)


def variant_comparison(study_dir: str | Path, variant_dir: str | Path, scheme: str, seed: int,
                       horizon_s: float = 3.0, bootstrap: BootstrapConfig | None = None,
                       baseline: str = "baseline") -> pd.DataFrame:
    """One row per measure of ``VARIANT_MEASURES`` at ``horizon_s`` (s): the
    examples all three models predict, the mean of the study's ``baseline``
    of ``seed``, of the study's ``scheme`` run of ``seed`` and of the variant
    (m for FDE, nats for KDE NLL), ``variant_minus_study`` with its paired
    interval (``low``, ``high``), ``variant_minus_baseline`` with its
    interval, the lowest and highest per-seed mean of the study's evaluated
    ``scheme`` seeds (``study_seeds`` of them, over the same examples) and the
    ``verdict``: "beyond the seeds" where the variant's interval against the
    study's run excludes 0 and its mean lies outside the range of the
    scheme's seeds, else "within the seeds". Empty (with the columns) while
    the variant, the study's run or the baseline of that seed is not evaluated."""
    bootstrap = bootstrap or BootstrapConfig()
    variant = run_folder(variant_dir, scheme, seed)
    needed = (variant, run_folder(study_dir, scheme, seed), run_folder(study_dir, baseline, seed))
    if not all(run_evaluated(folder) for folder in needed):
        return pd.DataFrame(columns=list(VARIANT_COLUMNS))
    seeds = evaluated_results(study_dir, study_status(study_dir, (scheme,)))  # every seed: their range
    runs = pd.concat([read_results(run_folder(study_dir, baseline, seed) / RESULT_FILE).assign(scheme="baseline"),
                      seeds[seeds["seed"] == seed].assign(scheme="study"),
                      read_results(variant / RESULT_FILE).assign(scheme="variant")], ignore_index=True)
    rows = []
    for node_type, metric in VARIANT_MEASURES:
        examples = per_example(runs, metric, node_type, horizon_s).dropna(subset=["baseline", "study", "variant"])
        key = f"variant/{scheme}/{seed}/{node_type}/{metric}/{horizon_s}"
        against_study = paired_bootstrap(paired_difference(examples, "variant", "study"), bootstrap, key + "/study")
        against_baseline = paired_bootstrap(paired_difference(examples, "variant", "baseline"), bootstrap,
                                            key + "/baseline")
        seed_means = _seed_means(seeds, examples, metric, horizon_s)
        outside = not seed_means.min() <= examples["variant"].mean() <= seed_means.max()
        beyond = outside and interval_side(against_study.low, against_study.high) != 0
        rows.append({"node_type": node_type, "metric": metric, "examples": len(examples),
                     "baseline": examples["baseline"].mean(), "study": examples["study"].mean(),
                     "variant": examples["variant"].mean(),
                     "variant_minus_study": against_study.mean, "low": against_study.low, "high": against_study.high,
                     "variant_minus_baseline": against_baseline.mean, "baseline_low": against_baseline.low,
                     "baseline_high": against_baseline.high, "study_seed_min": seed_means.min(),
                     "study_seed_max": seed_means.max(), "study_seeds": len(seed_means),
                     "verdict": "beyond the seeds" if beyond else "within the seeds"})
    return pd.DataFrame(rows, columns=list(VARIANT_COLUMNS))


def _seed_means(seeds: pd.DataFrame, examples: pd.DataFrame, metric: str, horizon_s: float) -> np.ndarray:
    """The mean ``metric`` of each seed of a scheme's result rows over the
    examples of ``examples`` (matched on scene, timestep, agent and node type)."""
    node_type = examples["node_type"].iloc[0]
    rows = seeds[(seeds["node_type"] == node_type) & np.isclose(seeds["horizon_s"], horizon_s)]
    keys = examples[["scene", "t", "agent"]].drop_duplicates()
    return rows.merge(keys, on=["scene", "t", "agent"]).groupby("seed")[metric].mean().to_numpy(np.float64)
