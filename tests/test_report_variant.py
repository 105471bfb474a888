"""A study run trained again with one switch changed (``report.variant``), on
a synthetic study and variant whose differences are known."""
import pytest
from study_factory import GAIN, examples, run

from riskpred import cli
from riskpred.report.bootstrap import BootstrapConfig
from riskpred.report.variant import VARIANT_COLUMNS, variant_change, variant_comparison, variant_markdown

BATCH = {"model": {"loss_normalisation": "batch"}}
WEIGHTS = {"model": {"loss_normalisation": "weights"}}


@pytest.fixture
def study(tmp_path):
    """Seeds 0-2 of the baseline and of location_risk (vehicles GAIN m better); seed k adds 0.02 k m."""
    for seed in (0, 1, 2):
        run(tmp_path / "study", "baseline", seed, 12, examples(seed, 0.0), BATCH)
        run(tmp_path / "study", "location_risk", seed, 12, examples(seed, GAIN), BATCH)
    return tmp_path


def _rows(frame):
    return frame.set_index(["node_type", "metric"])


def test_a_variant_beyond_the_seeds_and_one_within_them(study):
    boot = BootstrapConfig(n_resamples=200)
    # vehicles 0.3 m better than the study's seed 0, pedestrians the same: beyond the seeds' 0.04 m range
    run(study / "variant", "location_risk", 0, 12, examples(0, GAIN + 0.3), WEIGHTS)
    rows = _rows(variant_comparison(study / "study", study / "variant", "location_risk", 0, bootstrap=boot))
    vehicles = rows.loc[("VEHICLE", "fde_ml")]
    assert vehicles["examples"] == 60 and vehicles["study_seeds"] == 3
    assert vehicles["variant_minus_study"] == pytest.approx(-0.3)
    assert vehicles["low"] == pytest.approx(-0.3) and vehicles["high"] == pytest.approx(-0.3)
    assert vehicles["variant_minus_baseline"] == pytest.approx(-GAIN - 0.3)
    assert vehicles["study_seed_max"] - vehicles["study_seed_min"] == pytest.approx(0.04)
    assert vehicles["verdict"] == "beyond the seeds"
    pedestrians = rows.loc[("PEDESTRIAN", "fde_ml")]
    assert pedestrians["variant_minus_study"] == pytest.approx(0.0) and pedestrians["verdict"] == "within the seeds"
    # 0.02 m worse than seed 0 on every example: an interval that excludes 0, but another seed does as much
    run(study / "other", "location_risk", 0, 12, examples(1, GAIN), WEIGHTS)
    rows = _rows(variant_comparison(study / "study", study / "other", "location_risk", 0, bootstrap=boot))
    assert rows.loc[("VEHICLE", "fde_ml"), "low"] == pytest.approx(0.02)
    assert rows.loc[("VEHICLE", "fde_ml"), "verdict"] == "within the seeds"
    assert variant_change(study / "study", study / "other", "location_risk", 0) == [
        "model.loss_normalisation: 'batch' -> 'weights'"]


def test_a_variant_not_yet_evaluated_gives_no_rows(study):
    run(study / "variant", "location_risk", 0, 3, config=WEIGHTS)  # in training
    frame = variant_comparison(study / "study", study / "variant", "location_risk", 0)
    assert frame.empty and list(frame.columns) == list(VARIANT_COLUMNS)
    with pytest.raises(FileNotFoundError, match="seed1/checkpoints/config.json: not there"):
        variant_change(study / "study", study / "variant", "location_risk", 1)


def test_the_study_page_puts_each_variant_run_beside_the_study(study, tmp_path):
    run(study / "variant", "location_risk", 0, 12, examples(0, GAIN + 0.3), WEIGHTS)
    run(study / "variant", "baseline", 1, 5, config=WEIGHTS)  # in training: its state, no table
    out = tmp_path / "page.md"
    assert cli.main(["study", "--dir", str(study / "study"), "--report", str(out), "--bootstrap-resamples", "100",
                     "--variant", str(study / "variant")]) == 0
    page = out.read_text()
    second, first = page.split("## Variant: ")[1:]  # in the study's order of schemes: the baseline first
    assert first.startswith("`") and "location_risk seed 0" in first.splitlines()[0]
    assert "evaluated; changed against the study's run: `model.loss_normalisation: 'batch' -> 'weights'`." in first
    vehicles = [line for line in first.splitlines() if line.startswith("| VEHICLE | fde_ml |")]
    assert len(vehicles) == 1 and "| -0.300 |" in vehicles[0] and vehicles[0].endswith("| beyond the seeds |")
    assert "baseline seed 1" in second and "training: 5 of 12 epochs" in second and "No comparison yet" in second
    with pytest.raises(ValueError, match="no run folder"):
        variant_markdown(study / "study", study / "empty", "empty")
