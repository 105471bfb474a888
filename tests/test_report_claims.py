"""Claims are checked against the bootstrap interval of the right cell, with the right sign."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from riskpred.report import BootstrapConfig, build_paper_tables
from riskpred.report.claims import Claim, check_claims, seeds_evaluated, verdict, verdict_counts
from riskpred.schema.results import RESULT_COLUMNS


def test_verdict_signs():
    assert verdict(-0.3, -0.1, improves=True) == "supported"
    assert verdict(-0.3, -0.1, improves=False) == "contradicted"
    assert verdict(0.1, 0.3, improves=False) == "supported"
    assert verdict(-0.1, 0.3, improves=True) == "not resolved"
    assert verdict(np.nan, np.nan, improves=True) == "not resolved"


def _results(shift: float) -> pd.DataFrame:
    rng = np.random.default_rng(0)
    n = 400
    base = {
        "seed": 0, "node_type": "VEHICLE", "scene": "scene-1", "t": np.arange(n), "agent": "a", "map_name": "m",
        "x": 0.0, "y": 0.0, "path_length": rng.uniform(0, 30, n), "max_hist_speed": rng.uniform(0, 20, n),
        "location_weight": rng.uniform(1, 10, n), "horizon_s": 3.0, "ade_ml": 1.0, "kde_nll": 0.0,
        "ade_best": 0.5, "fde_best": 0.8,
    }
    fde = rng.uniform(1.0, 3.0, n)
    a = pd.DataFrame({**base, "scheme": "baseline", "fde_ml": fde})
    b = pd.DataFrame({**base, "scheme": "location_risk", "fde_ml": fde + shift + rng.normal(0, 0.01, n)})
    return pd.concat([a, b])[list(RESULT_COLUMNS)]


def test_a_clear_improvement_holds_and_a_regression_is_contradicted():
    claim = (Claim("LR improves all vehicles", "II", "location_risk", 3.0, "all", True),)
    boot = BootstrapConfig(n_resamples=300)
    better = check_claims(build_paper_tables(_results(-0.2), bootstrap=boot), claim)
    assert better.loc[0, "verdict"] == "supported" and better.loc[0, "examples"] == 400
    assert np.isclose(better.loc[0, "difference"], -0.2, atol=0.01)
    worse = check_claims(build_paper_tables(_results(+0.2), bootstrap=boot), claim)
    assert worse.loc[0, "verdict"] == "contradicted"


def test_a_difference_inside_the_seed_spread_is_not_a_finding():
    results = _results(-0.05)
    rng = np.random.default_rng(1)
    extra = results[results["scheme"] == "baseline"].copy()
    extra["seed"] = 1
    extra["fde_ml"] = extra["fde_ml"] + 0.3 + rng.normal(0, 0.01, len(extra))  # a seed 0.3 m worse
    results = pd.concat([results, extra], ignore_index=True)
    claim = (Claim("LR improves all vehicles", "II", "location_risk", 3.0, "all", True),)
    tables = build_paper_tables(results, bootstrap=BootstrapConfig(n_resamples=300))
    out = check_claims(tables, claim)
    assert out.loc[0, "verdict"] == "within seed noise"
    # pooled over the one scheme with two seeds: their std, times sqrt(1/1 + 1/2) for a 1-seed scheme
    assert np.isclose(out.loc[0, "seed_se"], 0.3 / np.sqrt(2) * np.sqrt(1.5), atol=0.01)
    assert out.loc[0, "seed_df"] == 1
    by_baseline = check_claims(tables, claim, noise="baseline")
    assert np.isclose(by_baseline.loc[0, "seed_se"], 0.3 / np.sqrt(2), atol=0.01)


def _seeded(scheme: str, offsets: list[float], shift: float) -> pd.DataFrame:
    """``_results(shift)``'s rows of ``scheme``, once per seed, each seed's FDE moved by its offset (m)."""
    rows = _results(shift)
    one = rows[rows["scheme"] == ("baseline" if scheme == "baseline" else "location_risk")]
    return pd.concat([one.assign(scheme=scheme, seed=k, fde_ml=one["fde_ml"] + off)
                      for k, off in enumerate(offsets)], ignore_index=True)


def test_the_pooled_rule_hears_every_schemes_seeds():
    """The baseline's two seeds agree (0.01 m apart) but location_risk's differ
    by 0.6 m: by the baseline's spread alone its 0.2 m gain is a finding; pooled
    over both schemes it is within seed noise."""
    results = pd.concat([_seeded("baseline", [0.0, 0.01], 0.0),
                         _seeded("location_risk", [-0.3, 0.3], -0.2)], ignore_index=True)
    tables = build_paper_tables(results, bootstrap=BootstrapConfig(n_resamples=300))
    claim = (Claim("LR improves all vehicles", "II", "location_risk", 3.0, "all", True),)
    assert check_claims(tables, claim, noise="baseline").loc[0, "verdict"] == "supported"
    pooled = check_claims(tables, claim)
    assert pooled.loc[0, "verdict"] == "within seed noise" and pooled.loc[0, "seed_df"] == 2
    # std of each scheme's two seed means (ddof 1), pooled with one degree of freedom each; sqrt(1/2 + 1/2)
    expected = np.sqrt((0.01 ** 2 / 2 + 0.6 ** 2 / 2) / 2)
    assert np.isclose(pooled.loc[0, "seed_se"], expected, rtol=1e-6)


def test_without_two_seeds_of_any_scheme_the_interval_alone_decides():
    tables = build_paper_tables(_results(-0.005), bootstrap=BootstrapConfig(n_resamples=300))
    claim = (Claim("LR improves all vehicles", "II", "location_risk", 3.0, "all", True),)
    for rule in ("pooled", "baseline"):
        out = check_claims(tables, claim, noise=rule)
        assert np.isnan(out.loc[0, "seed_se"]) and out.loc[0, "seed_df"] == 0
        assert out.loc[0, "verdict"] == "supported"  # a 5 mm gain on every example: the interval excludes 0
    with pytest.raises(ValueError, match="noise: expected one of pooled, baseline; got 'poled'"):
        check_claims(tables, claim, noise="poled")


def test_verdicts_are_counted_and_seeds_listed_in_the_papers_order():
    claims = pd.DataFrame({"verdict": ["supported", "not resolved", "supported", "contradicted"]})
    assert verdict_counts(claims) == "2 supported, 1 not resolved, 1 contradicted of 4 findings"
    results = pd.DataFrame({"scheme": ["non_stationary", "baseline", "baseline", "location_risk", "baseline"],
                            "seed": [0, 1, 0, 2, 1]})
    assert seeds_evaluated(results) == "baseline 0, 1; location_risk 2; non_stationary 0"


def test_the_seed_noise_bound_is_two_standard_errors():
    """A baseline seed 0.3 m worse gives a seed standard error of about 0.26 m:
    a 0.39 m gain (1.5 of them) is within seed noise, a 0.65 m gain (2.5) a
    finding; the interval alone supports both."""
    rng = np.random.default_rng(1)
    claim = (Claim("LR improves all vehicles", "II", "location_risk", 3.0, "all", True),)
    # shifts less the baseline's 0.15 m seed mean offset: gains of 0.39 and 0.65 m
    for shift, (low, high), expected in ((-0.24, (1.0, 2.0), "within seed noise"), (-0.5, (2.0, 3.0), "supported")):
        results = _results(shift)
        extra = results[results["scheme"] == "baseline"].copy()
        extra["seed"] = 1
        extra["fde_ml"] = extra["fde_ml"] + 0.3 + rng.normal(0, 0.01, len(extra))
        tables = build_paper_tables(pd.concat([results, extra], ignore_index=True),
                                    bootstrap=BootstrapConfig(n_resamples=300))
        out = check_claims(tables, claim)
        ratio = abs(out.loc[0, "difference"]) / out.loc[0, "seed_se"]
        assert low + 0.2 < ratio < high - 0.2
        assert out.loc[0, "ci_high"] < 0  # the interval excludes 0
        assert out.loc[0, "verdict"] == expected
        assert check_claims(tables, claim, noise_factor=ratio - 0.01).loc[0, "verdict"] == "supported"


def test_the_answer_table_puts_the_paper_beside_the_city_and_marks_what_is_not_evaluated():
    from riskpred.report.claims import ANSWER_COLUMNS, PAPER_CLAIMS, answer_table
    from riskpred.report.paper_reference import paper_tables

    paper = paper_tables()
    empty = answer_table(paper)
    assert list(empty.columns) == list(ANSWER_COLUMNS) and len(empty) == len(PAPER_CLAIMS)
    assert (empty["sample city"] == "not evaluated").all() and (empty["paper (nuScenes)"] != "-").all()
    first = PAPER_CLAIMS[0]
    checked = pd.DataFrame([{"claim": first.text, "difference": -0.123, "ci_low": -0.2, "ci_high": -0.05,
                             "verdict": "supported"}])
    row = answer_table(paper, checked).iloc[0]
    assert (row["sample city"], row["95 % interval"], row["verdict"]) == ("-0.12", "[-0.20, -0.05]", "supported")
    assert row["at"] == "4 s, >14m/s"
    expected = paper["I"].loc[first.scheme, (4.0, ">14m/s")] - paper["I"].loc["baseline", (4.0, ">14m/s")]
    assert float(row["paper (nuScenes)"]) == pytest.approx(expected, abs=0.006)
