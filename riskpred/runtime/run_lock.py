"""One ``riskpred train`` per run folder at a time.

Two processes training into one folder (two ``riskpred study`` started on a
two-core machine, a command typed twice) would each resume from the same
epoch file and overwrite each other's epochs. The first process holds
``riskpred.runtime.locks.exclusive`` on a file beside the folder,
``.<name>.train-lock`` (beside, not inside: ``--fresh`` deletes the folder);
a second one is refused in one line before it writes anything. The kernel
releases the lock when its holder exits, however it exits, so a crash leaves
no lock held (at most the empty file, which git ignores).
"""
from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Iterator

from riskpred.runtime import locks


def lock_path(out: str | os.PathLike) -> Path:
    """The lock file of run folder ``out``."""
    out = Path(os.path.abspath(out))
    return out.parent / f".{out.name}.train-lock"


@contextlib.contextmanager
def exclusive_run(out: str | os.PathLike) -> Iterator[None]:
    """Hold run folder ``out`` for this process; ``RuntimeError`` naming it when
    another process holds it."""
    try:
        with locks.exclusive(lock_path(out), wait=False):
            yield
    except locks.LockHeld:
        raise RuntimeError(f"--out {out}: another riskpred train is running in this folder (it holds "
                           f"{lock_path(out).name}); wait for it or choose another --out") from None


def held_elsewhere(out: str | os.PathLike) -> bool:
    """Whether another process holds run folder ``out`` now (``exclusive_run``)."""
    return locks.held(lock_path(out))
