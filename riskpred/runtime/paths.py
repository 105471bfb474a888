"""Where things live: the repository root, the cache, the public data.

Notebook parameters hold paths relative to the repository root, so the same
value works in ``jupyter lab`` (cwd ``notebooks/``), under papermill (cwd
``book/notebooks/``) and under ``pytest --nbval``.
"""
from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
# The first word of a recorded path that lies in the cache (see ``portable``).
CACHE_WORD = "cache"


def resolve(path: str | os.PathLike) -> Path:
    """An absolute path: absolute inputs unchanged, others relative to the repo root."""
    path = Path(os.path.expanduser(str(path)))
    return path if path.is_absolute() else (REPO_ROOT / path).resolve()


def portable(path: str | os.PathLike) -> str:
    """How a result file records ``path``, so that committed results name no
    machine's folders: inside the cache as ``cache/...`` wherever the cache lives
    (``RISKPRED_CACHE`` may put it outside the repository: the sample city is then
    still ``cache/sample_city``), else inside the repository relative to its root,
    else as given (a user's own dataroot elsewhere). ``from_portable`` reads it back."""
    absolute = resolve(path)
    cache = cache_dir()
    if absolute.is_relative_to(cache):
        return str(Path(CACHE_WORD, absolute.relative_to(cache)))
    return str(absolute.relative_to(REPO_ROOT)) if absolute.is_relative_to(REPO_ROOT) else str(path)


def from_portable(recorded: str | os.PathLike) -> Path:
    """The absolute path that ``portable`` recorded as ``recorded``: ``cache/...``
    under this machine's cache, other relative paths under the repository root."""
    path = Path(recorded)
    if not path.is_absolute() and path.parts[:1] == (CACHE_WORD,):
        return cache_dir().joinpath(*path.parts[1:])
    return resolve(path)


def shared_data() -> Path:
    """Real public data (ETH/UCY, released heatmap counts, weights): env
    ``RISKPRED_SHARED_DATA``, default ``<cache>/public_data``, the folder that
    ``riskpred fetch-data`` fills (layout: ``riskpred/data/public/layout.py``)."""
    env = os.environ.get("RISKPRED_SHARED_DATA")
    return resolve(env) if env else cache_dir() / "public_data"


def cache_dir() -> Path:
    """Derived data (sample city, preprocessed scenes, trained models): env
    ``RISKPRED_CACHE``, default ``<repo>/cache``."""
    return resolve(os.environ.get("RISKPRED_CACHE", REPO_ROOT / "cache"))


def atomic_write(path: str | os.PathLike, write) -> Path:
    """Write ``path`` whole or not at all: ``write(handle)`` fills a binary temp
    file in the same folder, which then replaces ``path`` by a rename (a failure
    or interruption leaves no half-written file and removes the temp file). The
    file gets the mode an ordinary ``open`` would give it (0666 less the umask,
    usually 0644), not the temp file's private 0600."""
    import tempfile

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as handle:
            write(handle)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def file_sha256(path: str | os.PathLike) -> str:
    """The sha256 hex digest of a file's bytes, read in blocks of 4 MB."""
    import hashlib

    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 22), b""):
            digest.update(block)
    return digest.hexdigest()


def atomic_write_json(path: str | os.PathLike, obj, compact: bool = False) -> Path:
    """``obj`` as JSON with sorted keys, written by ``atomic_write``: indented
    with a final newline (result and state files, read by people), or
    ``compact`` (no spaces, no newline: the nuScenes tables, read by the devkit)."""
    import json

    text = (json.dumps(obj, sort_keys=True, separators=(",", ":")) if compact
            else json.dumps(obj, indent=2, sort_keys=True) + "\n")
    return atomic_write(path, lambda handle: handle.write(text.encode()))


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """``text`` (UTF-8) written by ``atomic_write``."""
    return atomic_write(path, lambda handle: handle.write(text.encode()))


def _umask() -> int:
    """The process umask (reading it means setting it, so it is set straight back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask
