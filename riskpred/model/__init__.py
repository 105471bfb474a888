"""Trajectron++ (eccv2020) in PyTorch: typed config, modules, CVAE per node type.

Public entry points: :class:`ModelConfig` (presets ``int_ee_me``, ``eth_ucy``),
:class:`Trajectron` (``loss``, ``predict``, ``step_annealers``) and
:func:`original_name_table` (riskpred -> released-weights parameter names).
"""
from .config import DynamicsLimits, MapEncoderConfig, ModelConfig, NodeTypeConfig
from .names import original_name_table
from .trajectron import PREDICTION_MODES, Trajectron

__all__ = [
    "DynamicsLimits",
    "MapEncoderConfig",
    "ModelConfig",
    "NodeTypeConfig",
    "PREDICTION_MODES",
    "Trajectron",
    "original_name_table",
]
