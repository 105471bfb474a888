"""``riskpred study --report``: the study's findings as one markdown page, on a
synthetic study whose differences are known, and refused input."""

import numpy as np
import pytest
from study_factory import GAIN
from study_factory import examples as _examples
from study_factory import run as _run

from riskpred import cli
from riskpred.report.bootstrap import BootstrapConfig
from riskpred.report.study_report import study_report
from riskpred.risk.schemes import PAPER_SCHEMES
from riskpred.schema.runs import STUDY_SEEDS


@pytest.fixture
def study(tmp_path):
    _run(tmp_path, "baseline", 0, 12, _examples(0, 0.0))
    _run(tmp_path, "baseline", 1, 12, _examples(1, 0.0))
    _run(tmp_path, "location_risk", 0, 12, _examples(0, GAIN))
    _run(tmp_path, "non_stationary", 0, 4)  # in training: on the page, not in its tables
    return tmp_path


def _claims_rows(page: str) -> dict[str, list[str]]:
    """The findings' table of a page: claim -> its cells."""
    section = page.split("## The paper's findings")[1]
    rows = [line.strip("|").split(" | ") for line in section.splitlines() if line.startswith("| ")]
    return {cells[0].strip(): [c.strip() for c in cells] for cells in rows[1:]}


def test_the_page_gives_the_known_differences_and_verdicts(study):
    page = study_report(study, "the study", bootstrap=BootstrapConfig(n_resamples=200))
    assert "3 of 12 runs evaluated, 40 of 144 epochs trained" in page
    assert "| non_stationary | 0 | training: 4 of 12 epochs | 2.00 | 4.00 | - | cpu | 1 |" in page
    assert "| baseline | 1 | VEHICLE | 60 |" in page and page.count("| beats |") == 6
    for key in ("I", "II", "III", "IV"):
        assert f"**Table {key}.**" in page
    claims = _claims_rows(page)
    # only location_risk besides the baseline is evaluated: its 5 findings, no other scheme's
    assert len(claims) == 5 and all("Location-Risk" in c and "+" not in c for c in claims)
    all_vehicles = claims["Location-Risk improves all vehicles (Table II)"]
    # baseline: the mean of its seeds (+0.01 m), so location_risk's difference is -GAIN - 0.01 on every example
    assert float(all_vehicles[4]) == pytest.approx(-GAIN - 0.01, abs=1e-3)
    assert all_vehicles[5] == all_vehicles[6] == all_vehicles[4]  # no spread between the paired examples
    assert all_vehicles[-1] == "supported"
    pedestrians = claims["Location-Risk improves pedestrians slightly (Table IV)"]
    assert float(pedestrians[4]) == pytest.approx(-0.01, abs=1e-3)  # the baseline's seed mean alone
    # |difference| <= twice its seed standard error: the baseline's seed std (0.014 m), the one scheme
    # with two seeds, times sqrt(1/1 + 1/2) for location_risk's one seed against the baseline's two
    assert pedestrians[-1] == "within seed noise"
    assert float(pedestrians[7]) == pytest.approx(0.02 / np.sqrt(2) * np.sqrt(1.5), abs=1e-3)
    assert "pooled over every scheme with two or more seeds, `seed_df` degrees of freedom" in page
    assert page.rstrip().endswith("3 supported, 2 within seed noise of 5 findings.")


def test_a_study_with_nothing_evaluated_says_so(tmp_path):
    _run(tmp_path, "baseline", 0, 2)
    page = study_report(tmp_path, "empty")
    assert "0 of 12 runs evaluated" in page and page.rstrip().endswith("No run of the study is evaluated yet.")


def test_a_complete_study_is_not_headed_so_far(tmp_path):
    for scheme in PAPER_SCHEMES:
        for seed in STUDY_SEEDS:
            _run(tmp_path, scheme, seed, 12, _examples(seed, GAIN if "location" in scheme else 0.0))
    page = study_report(tmp_path, "complete", bootstrap=BootstrapConfig(n_resamples=50))
    assert page.startswith("# The study\n") and "12 of 12 runs evaluated, 144 of 144 epochs trained" in page


def test_the_command_writes_the_page(study, tmp_path, capsys):
    out = tmp_path / "report.md"
    assert cli.main(["study", "--dir", str(study), "--report", str(out), "--bootstrap-resamples", "100"]) == 0
    page = out.read_text()
    assert page.startswith("# The study so far") and "Location-Risk improves all vehicles" in page
    assert cli.main(["study", "--dir", str(study), "--report", "--bootstrap-resamples", "100"]) == 0
    assert capsys.readouterr().out.split("\n", 1)[1] == page  # to the terminal: the same page
    assert cli.main(["study", "--dir", str(study), "--report", str(out), "--bootstrap-resamples", "100",
                     "--seed-noise", "baseline"]) == 0
    by_baseline = out.read_text()
    assert "the standard deviation of the baseline's seeds in the cell" in by_baseline
    assert _claims_rows(by_baseline)["Location-Risk improves pedestrians slightly (Table IV)"][7] == "0.014"


@pytest.mark.parametrize("argv, message", [
    (["--bootstrap-resamples", "0"], "--bootstrap-resamples: expected >= 1, got 0"),
    (["--paper", "no_such_paper.md"], "--paper: no_such_paper.md is not a file"),
    (["--dir", "no_such_study"], "no_such_study is not a folder"),
    (["--variant", "no_such_variant"], "--variant: no_such_variant is not a folder"),
])
def test_bad_report_options_are_refused_before_anything_is_written(study, tmp_path, capsys, argv, message):
    out = tmp_path / "report.md"
    assert cli.main(["study", "--dir", str(study), "--report", str(out), *argv]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and not out.exists()


def test_report_options_without_report_are_refused(study, capsys):
    for option in (["--paper", "paper.md"], ["--seed-noise", "baseline"], ["--variant", "variant"]):
        assert cli.main(["study", "--dir", str(study), "--status", *option]) != 0
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "expected --report with them" in err[0]
