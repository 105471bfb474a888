"""results/README.md is generated from the committed result files and must be current."""
from __future__ import annotations

import shutil

from riskpred.cli import main
from riskpred.experiments.results_index import NOTHING_IN_PROGRESS, render_readme
from riskpred.runtime import paths

RESULTS = paths.REPO_ROOT / "results"


def test_the_committed_readme_is_the_generated_one():
    assert (RESULTS / "README.md").read_text() == render_readme(), "run `riskpred results-index`"


def test_every_committed_run_has_a_row_with_its_command():
    text = render_readme()
    runs = sorted(f"{p.parent.parent.name}/{p.parent.name}" for p in RESULTS.glob("*/*/metrics.json"))
    for run in runs:
        row = next(line for line in text.splitlines() if line.startswith(f"| `{run}` |"))
        assert "`riskpred " in row and "--out " in row, run


def test_a_run_in_progress_is_listed(tmp_path):
    root = tmp_path / "results"
    shutil.copytree(RESULTS / "eth_ucy_released", root / "eth_ucy_released")
    (root / "eth_ucy_in_progress" / "zara1" / "checkpoints").mkdir(parents=True)
    (root / "eth_ucy_in_progress" / "zara1" / "checkpoints" / "epoch_0042.pt").write_bytes(b"")
    text = render_readme(root)
    assert "- `zara1/`: epoch_0042.pt" in text and NOTHING_IN_PROGRESS not in text
    assert text.count("| `eth_ucy_released/") == 5


def test_check_fails_on_a_stale_readme(monkeypatch, tmp_path, capsys):
    fake_root = tmp_path / "repo"
    shutil.copytree(RESULTS, fake_root / "results", ignore=shutil.ignore_patterns("*.pt", "*.csv"))
    (fake_root / "results" / "README.md").write_text("stale\n")
    monkeypatch.setattr(paths, "REPO_ROOT", fake_root)
    assert main(["results-index", "--check"]) == 1
    assert "out of date" in capsys.readouterr().out
    assert main(["results-index"]) == 0
    assert main(["results-index", "--check"]) == 0
