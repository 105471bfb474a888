"""Lay the downloaded releases out as riskpred reads them, converting checkpoints to arrays.

The public-data folder (``riskpred.runtime.paths.shared_data()``) holds:

- ``original_releases/<file>``: the downloads, byte for byte (``fetch.py``);
- ``eth_ucy/<split>/{train,val,test}/*.txt``: copies of the ETH/UCY text files;
- ``nuscenes_risk_heatmaps/hist<map>_v1.0-trainval.csv`` and ``grid_info_all.csv``;
- ``trajectron_weights/eth_ucy/<scene>_attention_radius_3-100.npz`` (+ ``.config.json``)
  and ``trajectron_weights/nuscenes/{trajectron,paper_<scheme>}_int_ee_me-12.npz``
  (+ ``.config.json``), each ``.npz`` the checkpoint's parameters as plain float32
  arrays keyed ``<registrar key>::<parameter>`` (``legacy_torch.read_module_arrays``),
  and per folder ``parameter_shapes.json`` (name -> shape and module type).
"""
from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Optional

import numpy as np

from riskpred.data.public.fetch import Release, copy_release
from riskpred.data.public.legacy_torch import read_module_arrays
from riskpred.runtime.paths import atomic_write

DOWNLOADS = "original_releases"

_ETH_UCY = re.compile(r"^trajectron_plus_plus/raw/(?P<rest>(eth|hotel|univ|zara1|zara2)/(train|val|test)/[^/]+\.txt)$")
_HEATMAP = re.compile(r"^risk_aware/(?P<name>(hist[^/]+|grid_info_all)\.csv)$")
_ETH_UCY_MODEL = re.compile(r"^trajectron_plus_plus/(?P<stem>\w+_attention_radius_3)/"
                            r"(?P<what>model_registrar-(?P<epoch>\d+)\.pt|config\.json)$")
_NUSCENES_MODEL = re.compile(r"^(?P<source>trajectron_plus_plus|risk_aware)/(?P<stem>\w*int_ee_me)/"
                             r"(?P<what>model_registrar-(?P<epoch>\d+)\.pt|config\.json)$")


def installed_name(file: str) -> Optional[str]:
    """Where the release ``file`` goes in the public-data folder (None: nowhere)."""
    if m := _ETH_UCY.match(file):
        return f"eth_ucy/{m['rest']}"
    if m := _HEATMAP.match(file):
        return f"nuscenes_risk_heatmaps/{m['name']}"
    if m := _ETH_UCY_MODEL.match(file):
        return _weights_name("eth_ucy", m["stem"], m)
    if m := _NUSCENES_MODEL.match(file):
        stem = "trajectron_" + m["stem"] if m["source"] == "trajectron_plus_plus" else "paper_" + m["stem"]
        return _weights_name("nuscenes", stem, m)
    return None


def _weights_name(folder: str, stem: str, match: re.Match) -> str:
    if match["what"] == "config.json":
        return f"trajectron_weights/{folder}/{stem}.config.json"
    return f"trajectron_weights/{folder}/{stem}-{match['epoch']}.npz"


def install(releases: list[Release], root: Path) -> list[str]:
    """Copy or convert every downloaded release of ``releases`` into ``root``'s layout.

    A target newer than its download is kept; ``parameter_shapes.json`` is
    rewritten from the checkpoints each time (reading one takes milliseconds).
    Returns the targets written.
    """
    root = Path(root)
    written, shapes = [], {}
    for release in releases:
        name = installed_name(release.file)
        source, target = root / DOWNLOADS / release.file, root / (name or "")
        if name is None or not source.is_file():
            continue
        fresh = target.is_file() and target.stat().st_mtime >= source.stat().st_mtime
        if source.suffix == ".pt":
            arrays, array_shapes = read_module_arrays(source)
            shapes.setdefault(target.parent, {}).update(array_shapes)
            if not fresh:
                atomic_write(target, lambda handle: np.savez(handle, **arrays))
                written.append(name)
        elif not fresh:
            copy_release(source, target)
            written.append(name)
    for folder, folder_shapes in shapes.items():
        text = json.dumps(folder_shapes, indent=1).encode()
        atomic_write(folder / "parameter_shapes.json", lambda handle: handle.write(text))
    return written
