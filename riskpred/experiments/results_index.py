"""``results/README.md``: what the committed results are and how to reproduce them, generated from their files.

``riskpred results-index`` writes it from the ``metrics.json`` / ``config.json``
of every run folder under ``results/``: one table (run, data, epochs,
derivative, the headline metrics, the commit it ran at, the command that
reproduces it), the runs still in progress, and how to continue a run. A test
regenerates it and requires the committed file to be identical, so the README
can never describe results that are not there.
"""
from __future__ import annotations

from pathlib import Path

from riskpred.experiments.eth_ucy_run import reproduce_command
from riskpred.report.markdown import markdown_table
from riskpred.report.validation import load_runs
from riskpred.runtime import paths

NOTHING_IN_PROGRESS = "No run is in progress now"

INTRO = """# Committed results

Small result files of runs too long for CI or the book, each written by a `riskpred` command and
copied here unchanged; the book reads them (chapter 6 reads `eth_ucy/` and `eth_ucy_released/`,
chapters 4 and 5 `city_study/` and `city_released/`, each with a README of its own). This page
is generated from those files by `riskpred results-index` (a test checks that it is current).

- `eth_ucy/<run>/`: `riskpred eth-ucy` on one ETH/UCY leave-one-out split (Trajectron++'s protocol:
  8 observed and 12 predicted steps of 0.4 s; 100 epochs unless the run's name says `_20ep`; central or
  causal derivatives). `metrics.json` holds both history rules (`full_history`, the primary one, and
  `original_rule`), the published numbers and the commit; `training_segments` lists each invocation that
  trained epochs (commit, clean tree or not, device, threads; runs started after commands were recorded
  also `command`); `per_agent_full_history.csv` is the per-agent table (most-likely, and for runs with
  sampled metrics best-of-20 and KDE NLL); `checkpoints/epoch_NNNN.pt` the last checkpoint, which
  `tests/test_eth_ucy_results.py` re-evaluates on a subset of agents (most-likely errors of every run
  within 1e-5 m; best-of-20 and KDE NLL of one batch for zara1 and zara1_causal, same seed and samples).
- `eth_ucy_released/<scene>/`: the Trajectron++ authors' released 100-epoch weights, evaluated without
  training by the very code that evaluates our runs (`riskpred fetch-data --what weights`, then
  `riskpred import-weights --weights cache/public_data/trajectron_weights/eth_ucy/<scene>_attention_radius_3-100.npz
  --config cache/public_data/trajectron_weights/eth_ucy/<scene>_attention_radius_3.config.json
  --out cache/released_eth_ucy/<scene>` and the command in the table).
- `city_released/<scheme>/`: the paper's released nuScenes model of the scheme, evaluated by
  `riskpred evaluate-nuscenes` on every test example of the sample city at the study's settings
  (its README says how to reproduce it; `city_study/README.md` describes the study beside it).

Metrics: ETH/UCY most-likely (ML) and best-of-20 ADE/FDE in m at 12 steps and KDE NLL in nats under the
full-history rule; on the sample city most-likely FDE in m and KDE NLL in nats at 3 s, per agent type.
"""

CONTINUE = """## Continuing a run

Rerunning a run's command resumes from the last checkpoint in its `--out` folder (learning-rate decay,
annealers and shuffling depend only on the step and epoch, so a resumed run equals an uninterrupted one),
and a run whose checkpoint is at its last epoch only evaluates. The command keeps its checkpoints in
`<out>/checkpoints/checkpoints/`, and a committed run keeps the last one in `<run>/checkpoints/`; to
continue a committed run, copy that folder into a working folder and raise `--epochs`:

```bash
mkdir -p cache/eth_ucy/<run>/checkpoints
cp -r results/eth_ucy/<run>/checkpoints cache/eth_ucy/<run>/checkpoints/
riskpred eth-ucy --scene <scene> --epochs 100 [--derivative causal] --out cache/eth_ucy/<run>
```

then copy `metrics.json`, `config.json`, the per-agent table and the new last checkpoint back. A run
still short of its epochs is committed to `eth_ucy_in_progress/<run>/checkpoints/`, so that any machine
can continue it the same way.
"""


def _eth_ucy_metrics(metrics: dict) -> str:
    return (f"ML {metrics['ml_ade']:.3f} / {metrics['ml_fde']:.3f}; best-of-20 {metrics['best_of_20_ade']:.3f} / "
            f"{metrics['best_of_20_fde']:.3f}; NLL {metrics['kde_nll']:.2f}")


def _commit(metrics: dict) -> str:
    commit = metrics.get("commit")
    if not commit:
        return "not recorded"
    return commit[:7] + (" (dirty)" if metrics.get("dirty") else "")


def _eth_ucy_rows(folder: Path) -> list[list[str]]:
    rows = []
    for run in load_runs(folder):
        checkpoint = run.metrics.get("checkpoint")
        if checkpoint:  # an evaluated model: its folder (checkpoints/ above the file) is what --checkpoint takes
            model_dir = Path(checkpoint).parent.parent
            command = (f"riskpred eth-ucy --scene {run.scene} --checkpoint {model_dir} "
                       f"--out {paths.portable(run.directory)}")
        else:
            command = reproduce_command(run)
        rows.append([f"`{folder.name}/{run.name}`", f"ETH/UCY {run.scene}", str(run.epochs), run.derivative,
                     _eth_ucy_metrics(run.metrics), _commit(run.metrics), f"`{command}`"])
    return rows


def _city_rows(folder: Path) -> list[list[str]]:
    """One row per evaluation of ``riskpred evaluate-nuscenes`` in ``folder`` (a scheme each)."""
    import json

    rows = []
    for run in sorted(p for p in folder.glob("*") if (p / "metrics.json").is_file()) if folder.is_dir() else []:
        metrics = json.loads((run / "metrics.json").read_text())
        at3 = {nt: m["3s"] for nt, m in metrics["by_node_type"].items() if "3s" in m}
        text = "; ".join(f"{nt.lower()} FDE {m['fde_ml']:.3f}, NLL {m['kde_nll']:.2f}" for nt, m in sorted(at3.items()))
        rows.append([f"`{folder.name}/{run.name}`", f"sample city {metrics['test_split']}", "released", "central",
                     text, _commit(metrics), f"`{metrics['command']}`"])
    return rows


def _in_progress_section(folder: Path) -> str:
    lines = ["## eth_ucy_in_progress/<run>/", ""]
    runs = sorted(p for p in folder.iterdir() if p.is_dir()) if folder.is_dir() else []
    if not runs:
        lines.append(f"{NOTHING_IN_PROGRESS}: every run above has finished, so the folder is absent.")
    for run in runs:
        checkpoints = sorted((run / "checkpoints").glob("epoch_*.pt"))
        last = checkpoints[-1].name if checkpoints else "no checkpoint"
        lines.append(f"- `{run.name}/`: {last}, continued as described below.")
    return "\n".join(lines) + "\n"


def render_readme(results_root: Path | None = None) -> str:
    """The text of ``results/README.md`` for the result files under ``results_root``."""
    root = Path(results_root) if results_root else paths.REPO_ROOT / "results"
    rows = (_eth_ucy_rows(root / "eth_ucy") + _eth_ucy_rows(root / "eth_ucy_released")
            + _city_rows(root / "city_released"))
    header = ["run", "data", "epochs", "derivative", "metrics", "commit", "command to reproduce"]
    table = markdown_table(header, rows)
    return "\n".join([INTRO, "## Runs", "", *table, "", _in_progress_section(root / "eth_ucy_in_progress"),
                      CONTINUE.rstrip("\n")]) + "\n"
