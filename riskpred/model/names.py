"""One-to-one table between riskpred parameter names and the original's.

The original Trajectron++ registers modules by name in a ``ModelRegistrar``
(``PEDESTRIAN/node_history_encoder``, ``VEHICLE->PEDESTRIAN/edge_encoder``
...); the released weights in ``shared/data/trajectron_weights`` are keyed
``<module name>::<torch parameter name>``. :func:`original_name_table` maps
every parameter of a :class:`~riskpred.model.trajectron.Trajectron` to that
key; nothing else needs renaming (LSTM/GRU gate orders are torch's in both).
"""
from __future__ import annotations

from torch import nn

# riskpred sub-module path (inside node_models.<TYPE>) -> original module name suffix
_NODE_MODULES = {
    "history_encoder.lstm": "node_history_encoder",
    "future_encoder.lstm": "node_future_encoder",
    "future_encoder.initial_h": "node_future_encoder/initial_h",
    "future_encoder.initial_c": "node_future_encoder/initial_c",
    "edge_influence_encoder": "edge_influence_encoder",
    "map_encoder": "map_encoder",
    "p_z_x": "p_z_x",
    "hx_to_z": "hx_to_z",
    "q_z_xy": "q_z_xy",
    "hxy_to_z": "hxy_to_z",
    "decoder.state_action": "decoder/state_action",
    "decoder.rnn_cell": "decoder/rnn_cell",
    "decoder.initial_h": "decoder/initial_h",
    "decoder.proj_to_GMM_log_pis": "decoder/proj_to_GMM_log_pis",
    "decoder.proj_to_GMM_mus": "decoder/proj_to_GMM_mus",
    "decoder.proj_to_GMM_log_sigmas": "decoder/proj_to_GMM_log_sigmas",
    "decoder.proj_to_GMM_corrs": "decoder/proj_to_GMM_corrs",
    "dynamics.unicycle_initializer": "unicycle_initializer",
}


def original_name(name: str) -> str:
    """``node_models.VEHICLE.decoder.proj_to_GMM_mus.weight`` ->
    ``VEHICLE/decoder/proj_to_GMM_mus::weight``."""
    head, node_type, rest = name.split(".", 2)
    if head != "node_models":
        raise ValueError(f"parameter name: expected 'node_models.<TYPE>....', got {name!r}")
    if rest.startswith("edge_encoders."):
        _, edge, tail = rest.split(".", 2)  # edge keys contain no '.'
        if not tail.startswith("lstm."):
            raise ValueError(f"parameter name: unexpected edge-encoder parameter {name!r}")
        return f"{edge}/edge_encoder::{tail[len('lstm.'):]}"
    for prefix in sorted(_NODE_MODULES, key=len, reverse=True):
        if rest.startswith(prefix + "."):
            return f"{node_type}/{_NODE_MODULES[prefix]}::{rest[len(prefix) + 1:]}"
    raise ValueError(f"parameter name: no original counterpart for {name!r}")


def original_name_table(model: nn.Module) -> dict[str, str]:
    """{riskpred parameter name: original key} for every parameter of ``model``."""
    return {n: original_name(n) for n, _ in model.named_parameters()}
