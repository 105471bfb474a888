"""Sub-commands of ``riskpred`` (one module each) and the arguments they share."""
from __future__ import annotations


def add_device_arguments(parser) -> None:
    """``--device`` (a torch device) and ``--threads`` (torch CPU threads)."""
    parser.add_argument("--device", default="cpu", help="torch device: cpu, cuda, cuda:1 ...")
    parser.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default)")


def apply_threads(threads: int) -> None:
    """Set torch's intra-op threads from ``--threads`` (0 leaves torch's default)."""
    import torch

    if threads < 0:
        raise ValueError(f"--threads: expected >= 0, got {threads}")
    if threads:
        torch.set_num_threads(threads)
