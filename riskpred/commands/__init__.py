"""Sub-commands of ``riskpred`` (one module each) and the arguments they share."""
from __future__ import annotations

from riskpred.runtime.devices import check_device

__all__ = ["add_device_arguments", "add_node_types_argument", "add_tensorboard_argument", "apply_threads",
           "check_device", "check_tensorboard", "data_source", "dataclass_defaults", "node_types"]


def dataclass_defaults(cls) -> dict:
    """The default of every field of the dataclass ``cls`` that has a plain one, by
    name: the command-line defaults are the configs' own, never restated."""
    import dataclasses

    return {f.name: f.default for f in dataclasses.fields(cls) if f.default is not dataclasses.MISSING}


def add_device_arguments(parser) -> None:
    """``--device`` (a torch device) and ``--threads`` (torch CPU threads)."""
    parser.add_argument("--device", default="cpu", help="torch device: cpu, cuda, cuda:1 ...")
    parser.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default)")


def add_node_types_argument(parser, all_types: tuple[str, ...], what: str) -> None:
    """``--node-types TYPE [TYPE ...]``: only these agent types (default ``all_types``); ``what`` ends the help."""
    parser.add_argument("--node-types", nargs="+", default=list(all_types), choices=all_types, metavar="TYPE",
                        help=f"only these agent types (default: all): {what}")


def node_types(args) -> tuple[str, ...]:
    """``--node-types`` in the order given, each once."""
    return tuple(dict.fromkeys(args.node_types))


def data_source(args):
    """The ``experiments.config.DataSource`` of ``--dataroot`` (read from the
    working directory, as ``--out`` is; none: the sample city), ``--version``,
    ``--train-split`` and ``--test-split``."""
    import os

    from riskpred.experiments.config import DataSource

    return DataSource(os.path.abspath(args.dataroot) if args.dataroot else None, args.version,
                      train_split=args.train_split, test_split=args.test_split)


def apply_threads(threads: int) -> None:
    """Set torch's intra-op threads from ``--threads`` (0 leaves torch's default)."""
    import torch

    if threads < 0:
        raise ValueError(f"--threads: expected >= 0, got {threads}")
    if threads:
        torch.set_num_threads(threads)


def add_tensorboard_argument(parser) -> None:
    """``--tensorboard DIR``: TensorBoard scalars of every training step (``riskpred.training.loop.ScalarLog``)."""
    parser.add_argument("--tensorboard", metavar="DIR", default=None,
                        help="write TensorBoard scalars of every training step to DIR, per node type: the loss "
                             "and its parts (log-likelihood, KL, mutual information), the KL weight and the "
                             "learning rate; view with: tensorboard --logdir DIR. A resumed run continues the "
                             "step count, and may turn the logging on or off or change DIR")


def check_tensorboard(directory: str | None) -> None:
    """Refuse ``--tensorboard DIR`` before any work: DIR a file, or tensorboard not installed."""
    if directory is None:
        return
    from pathlib import Path

    from riskpred.training.loop import summary_writer_class

    if Path(directory).exists() and not Path(directory).is_dir():
        raise ValueError(f"--tensorboard {directory}: exists and is not a folder")
    summary_writer_class()
