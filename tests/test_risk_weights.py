"""The four weight schemes, the lookup by map name, and the Batch convenience."""
import numpy as np
import pytest
import torch

from riskpred.data.batch import Batch
from riskpred.risk import Grid, RiskHeatmap, example_weights, location_weights, weight_batch


def two_maps():
    """'north' is a 2 x 2 grid over [0, 10]^2, 'south' a 2 x 2 grid over [100, 120]^2."""
    north = RiskHeatmap("north", Grid(0, 10, 0, 10, 2, 2), np.zeros((2, 2)), np.array([[1.0, 2.0], [3.0, 4.0]]))
    south = RiskHeatmap("south", Grid(100, 120, 100, 120, 2, 2), np.zeros((2, 2)), np.array([[5.0, 6.0], [7.0, 8.0]]))
    return {"north": north, "south": south}


def test_location_lookup_by_name_and_outside():
    maps = two_maps()
    names = ["north", "south", "north", "south", "north"]
    pos = np.array([[1, 1], [101, 119], [9, 9], [50, 50], [-1, 5]], dtype=float)
    # row = y cell from south, col = x cell from west
    np.testing.assert_array_equal(location_weights(names, pos, maps), [1.0, 7.0, 4.0, 1.0, 1.0])


def test_shuffled_map_order_gives_same_weights():
    maps = two_maps()
    reordered = {k: maps[k] for k in ["south", "north"]}
    rng = np.random.default_rng(0)
    names = rng.choice(["north", "south"], 50)
    pos = np.where((names == "north")[:, None], rng.uniform(-2, 12, (50, 2)), rng.uniform(95, 125, (50, 2)))
    a = example_weights("location_risk", "VEHICLE", names, pos, None, maps)
    b = example_weights("location_risk", "VEHICLE", names, pos, None, reordered)
    np.testing.assert_array_equal(a, b)
    # each example equals its own map's cell, found independently
    for name, p, w in zip(names, pos, a):
        g = maps[name].grid
        col, row = int((p[0] - g.x_min) // g.cell_size[0]), int((p[1] - g.y_min) // g.cell_size[1])
        inside = 0 <= col < 2 and 0 <= row < 2
        assert w == (maps[name].weights[row, col] if inside else 1.0)


def test_non_stationary_zeroes_stationary_vehicles_only():
    stationary = np.array([True, False, True])
    pos = np.zeros((3, 2))
    veh = example_weights("non_stationary", "VEHICLE", None, pos, stationary, None)
    ped = example_weights("non_stationary", "PEDESTRIAN", None, pos, stationary, None)
    mixed = example_weights("non_stationary", ["VEHICLE", "PEDESTRIAN", "PEDESTRIAN"], None, pos, stationary, None)
    np.testing.assert_array_equal(veh, [0.0, 1.0, 0.0])
    np.testing.assert_array_equal(ped, [1.0, 1.0, 1.0])
    np.testing.assert_array_equal(mixed, [0.0, 1.0, 1.0])


def test_baseline_and_product_schemes():
    maps = two_maps()
    names = ["north", "north", "south"]
    pos = torch.tensor([[6.0, 6.0], [6.0, 6.0], [111.0, 101.0]])
    stationary = torch.tensor([False, True, False])
    base = example_weights("baseline", "VEHICLE", names, pos, stationary, maps)
    both = example_weights("location_risk+non_stationary", "VEHICLE", names, pos, stationary, maps)
    assert base.dtype == torch.float32 and torch.equal(base, torch.ones(3))
    assert torch.equal(both, torch.tensor([4.0, 0.0, 6.0]))
    ped = example_weights("location_risk+non_stationary", "PEDESTRIAN", names, pos, stationary, maps)
    assert torch.equal(ped, torch.tensor([4.0, 4.0, 6.0]))  # the stationary rule is for vehicles only


def test_errors_are_clear():
    with pytest.raises(ValueError, match="unknown weight scheme 'risky'"):
        example_weights("risky", "VEHICLE", None, np.zeros((1, 2)), np.zeros(1, bool), None)
    with pytest.raises(ValueError, match="no heatmap for maps"):
        location_weights(["elsewhere"], np.zeros((1, 2)), two_maps())


def make_batch(map_index, map_names, pos_raw, stationary, node_type="VEHICLE"):
    b = len(map_index)
    return Batch(node_type=node_type, first_history_index=torch.zeros(b, dtype=torch.long),
                 hist=torch.zeros(b, 9, 8), hist_st=torch.zeros(b, 9, 8), fut=torch.zeros(b, 6, 2),
                 fut_st=torch.zeros(b, 6, 2), fut_len=torch.full((b,), 6), map_index=torch.tensor(map_index),
                 map_names=map_names, pos_raw=torch.tensor(pos_raw), stationary_hist=torch.tensor(stationary))


def test_weight_batch_uses_map_names_not_positions():
    maps = two_maps()
    pos = [[101.0, 101.0], [9.0, 1.0], [200.0, 0.0]]
    a = make_batch([0, 1, 0], ("south", "north"), pos, [False, True, False])
    b = make_batch([1, 0, 1], ("north", "south"), pos, [False, True, False])
    wa = weight_batch(a, "location_risk+non_stationary", maps).weight
    wb = weight_batch(b, "location_risk+non_stationary", maps).weight
    assert torch.equal(wa, torch.tensor([5.0, 0.0, 1.0])) and torch.equal(wa, wb)
    assert torch.equal(weight_batch(a, "location_risk", maps).weight, torch.tensor([5.0, 2.0, 1.0]))
    assert torch.equal(weight_batch(a, "baseline", None).weight, torch.ones(3))


def test_risk_package_does_not_import_the_data_adapters():
    import subprocess
    import sys

    code = "import sys, riskpred.risk; print(sorted(m for m in sys.modules if m.startswith('riskpred.data')))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_location_weights_read_a_tensor_of_positions_as_its_array():
    maps, names = two_maps(), ["north", "south"]
    pos = np.array([[9.0, 9.0], [101.0, 119.0]])
    np.testing.assert_array_equal(location_weights(names, torch.tensor(pos), maps), location_weights(names, pos, maps))
