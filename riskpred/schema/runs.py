"""A run folder's records: where a run of the study lives, whether it is
evaluated, its training log (``checkpoints/train_log.json``: the loss per epoch
and node type, one record per training segment) and how two resolved configs
differ."""
from __future__ import annotations

import json
from pathlib import Path

from riskpred.schema.results import RESULT_FILE

STUDY_SEEDS = (0, 1, 2)


def run_folder(study_dir: str | Path, scheme: str, seed: int) -> Path:
    """The folder of one run of the study (``+`` in a scheme name is ``_plus_``)."""
    return Path(study_dir) / scheme.replace("+", "_plus_") / f"seed{seed}"


def run_evaluated(folder: str | Path) -> bool:
    """Whether the run in ``folder`` is evaluated: its ``metrics.json`` and result table exist."""
    return (Path(folder) / "metrics.json").is_file() and (Path(folder) / RESULT_FILE).is_file()


def train_log(folder: Path) -> dict:
    """A run's ``checkpoints/train_log.json`` (no epochs, no segments before it started)."""
    path = folder / "checkpoints" / "train_log.json"
    return read_run_json(path) if path.is_file() else {"epoch_losses": [], "segments": []}


def read_run_json(path: Path) -> dict:
    """A JSON file of a run folder; ValueError naming it when it is not valid JSON."""
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: not valid JSON ({err}); expected what `riskpred train` writes") from None


def segment_epochs(segment: dict) -> float:
    """The epochs a training segment trained, counting an epoch it began or
    ended within (``start_batch``, ``stop_batch``) as the share of the epoch's
    ``epoch_batches`` it trained; where that count is not recorded, the
    resuming segment counts the epoch and the interrupted one does not."""
    epochs = segment["last_epoch"] - segment["first_epoch"] + 1.0
    total = segment.get("epoch_batches")
    if total and "start_batch" in segment:
        epochs -= segment["start_batch"] / total
    if "stop_batch" in segment:
        epochs -= 1.0 - (segment["stop_batch"] / total if total else 0.0)
    return epochs


_ABSENT = object()  # a field one of the two dicts lacks


def _shown(value) -> str:
    return "(absent)" if value is _ABSENT else repr(value)


def config_differences(saved: dict, requested: dict, prefix: str = "") -> list[str]:
    """``field: saved -> requested`` for every leaf that differs (nested dicts as ``a.b``): why a run
    cannot resume, and what a variant of a run changed (``report.variant``)."""
    lines = []
    for key in sorted(set(saved) | set(requested), key=str):
        old, new = saved.get(key, _ABSENT), requested.get(key, _ABSENT)
        if isinstance(old, dict) and isinstance(new, dict):
            lines += config_differences(old, new, f"{prefix}{key}.")
        elif old != new:
            lines.append(f"{prefix}{key}: {_shown(old)} -> {_shown(new)}")
    return lines
