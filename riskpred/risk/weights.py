"""Per-example loss weights of a weight scheme (``risk.schemes``) for a batch.

Weights are computed from batch metadata alone; this module imports no data
adapter (only the ``Batch`` type, for annotations).
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Mapping, Sequence

import numpy as np
import torch

from riskpred.risk.heatmap import RiskHeatmap
from riskpred.risk.schemes import Scheme, WeightInputs, as_numpy, parse_scheme

if TYPE_CHECKING:
    from riskpred.data.batch import Batch


def example_weights(scheme: Scheme | str, node_type: str | Sequence[str],
                    map_names_per_example: Sequence[str] | None, pos_raw, stationary_hist,
                    heatmaps: Mapping[str, RiskHeatmap] | None):
    """Per-example weights [B] under ``scheme``: the product of its factors.

    ``node_type``: one type for the whole batch or one per example;
    ``pos_raw`` [B, 2] raw current positions (metres, global), needed by the
    location schemes; ``stationary_hist`` [B] bool, needed by the stationary
    schemes. Returns a float32 torch tensor on ``pos_raw``'s device when
    ``pos_raw`` is a tensor, else a float64 NumPy array.
    """
    scheme = parse_scheme(scheme)
    reference = pos_raw if pos_raw is not None else stationary_hist
    if reference is None:
        raise ValueError("example_weights: pass pos_raw or stationary_hist to give the batch size")
    size = len(reference)
    pos = stationary = None
    if scheme.uses("location"):
        if pos_raw is None or map_names_per_example is None or heatmaps is None:
            raise ValueError(f"example_weights: scheme {scheme.name} needs pos_raw, map names and heatmaps")
        pos = as_numpy(pos_raw, "pos_raw", np.float64)
    if scheme.uses("stationary"):
        if stationary_hist is None:
            raise ValueError(f"example_weights: scheme {scheme.name} needs stationary_hist")
        stationary = as_numpy(stationary_hist, "stationary_hist", bool)
        if stationary.shape != (size,):
            raise ValueError(f"example_weights: stationary_hist must have shape [{size}], got {stationary.shape}")
    inputs = WeightInputs(np.broadcast_to(np.asarray(node_type, dtype=str), (size,)),
                          None if map_names_per_example is None else np.asarray(map_names_per_example, dtype=str),
                          pos, stationary, heatmaps)
    weights = np.ones(size, dtype=np.float64)
    for factor in scheme.factors:
        weights *= factor.weigh(inputs)
    if isinstance(reference, torch.Tensor):
        return torch.as_tensor(weights, dtype=torch.float32, device=reference.device)
    return weights


def batch_weights(batch: "Batch", scheme: Scheme | str,
                  heatmaps: Mapping[str, RiskHeatmap] | None) -> torch.Tensor:
    """Weights [B] (float32, on the batch's device) for a ``riskpred.data.batch.Batch``."""
    scheme = parse_scheme(scheme)
    names = None
    if scheme.uses("location"):
        if batch.map_index is None or batch.pos_raw is None:
            raise ValueError(f"batch_weights: scheme {scheme.name} needs batch.map_index and batch.pos_raw")
        index = batch.map_index.detach().cpu().numpy()
        if len(batch.map_names) == 0 or index.min(initial=0) < 0 or index.max(initial=0) >= len(batch.map_names):
            raise ValueError(f"batch_weights: map_index out of range for map_names {batch.map_names}")
        names = np.asarray(batch.map_names, dtype=str)[index]  # [B]
    pos = batch.pos_raw
    if pos is None:
        pos = torch.zeros(batch.size, 2, device=batch.first_history_index.device)
    return example_weights(scheme, batch.node_type, names, pos, batch.stationary_hist, heatmaps)


def weight_batch(batch: "Batch", scheme: Scheme | str,
                 heatmaps: Mapping[str, RiskHeatmap] | None) -> "Batch":
    """The batch with its ``weight`` field set under ``scheme``."""
    return batch.with_weight(batch_weights(batch, scheme, heatmaps))
