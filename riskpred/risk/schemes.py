"""The weight schemes: each one definition, registered by name.

A scheme is a product of per-example factors. Each factor says what it reads
of an example beyond its node type (``needs``: ``"location"``, the example's
map name and raw position and the heatmaps; ``"stationary"``, whether its
history stands still; None, nothing more) and gives a weight per example.
The paper's four schemes are ``PAPER_SCHEMES``, in the order of its tables;
``register_scheme`` adds another, which ``riskpred train`` then accepts by
its name.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

import numpy as np
import torch

from riskpred.risk.heatmap import RiskHeatmap

VEHICLE = "VEHICLE"
NEEDS = ("location", "stationary")


@dataclass(frozen=True)
class WeightInputs:
    """What the factors of a batch of B examples may read (NumPy, on the CPU)."""

    node_types: np.ndarray  # [B] str
    map_names: np.ndarray | None  # [B] str, each example's map (the "location" factors)
    pos_raw: np.ndarray | None  # [B, 2] raw current positions, metres, global frame
    stationary_hist: np.ndarray | None  # [B] bool, the observed history stands still
    heatmaps: Mapping[str, RiskHeatmap] | None  # map name -> location-risk heatmap


@dataclass(frozen=True)
class Factor:
    """One per-example weight: ``weigh(inputs)`` [B] float64, reading only the
    node types and what ``needs`` names."""

    name: str
    needs: str | None  # one of NEEDS, or None: the node types alone
    weigh: Callable[[WeightInputs], np.ndarray]

    def __post_init__(self) -> None:
        if self.needs is not None and self.needs not in NEEDS:
            raise ValueError(f"Factor {self.name}: needs must be one of {NEEDS} or None, got {self.needs!r}")


@dataclass(frozen=True)
class Scheme:
    """A weight scheme: its name (the ``--scheme`` value and the run folder's),
    its label in tables, and the factors whose product weights each example
    (none: every weight 1)."""

    name: str
    label: str
    factors: tuple[Factor, ...] = ()

    def uses(self, need: str) -> bool:
        """Whether a factor of the scheme reads ``need`` (one of NEEDS)."""
        return any(factor.needs == need for factor in self.factors)


def as_numpy(values, name: str, dtype) -> np.ndarray:
    """``values`` over a batch (a tensor on any device, or array-like) as a NumPy array of ``dtype``."""
    if isinstance(values, torch.Tensor):
        values = values.detach().cpu().numpy()
    out = np.asarray(values, dtype=dtype)
    if out.ndim == 0:
        raise ValueError(f"example_weights: {name} must be an array over the batch, got a scalar")
    return out


def location_weights(map_names_per_example: Sequence[str], pos_raw, heatmaps: Mapping[str, RiskHeatmap],
                     outside: float = 1.0) -> np.ndarray:
    """Heatmap weight [B] at ``pos_raw`` [B, 2] (metres, global) on each example's map, by name."""
    pos = as_numpy(pos_raw, "pos_raw", np.float64)
    names = np.asarray(map_names_per_example, dtype=str)
    if pos.ndim != 2 or pos.shape[1] != 2 or names.shape != (pos.shape[0],):
        raise ValueError(f"location_weights: expected pos_raw [B, 2] and B map names, got {pos.shape} "
                         f"and {names.shape}")
    unique_names, which = np.unique(names, return_inverse=True)  # which: [B] index into unique_names
    missing = [n for n in unique_names if n not in heatmaps]
    if missing:
        raise ValueError(f"location_weights: no heatmap for maps {missing}; have {sorted(heatmaps)}")
    weights = np.empty(pos.shape[0], dtype=np.float64)
    for j, name in enumerate(unique_names):  # one pass per map, vectorised over its examples
        rows = which == j
        weights[rows] = heatmaps[name].weight_at(pos[rows], outside=outside)
    return weights


def _location_risk(inputs: WeightInputs) -> np.ndarray:
    """The heatmap weight at the example's position on its own map (1 outside the grid)."""
    return location_weights(inputs.map_names, inputs.pos_raw, inputs.heatmaps)


def _moving_vehicles(inputs: WeightInputs) -> np.ndarray:
    """0 for a vehicle whose history stands still, else 1 (pedestrians always 1)."""
    return ~(inputs.stationary_hist & (inputs.node_types == VEHICLE))


LOCATION_RISK = Factor("location_risk", "location", _location_risk)
MOVING_VEHICLES = Factor("non_stationary", "stationary", _moving_vehicles)

_REGISTRY: dict[str, Scheme] = {}


def register_scheme(scheme: Scheme) -> Scheme:
    """Add ``scheme`` to the schemes known by name; a name taken by another definition is refused."""
    known = _REGISTRY.get(scheme.name)
    if known is not None and known != scheme:
        raise ValueError(f"weight scheme {scheme.name!r} is registered already, as {known}")
    _REGISTRY[scheme.name] = scheme
    return scheme


def scheme_names() -> tuple[str, ...]:
    """Every registered scheme's name, the paper's four first."""
    return tuple(_REGISTRY)


def parse_scheme(scheme: Scheme | str) -> Scheme:
    """The registered ``Scheme`` of a name, with a one-line error listing the known names."""
    if isinstance(scheme, Scheme):
        return scheme
    try:
        return _REGISTRY[scheme]
    except KeyError:
        raise ValueError(f"unknown weight scheme {scheme!r}; expected one of {list(_REGISTRY)}") from None


PAPER_SCHEMES = tuple(register_scheme(s).name for s in (
    Scheme("baseline", "Baseline"),
    Scheme("location_risk", "Location-Risk", (LOCATION_RISK,)),
    Scheme("non_stationary", "Non-Stationary", (MOVING_VEHICLES,)),
    Scheme("location_risk+non_stationary", "Location-Risk+Non-Stationary", (LOCATION_RISK, MOVING_VEHICLES)),
))
