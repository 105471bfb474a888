"""An exclusive file lock for work on one output folder. Builds wait: of two
processes asked for the same folder at once, the second waits, then finds the
first's build and reuses it. Work that must not run twice at all (a training
run, ``runtime.run_lock``) asks not to wait and is refused instead."""
from __future__ import annotations

import fcntl
import os
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Iterator


class LockHeld(RuntimeError):
    """``exclusive(path, wait=False)`` found ``path`` held by someone else."""


@contextmanager
def exclusive(path: str | os.PathLike, wait: bool = True) -> Iterator[None]:
    """Hold an exclusive ``flock`` on the file ``path`` (created if absent)
    while the block runs; whoever enters meanwhile, another process or
    thread, waits, or with ``wait=False`` gets ``LockHeld``. The file is
    removed on leaving, so that none is left beside the output: a waiter that
    wakes holding the removed file opens ``path`` again and waits for whoever
    holds the new one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX if wait else fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise LockHeld(f"{path}: held by another process") from None
        except BaseException:
            os.close(fd)
            raise
        if _is_file_at(fd, path):
            break
        os.close(fd)
    try:
        yield
    finally:
        with suppress(FileNotFoundError):  # removed by hand meanwhile
            os.unlink(path)  # while still locked: a waiter then sees that its file is gone
        os.close(fd)


def held(path: str | os.PathLike) -> bool:
    """Whether someone holds ``exclusive(path)`` now. Creates nothing: no file
    at ``path``, no holder."""
    try:
        fd = os.open(path, os.O_RDWR)
    except FileNotFoundError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return False
    except BlockingIOError:
        return True
    finally:
        os.close(fd)


def _is_file_at(fd: int, path: Path) -> bool:
    """Whether the open file ``fd`` is still the file at ``path``."""
    try:
        at_path = os.stat(path)
    except FileNotFoundError:
        return False
    held = os.fstat(fd)
    return (held.st_dev, held.st_ino) == (at_path.st_dev, at_path.st_ino)
