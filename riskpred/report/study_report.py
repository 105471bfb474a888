"""The study's findings as one markdown page (``riskpred study --report``).

Chapter 04 shows the committed study among figures and diagnostics; this page
holds what a reader of the study asks first, as plain text that can go in a
note or an e-mail: where each run stands and what its epochs and evaluation
cost, whether each evaluated run beats constant velocity, the paper's Tables
I-IV on the evaluated runs (means over seeds, seed standard deviations,
example counts, paired-bootstrap intervals of each scheme's difference to the
baseline) and the verdict on each of the paper's findings, and, where asked,
a study run trained again with a switch changed beside the study's
(``report.variant``). Every number is
computed from the run folders when the page is made, with the same functions
the book calls.
"""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from riskpred.report.bootstrap import BootstrapConfig
from riskpred.report.claims import SeedNoise, check_claims, seeds_evaluated, verdict_counts
from riskpred.report.markdown import frame_markdown
from riskpred.report.slices import SliceConfig
from riskpred.report.study import (
    evaluated_results,
    study_complete,
    study_progress,
    study_status,
    study_versus_constant_velocity,
)
from riskpred.report.tables import build_paper_tables, tables_markdown
from riskpred.report.variant import variant_markdown

RUN_COLUMNS = ["scheme", "seed", "state", "train_hours", "timed_epochs", "eval_hours", "device", "threads"]


def study_report(study_dir: str | Path, label: str, slices: SliceConfig | None = None,
                 bootstrap: BootstrapConfig | None = None, horizon_s: float = 3.0,
                 paper: dict[str, pd.DataFrame] | None = None, noise: SeedNoise | str = SeedNoise.POOLED,
                 variants: Sequence[tuple[Path, str]] = ()) -> str:
    """The page, markdown. ``study_dir`` holds the run folders
    (``report.study.run_folder``), named ``label`` on the page; ``slices`` and
    ``bootstrap`` are those of the tables and the constant-velocity check
    (defaults: the paper's slices, 2000 resamples); ``horizon_s`` the horizon
    of the constant-velocity check (s); ``paper``
    (``paper_reference.paper_tables``) adds the paper's own difference to each
    finding; ``noise`` is the seed-noise rule of the findings
    (``claims.SeedNoise``); ``variants`` (folder, label) pairs of study runs
    trained again with a switch changed, each put beside the study's run at
    the end (``report.variant``). The heading says "so far" while a planned run is
    not evaluated; before any run is evaluated the page says so after the runs'
    states."""
    slices, bootstrap, noise = slices or SliceConfig(), bootstrap or BootstrapConfig(), SeedNoise.parse(noise)
    status = study_status(study_dir)
    parts = ["# The study" if study_complete(status) else "# The study so far", "", study_progress(status, label), "",
             "## Runs", "",
             "Wall-clock hours of the recorded epochs (`train_hours`, over `timed_epochs`) and of the "
             "evaluation (`eval_hours`).", "",
             frame_markdown(status[RUN_COLUMNS].astype({"threads": "Int64"}), 2)]
    results = evaluated_results(study_dir, status)
    if results.empty:
        return "\n".join(parts + ["No run of the study is evaluated yet.", ""])
    versus = study_versus_constant_velocity(study_dir, status, horizon_s)
    parts += [f"## Against constant velocity (most-likely FDE @{horizon_s:g} s, m)", "",
              "`difference` is the mean of `fde_ml - fde_cv` over the same examples, `low` / `high` its "
              f"{100 * bootstrap.confidence:.0f} % paired-bootstrap interval.", "", frame_markdown(versus)]
    tables = build_paper_tables(results, slices, bootstrap)
    parts += ["## Tables I-IV on the evaluated runs", ""]
    parts += tables_markdown(tables)
    parts += ["## The paper's findings", ""] + _claims_part(
        check_claims(tables, paper=paper, noise=noise), results, noise)
    for folder, name in variants:
        parts += variant_markdown(study_dir, folder, name, horizon_s, bootstrap)
    return "\n".join(parts)


NOISE_RULES = {SeedNoise.POOLED: "the seed variance of the cell pooled over every scheme with two or more seeds",
               SeedNoise.BASELINE: "the standard deviation of the baseline's seeds in the cell"}


def _claims_part(claims: pd.DataFrame, results: pd.DataFrame, noise: SeedNoise) -> list[str]:
    """The findings' table, the rule behind ``within seed noise`` and a sentence
    counting the verdicts (lines of markdown)."""
    if claims.empty:
        return ["No scheme besides the baseline is evaluated yet: no finding to check.", ""]
    shown = claims.drop(columns=[c for c in ("paper_baseline", "paper_value") if c in claims.columns])
    shown = shown.assign(horizon_s=shown["horizon_s"].map("{:g}".format))
    rule = (f"A difference no larger than twice its seed standard error `seed_se` ({NOISE_RULES[noise]}, "
            "`seed_df` degrees of freedom) is `within seed noise`, whatever its interval.")
    return [f"Seeds evaluated: {seeds_evaluated(results)}.", "", rule, "", frame_markdown(shown),
            verdict_counts(claims) + ".", ""]
