"""Location-risk heatmaps, the weight schemes and per-example loss weights (the paper's method).

Needs no model; imports no data adapter (the ``Batch`` type only, for annotations).
"""
from riskpred.risk.grid import Grid
from riskpred.risk.heatmap import (
    ROLE_MOVING_VEHICLE,
    ROLE_OTHER,
    ROLE_VRU,
    HeatmapConfig,
    InteractionLocation,
    Interactions,
    RiskHeatmap,
    build_heatmap,
    closest_interactions,
    count_on_grid,
    interaction_points,
    load_heatmaps,
    normalize_counts,
    save_heatmaps,
)
from riskpred.risk.paper_counts import (
    PAPER_MAPS,
    paper_heatmaps,
    place_paper_counts,
    read_grid_info,
    summarize_heatmaps,
)
from riskpred.risk.schemes import (
    PAPER_SCHEMES,
    Factor,
    Scheme,
    WeightInputs,
    location_weights,
    parse_scheme,
    register_scheme,
    scheme_names,
)
from riskpred.risk.weights import batch_weights, example_weights, weight_batch

__all__ = [
    "Grid", "ROLE_MOVING_VEHICLE", "ROLE_OTHER", "ROLE_VRU", "HeatmapConfig", "InteractionLocation",
    "Interactions", "RiskHeatmap", "build_heatmap", "closest_interactions", "count_on_grid",
    "interaction_points", "load_heatmaps", "normalize_counts", "save_heatmaps", "PAPER_MAPS",
    "paper_heatmaps", "place_paper_counts", "read_grid_info", "summarize_heatmaps", "PAPER_SCHEMES", "Factor",
    "Scheme", "WeightInputs", "location_weights", "parse_scheme", "register_scheme", "scheme_names", "batch_weights",
    "example_weights", "weight_batch",
]
