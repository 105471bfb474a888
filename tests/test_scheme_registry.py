"""A weight scheme is one definition (``risk.schemes``): registered in one
place, it trains, evaluates and reads in tables like the paper's four."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from nuscenes_fixture import FixtureAgent, FixtureScene, straight, write_nuscenes_fixture

from riskpred import cli
from riskpred.report.tables import scheme_label
from riskpred.risk import schemes
from riskpred.risk.schemes import LOCATION_RISK, PAPER_SCHEMES, Factor, Scheme, register_scheme, scheme_names
from riskpred.risk.weights import example_weights
from riskpred.schema.results import RESULT_FILE

T = 14
VERSION = "v0.1-fifth"
# the fifth scheme: location risk, with pedestrians counted twice
FIFTH = Scheme("location_risk+pedestrians", "Location-Risk+Pedestrians", (
    LOCATION_RISK, Factor("pedestrians", None, lambda inputs: np.where(inputs.node_types == "PEDESTRIAN", 2.0, 1.0))))


@pytest.fixture
def fifth_scheme(monkeypatch):
    monkeypatch.setattr(schemes, "_REGISTRY", dict(schemes._REGISTRY))  # this test's registrations end with it
    return register_scheme(FIFTH).name


def _scene(name: str, x0: float) -> FixtureScene:
    agents = [FixtureAgent("vehicle.car", range(T), straight(x0 + 10, 196, 6, 0, T)),
              FixtureAgent("human.pedestrian.adult", range(T), straight(x0 + 20, 214, 1.2, -0.3, T),
                           attribute="pedestrian.moving")]
    return FixtureScene(name, T, straight(x0, 200, 5, 0, T), agents=agents)


def test_the_paper_schemes_come_first_and_a_taken_name_is_refused(fifth_scheme):
    assert scheme_names() == (*PAPER_SCHEMES, fifth_scheme)
    with pytest.raises(ValueError, match="registered already"):
        register_scheme(Scheme(fifth_scheme, "Other"))
    assert register_scheme(FIFTH) is FIFTH  # the same definition again is no conflict


def test_its_weights_are_the_product_of_its_factors(fifth_scheme):
    from riskpred.risk import Grid, RiskHeatmap

    heatmaps = {"town": RiskHeatmap("town", Grid(0, 20, 0, 10, 2, 1), np.zeros((1, 2)), np.array([[1.5, 3.0]]))}
    pos = np.array([[5.0, 5.0], [15.0, 5.0]])
    weights = example_weights(fifth_scheme, ["VEHICLE", "PEDESTRIAN"], ["town", "town"], pos, None, heatmaps)
    np.testing.assert_allclose(weights, [1.5, 6.0])


def test_a_fifth_scheme_trains_and_evaluates_on_the_fixture(fifth_scheme, tmp_path, monkeypatch):
    monkeypatch.setenv("RISKPRED_CACHE", str(tmp_path / "cache"))
    root = write_nuscenes_fixture(tmp_path / "data", [_scene("scene-9201", 200), _scene("scene-9202", 260)],
                                  VERSION, splits={"train": ["scene-9201"], "test": ["scene-9202"]})
    out = tmp_path / "run"
    assert cli.main(["train", "--dataroot", str(root), "--version", VERSION, "--scheme", fifth_scheme,
                     "--epochs", "1", "--kde-samples", "10", "--out", str(out)]) == 0
    table = pd.read_csv(out / RESULT_FILE)
    assert set(table["scheme"]) == {fifth_scheme} and len(table)
    assert json.loads((out / "config.json").read_text())["experiment"]["scheme"] == fifth_scheme
    assert scheme_label(fifth_scheme) == "Location-Risk+Pedestrians"
