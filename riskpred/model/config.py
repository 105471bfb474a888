"""Typed hyperparameters of the Trajectron++ model (eccv2020 semantics).

Two presets carry the authors' released configurations:

* :meth:`ModelConfig.int_ee_me` - nuScenes, dynamics integration + edge
  encoding + map encoding (``experiments/nuScenes/models/int_ee_me``), dt 0.5 s,
  horizon 6 (3 s), history up to 8 steps, PEDESTRIAN and VEHICLE.
* :meth:`ModelConfig.eth_ucy` - the ETH/UCY "attention radius 3" models
  (``experiments/pedestrians/models/<scene>_attention_radius_3``), dt 0.4 s,
  horizon 12 (4.8 s), history up to 7 steps, PEDESTRIAN only.

Values the original keeps in its JSON but never reads in the model (for
example the Unicycle acceleration / heading-change ``limits``) are kept here
for reference and documented as unused.
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from typing import Optional

from riskpred.data.config import STATE_DIMS  # the batch's state layout per node type, which the model reads

DYNAMICS = ("SingleIntegrator", "Unicycle")
LATENT_TRAIN_MODES = ("enumerate", "gumbel_softmax")
LOSS_NORMALISATIONS = ("batch", "weights")  # what the weighted log-likelihood is divided by


@dataclass
class MapEncoderConfig:
    """CNN over the agent-centric map patch (channels-first, values in [0, 1])."""

    map_channels: int = 3
    hidden_channels: tuple[int, ...] = (10, 20, 10, 1)
    kernels: tuple[int, ...] = (5, 5, 5, 3)
    strides: tuple[int, ...] = (2, 2, 1, 1)
    output_size: int = 32
    dropout: float = 0.5
    # map pixels [-lateral, -behind, +lateral, +ahead]; the patch is 100 x 100
    patch_size: tuple[int, int, int, int] = (50, 10, 50, 90)
    heading_state_index: int = 6

    @property
    def patch_hw(self) -> tuple[int, int]:
        return (self.patch_size[0] + self.patch_size[2], self.patch_size[1] + self.patch_size[3])

    def __post_init__(self) -> None:
        n = len(self.hidden_channels)
        if len(self.kernels) != n or len(self.strides) != n:
            raise ValueError(
                f"MapEncoderConfig: hidden_channels, kernels and strides must have equal length, "
                f"got {n}, {len(self.kernels)}, {len(self.strides)}"
            )


@dataclass
class DynamicsLimits:
    """Unicycle control limits of the released config. The eccv2020 code stores
    them but never applies them; neither do we (see ``dynamics.py``)."""

    max_a: float = 4.0  # m/s^2
    min_a: float = -5.0  # m/s^2
    max_heading_change: float = 0.7  # rad/s
    min_heading_change: float = -0.7  # rad/s


@dataclass
class NodeTypeConfig:
    """Per node type: state size, dynamics model, optional map encoder."""

    name: str
    state_dim: int
    dynamics: str  # "SingleIntegrator" (velocity controls) or "Unicycle" (heading rate, acceleration)
    limits: Optional[DynamicsLimits] = None
    map_encoder: Optional[MapEncoderConfig] = None
    pred_state_dim: int = 2  # predicted state: position [x, y]

    def __post_init__(self) -> None:
        if self.dynamics not in DYNAMICS:
            raise ValueError(f"NodeTypeConfig.dynamics: expected one of {DYNAMICS}, got {self.dynamics!r}")
        if self.name in STATE_DIMS and STATE_DIMS[self.name] != self.state_dim:
            raise ValueError(
                f"NodeTypeConfig.state_dim for {self.name}: expected {STATE_DIMS[self.name]}, got {self.state_dim}"
            )


@dataclass
class ModelConfig:
    """All hyperparameters the model reads. Names follow the original where it
    helps to compare with its JSON (``kl_min``, ``tau_init`` ...)."""

    node_types: tuple[NodeTypeConfig, ...] = ()
    scene_node_types: tuple[str, ...] = ()  # all node types in the environment (edge types are their pairs)
    dt: float = 0.5  # s
    prediction_horizon: int = 6  # steps, training horizon
    minimum_history_length: int = 1
    maximum_history_length: int = 8  # history has maximum_history_length + 1 rows
    # encoders
    enc_rnn_dim_edge: int = 32
    enc_rnn_dim_edge_influence: int = 32
    enc_rnn_dim_history: int = 32
    enc_rnn_dim_future: int = 32
    dec_rnn_dim: int = 128
    rnn_dropout_keep_prob: float = 0.75
    mlp_dropout_keep_prob: float = 0.9
    p_z_x_mlp_dims: Optional[int] = 32
    q_z_xy_mlp_dims: Optional[int] = None
    edge_encoding: bool = True
    use_map_encoding: bool = True
    dynamic_edges: bool = True
    # latent
    N: int = 1
    K: int = 25
    gmm_components: int = 1
    latent_train_mode: str = "enumerate"  # eccv2020 sums over all K latent values; "gumbel_softmax" samples
    k: int = 1  # latent samples per example in training
    kl_min: float = 0.07
    kl_weight: float = 100.0
    kl_weight_start: float = 0.0
    kl_crossover: float = 400.0
    kl_sigmoid_divisor: float = 4.0
    tau_init: float = 2.0
    tau_final: float = 0.05
    tau_decay_rate: float = 0.997
    use_z_logit_clipping: bool = True
    z_logit_clip_start: float = 0.05
    z_logit_clip_final: float = 5.0
    z_logit_clip_crossover: float = 300.0
    z_logit_clip_divisor: float = 5.0
    # likelihood
    log_p_yt_xz_max: float = 6.0
    loss_normalisation: str = "batch"  # "batch": / batch size (paper's code); "weights": / sum of weights
    mode_grid_resolution: float = 0.01  # control units; the original's grid step for the full-mixture mode

    def __post_init__(self) -> None:
        if self.loss_normalisation not in LOSS_NORMALISATIONS:
            raise ValueError(f"ModelConfig.loss_normalisation: expected one of {LOSS_NORMALISATIONS}, "
                             f"got {self.loss_normalisation!r}")
        if self.latent_train_mode not in LATENT_TRAIN_MODES:
            raise ValueError(
                f"ModelConfig.latent_train_mode: expected one of {LATENT_TRAIN_MODES}, got {self.latent_train_mode!r}"
            )
        if self.gmm_components != 1:
            raise ValueError("ModelConfig.gmm_components: only 1 (the released configs) is supported")
        names = [nt.name for nt in self.node_types]
        for n in names:
            if n not in self.scene_node_types:
                raise ValueError(f"ModelConfig.node_types: {n!r} is not in scene_node_types {self.scene_node_types}")

    # ------------------------------------------------------------------ derived
    @property
    def z_dim(self) -> int:
        return self.N * self.K

    def node_type(self, name: str) -> NodeTypeConfig:
        for nt in self.node_types:
            if nt.name == name:
                return nt
        raise ValueError(f"node type {name!r} is not modelled; expected one of {[n.name for n in self.node_types]}")

    def edge_types(self, node_type: str) -> tuple[str, ...]:
        """Edge keys ``"<node_type>-><neighbour type>"`` of one node type, in
        the environment's node-type order (the original's ``get_edge_types``)."""
        if not self.edge_encoding:
            return ()
        return tuple(f"{node_type}->{other}" for other in self.scene_node_types)

    def has_map(self, node_type: str) -> bool:
        return self.use_map_encoding and self.node_type(node_type).map_encoder is not None

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2, sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict) -> "ModelConfig":
        d = dict(d)
        nts = []
        for nt in d.pop("node_types", ()):
            nt = dict(nt)
            lim = nt.pop("limits", None)
            me = nt.pop("map_encoder", None)
            if me is not None:
                me = MapEncoderConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in me.items()})
            nts.append(NodeTypeConfig(**nt, limits=DynamicsLimits(**lim) if lim else None, map_encoder=me))
        d["scene_node_types"] = tuple(d.get("scene_node_types", ()))
        unknown = set(d) - {f for f in cls.__dataclass_fields__}
        if unknown:
            raise ValueError(f"ModelConfig: unknown fields {sorted(unknown)}")
        return cls(node_types=tuple(nts), **d)

    @classmethod
    def from_json(cls, text: str) -> "ModelConfig":
        return cls.from_dict(json.loads(text))

    # ------------------------------------------------------------------ presets
    @classmethod
    def int_ee_me(cls, **overrides) -> "ModelConfig":
        """nuScenes ``int_ee_me``: 2 Hz, horizon 6, history 8, map CNN for VEHICLE."""
        cfg = dict(
            node_types=(
                NodeTypeConfig("PEDESTRIAN", 6, "SingleIntegrator"),
                NodeTypeConfig("VEHICLE", 8, "Unicycle", limits=DynamicsLimits(), map_encoder=MapEncoderConfig()),
            ),
            scene_node_types=("VEHICLE", "PEDESTRIAN"),
            dt=0.5,
            prediction_horizon=6,
            maximum_history_length=8,
            use_map_encoding=True,
        )
        cfg.update(overrides)
        return cls(**cfg)

    @classmethod
    def eth_ucy(cls, **overrides) -> "ModelConfig":
        """ETH/UCY ``<scene>_attention_radius_3``: 2.5 Hz, horizon 12, history 7,
        single integrator, no map."""
        cfg = dict(
            node_types=(NodeTypeConfig("PEDESTRIAN", 6, "SingleIntegrator"),),
            scene_node_types=("PEDESTRIAN",),
            dt=0.4,
            prediction_horizon=12,
            maximum_history_length=7,
            use_map_encoding=False,
        )
        cfg.update(overrides)
        return cls(**cfg)

