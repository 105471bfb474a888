"""Import released Trajectron++ weights (``.npz`` of plain arrays) into a
riskpred checkpoint directory.

The released archives (``shared/data/trajectron_weights``) key each array
``<module name>::<torch parameter name>`` as the original's registrar named
it; :func:`riskpred.model.names.original_name_table` is the one table that
maps riskpred's parameters onto those keys. The importer checks that the
archive and the model agree exactly (no missing, extra or mis-shaped array)
and writes the same layout as ``riskpred.training.loop``::

    out_dir/config.json                {"model": ModelConfig, "train": TrainConfig, "released": {...}}
    out_dir/checkpoints/epoch_NNNN.pt  epoch = the released epoch, model state dict

so :func:`riskpred.training.checkpoints.load_model` and
:func:`riskpred.training.checkpoints.load_checkpoint` read it like a checkpoint of our own.
The optimizer / scheduler states are not released (empty dicts) and the
annealer step counters start at 0: the import is for evaluation.
"""
from __future__ import annotations

import json
import re
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from riskpred.model.config import DynamicsLimits, ModelConfig
from riskpred.model.names import original_name_table
from riskpred.model.trajectron import Trajectron
from riskpred.runtime.notices import describe
from riskpred.runtime.paths import atomic_write_json
from riskpred.training.checkpoints import checkpoint_path, save_checkpoint
from riskpred.training.config import TrainConfig

# released config key -> ModelConfig field; values must be equal
_SCALAR_FIELDS = {
    "prediction_horizon": "prediction_horizon",
    "minimum_history_length": "minimum_history_length",
    "maximum_history_length": "maximum_history_length",
    "enc_rnn_dim_edge": "enc_rnn_dim_edge",
    "enc_rnn_dim_edge_influence": "enc_rnn_dim_edge_influence",
    "enc_rnn_dim_history": "enc_rnn_dim_history",
    "enc_rnn_dim_future": "enc_rnn_dim_future",
    "dec_rnn_dim": "dec_rnn_dim",
    "MLP_dropout_keep_prob": "mlp_dropout_keep_prob",
    "p_z_x_MLP_dims": "p_z_x_mlp_dims",
    "q_z_xy_MLP_dims": "q_z_xy_mlp_dims",
    "edge_encoding": "edge_encoding",
    "use_map_encoding": "use_map_encoding",
    "N": "N",
    "K": "K",
    "GMM_components": "gmm_components",
    "k": "k",
    "kl_min": "kl_min",
    "kl_weight": "kl_weight",
    "kl_weight_start": "kl_weight_start",
    "kl_crossover": "kl_crossover",
    "kl_sigmoid_divisor": "kl_sigmoid_divisor",
    "tau_init": "tau_init",
    "tau_final": "tau_final",
    "tau_decay_rate": "tau_decay_rate",
    "use_z_logit_clipping": "use_z_logit_clipping",
    "z_logit_clip_start": "z_logit_clip_start",
    "z_logit_clip_final": "z_logit_clip_final",
    "z_logit_clip_crossover": "z_logit_clip_crossover",
    "z_logit_clip_divisor": "z_logit_clip_divisor",
    "log_p_yt_xz_max": "log_p_yt_xz_max",
}
# what the model does not read but must hold for the presets to apply
_REQUIRED = {"edge_state_combine_method": "sum", "edge_influence_combine_method": "attention"}


@dataclass
class ImportResult:
    checkpoint: Path
    preset: str  # "eth_ucy" | "int_ee_me"
    epoch: int
    arrays: int  # number of arrays loaded (= model parameters)


def released_epoch(weights: Path) -> int:
    """The epoch in a released file name ``<stem>-<epoch>.npz``."""
    m = re.search(r"-(\d+)\.npz$", Path(weights).name)
    if not m:
        raise ValueError(f"{weights}: expected a released weights name '<stem>-<epoch>.npz'")
    return int(m.group(1))


def model_config_from_released(hp: dict, source: str = "config") -> tuple[ModelConfig, str]:
    """The riskpred ModelConfig of a released ``.config.json`` (as a dict) and
    the preset it equals: ``int_ee_me`` when VEHICLE is modelled, else
    ``eth_ucy``. Every hyperparameter the model reads is checked against the
    preset; a difference raises a ValueError naming the key. ``dt`` is not in
    the released JSON (it is the environment's): 0.5 s nuScenes, 0.4 s ETH/UCY."""
    for key in ("dynamic", "rnn_kwargs", "map_encoder", "dynamic_edges"):
        if key not in hp:
            raise ValueError(f"{source}: missing key {key!r} (not a Trajectron++ .config.json)")
    preset = "int_ee_me" if "VEHICLE" in hp["dynamic"] else "eth_ucy"
    cfg = getattr(ModelConfig, preset)()
    expected = {"PEDESTRIAN", "VEHICLE"} if preset == "int_ee_me" else {"PEDESTRIAN"}
    if set(hp["dynamic"]) != expected:
        raise ValueError(f"{source}: 'dynamic' node types {sorted(hp['dynamic'])}, expected {sorted(expected)}")
    for key, field_name in _SCALAR_FIELDS.items():
        if key not in hp:
            raise ValueError(f"{source}: missing key {key!r}")
        if hp[key] != getattr(cfg, field_name):
            raise ValueError(f"{source}: {key} = {hp[key]!r}, the {preset} preset has {getattr(cfg, field_name)!r}")
    if hp["rnn_kwargs"].get("dropout_keep_prob") != cfg.rnn_dropout_keep_prob:
        raise ValueError(f"{source}: rnn_kwargs.dropout_keep_prob = {hp['rnn_kwargs'].get('dropout_keep_prob')!r}, "
                         f"the {preset} preset has {cfg.rnn_dropout_keep_prob}")
    if (hp["dynamic_edges"] == "yes") != cfg.dynamic_edges:
        raise ValueError(f"{source}: dynamic_edges = {hp['dynamic_edges']!r}, the {preset} preset has "
                         f"{cfg.dynamic_edges}")
    for key, value in _REQUIRED.items():
        if hp.get(key) != value:
            raise ValueError(f"{source}: {key} = {hp.get(key)!r}, expected {value!r}")
    for nt in cfg.node_types:
        dyn = hp["dynamic"][nt.name]
        if dyn.get("name") != nt.dynamics:
            raise ValueError(f"{source}: dynamic.{nt.name}.name = {dyn.get('name')!r}, expected {nt.dynamics!r}")
        if nt.limits is not None:
            got = DynamicsLimits(**dyn.get("limits", {}))
            if got != nt.limits:
                raise ValueError(f"{source}: dynamic.{nt.name}.limits = {dyn.get('limits')}, "
                                 f"expected {asdict(nt.limits)}")
        if cfg.has_map(nt.name):
            me = hp["map_encoder"].get(nt.name)
            if me is None:
                raise ValueError(f"{source}: map_encoder.{nt.name} missing (use_map_encoding is on)")
            ours = nt.map_encoder
            pairs = {"map_channels": ours.map_channels, "hidden_channels": list(ours.hidden_channels),
                     "masks": list(ours.kernels), "strides": list(ours.strides), "output_size": ours.output_size,
                     "patch_size": list(ours.patch_size), "dropout": ours.dropout,
                     "heading_state_index": ours.heading_state_index}
            for key, value in pairs.items():
                if me.get(key) != value:
                    raise ValueError(f"{source}: map_encoder.{nt.name}.{key} = {me.get(key)!r}, expected {value!r}")
    return cfg, preset


def load_released_state(model: Trajectron, arrays: dict[str, np.ndarray], source: str = "weights") -> dict:
    """A state dict for ``model`` from released ``arrays`` via the name table.
    Raises ValueError naming the first missing, extra or mis-shaped array."""
    table = original_name_table(model)
    params = dict(model.named_parameters())
    wanted = set(table.values())
    for ours, key in table.items():
        if key not in arrays:
            raise ValueError(f"{source}: missing array {key!r} (for riskpred parameter {ours})")
    extra = sorted(set(arrays) - wanted)
    if extra:
        raise ValueError(f"{source}: extra array {extra[0]!r} has no riskpred counterpart ({len(extra)} extra)")
    state = model.state_dict()
    for ours, key in table.items():
        value = np.asarray(arrays[key])
        if tuple(value.shape) != tuple(params[ours].shape):
            raise ValueError(f"{source}: array {key!r} has shape {tuple(value.shape)}, "
                             f"expected {tuple(params[ours].shape)} for {ours}")
        if not np.issubdtype(value.dtype, np.floating):
            raise ValueError(f"{source}: array {key!r} has dtype {value.dtype}, expected floating point")
        state[ours] = torch.from_numpy(value.astype(np.float32))
    return state


def import_released(weights: Path | str, config: Path | str, out_dir: Path | str) -> ImportResult:
    """Read a released ``.npz`` + ``.config.json`` and write a riskpred
    checkpoint directory ``out_dir`` (see the module docstring)."""

    weights, config, out_dir = Path(weights), Path(config), Path(out_dir)
    for path in (weights, config):
        if not path.is_file():
            raise FileNotFoundError(f"released file not found: {path}")
    try:
        hp = json.loads(config.read_text())
    except json.JSONDecodeError as error:
        raise ValueError(f"{config}: not JSON ({error})") from None
    cfg, preset = model_config_from_released(hp, str(config))
    epoch = released_epoch(weights)
    try:  # a truncated or bit-flipped file fails here, in the zip reader or in decompression
        with np.load(weights, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except Exception as error:
        raise ValueError(f"{weights}: not a readable plain-array .npz ({describe(error)}); copy it again "
                         "from the release (shared/data/trajectron_weights/README.md says where)") from None
    path = checkpoint_path(out_dir, epoch)
    others = sorted(p.name for p in (out_dir / "checkpoints").glob("epoch_*.pt") if p != path)
    if others:
        raise ValueError(f"{out_dir}: already holds other checkpoints ({', '.join(others)}), which would be "
                         f"loaded instead of the import; use another output directory")
    model = Trajectron(cfg)
    model.load_state_dict(load_released_state(model, arrays, str(weights)))
    train_cfg = getattr(TrainConfig, preset)(epochs=epoch, learning_rate=hp.get("learning_rate", 0.001))
    full_config = {"model": json.loads(cfg.to_json()), "train": asdict(train_cfg)}
    save_checkpoint(path, epoch, model, {}, {}, [], full_config)
    atomic_write_json(out_dir / "config.json", {**full_config, "released": {
        "weights": str(weights), "config": str(config), "preset": preset, "epoch": epoch}})
    return ImportResult(path, preset, epoch, len(arrays))


# the released nuScenes models by the paper's weight-scheme names (risk.schemes.PAPER_SCHEMES)
RELEASED_NUSCENES = {
    "baseline": "trajectron_int_ee_me",  # the Trajectron++ authors' int_ee_me, epoch 12
    "location_risk": "paper_location_risk_int_ee_me",
    "non_stationary": "paper_no_stationary_int_ee_me",
    "location_risk+non_stationary": "paper_location_risk_no_stationary_int_ee_me",
}
RELEASED_ETH_UCY = ("eth", "hotel", "univ", "zara1", "zara2")


def released_files(weights_root: Path | str, name: str) -> tuple[Path, Path]:
    """(weights .npz, .config.json) of a released model: an ETH/UCY scene
    (``eth_ucy/<scene>_attention_radius_3-100.npz``) or a nuScenes scheme /
    stem of :data:`RELEASED_NUSCENES` (``nuscenes/<stem>-12.npz``)."""
    root = Path(weights_root)
    if name in RELEASED_ETH_UCY:
        stem = root / "eth_ucy" / f"{name}_attention_radius_3"
        return stem.with_name(stem.name + "-100.npz"), stem.with_name(stem.name + ".config.json")
    stem_name = RELEASED_NUSCENES.get(name, name)
    if stem_name not in RELEASED_NUSCENES.values():
        raise ValueError(f"released model {name!r}; expected an ETH/UCY scene {RELEASED_ETH_UCY} or a scheme "
                         f"{tuple(RELEASED_NUSCENES)}")
    stem = root / "nuscenes" / stem_name
    return stem.with_name(stem.name + "-12.npz"), stem.with_name(stem.name + ".config.json")


def import_released_models(weights_root: Path | str, out_root: Path | str, names) -> dict[str, Path]:
    """Import several released models (see :func:`released_files`) into
    ``out_root/<name>`` ('+' written '_'); returns {name: checkpoint directory}."""
    out = {}
    for name in names:
        weights, config = released_files(weights_root, name)
        target = Path(out_root) / name.replace("+", "_")
        import_released(weights, config, target)
        out[name] = target
    return out


def identical_node_weights(weights_root: Path | str, names, node_types=("PEDESTRIAN", "VEHICLE")):
    """Which released nuScenes models share all of a node type's arrays: a
    DataFrame with one row per pair of ``names`` (schemes or stems of
    :data:`RELEASED_NUSCENES`) and one bool column per node type."""
    import pandas as pd

    arrays = {}
    for name in names:
        with np.load(released_files(weights_root, name)[0], allow_pickle=False) as npz:
            arrays[name] = {k: npz[k] for k in npz.files}
    rows = []
    names = list(names)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            row = {"model": a, "other": b}
            for nt in node_types:
                keys = [k for k in arrays[a] if k.startswith(nt + "/")]
                row[nt] = bool(keys) and all(k in arrays[b] and np.array_equal(arrays[a][k], arrays[b][k])
                                             for k in keys)
            rows.append(row)
    return pd.DataFrame(rows)
