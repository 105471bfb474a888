"""Download the public releases riskpred uses, checked byte for byte.

``manifest.tsv`` (beside this module) names every file: its path in the
download folder, the URL it is published at (raw GitHub URLs pinned to a
commit), its sha256 and its size in bytes. Three groups:

- ``eth_ucy``: the ETH/UCY leave-one-out text files of the Trajectron++
  eccv2020 repository (``experiments/pedestrians/raw/<split>/...``);
- ``weights``: the Trajectron++ authors' five ETH/UCY and one nuScenes
  checkpoints, and the paper's three nuScenes checkpoints, each with its
  ``config.json``;
- ``heatmaps``: the paper's released location-risk counts per nuScenes map.

A download goes to ``<file>.part`` first and resumes from its length with an
HTTP range request; only a file whose size and sha256 match the manifest is
renamed into place, so a folder never holds a wrong or half-written release.
``mirror`` (or env ``RISKPRED_DATA_MIRROR``) replaces each URL by
``<mirror>/<file>``: an ``http://`` base URL or a local folder laid out like the
download folder.
"""
from __future__ import annotations

import csv
import os
import shutil
import time
import urllib.error
import urllib.parse
import urllib.request
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

from riskpred.runtime.paths import file_sha256

MANIFEST = Path(__file__).with_name("manifest.tsv")
GROUPS = ("eth_ucy", "weights", "heatmaps")
MIRROR_ENV = "RISKPRED_DATA_MIRROR"
CHUNK = 1 << 16  # bytes read per network call


class FetchError(RuntimeError):
    """A release could not be fetched; the message is one line naming the file or host."""


@dataclass(frozen=True)
class Release:
    """One published file: ``file`` is its path in the download folder."""

    file: str
    url: str
    sha256: str
    size: int  # bytes

    @property
    def group(self) -> str:
        """``eth_ucy``, ``weights`` or ``heatmaps`` (see the module docstring)."""
        if "/raw/" in self.file:
            return "eth_ucy"
        if self.file.endswith((".pt", "config.json")):
            return "weights"
        return "heatmaps"


def load_manifest(path: Path = MANIFEST) -> list[Release]:
    """Every release listed in ``path`` (columns file, source_url, sha256, bytes)."""
    with open(path, newline="") as handle:
        return [Release(row["file"], row["source_url"], row["sha256"], int(row["bytes"]))
                for row in csv.DictReader(handle, delimiter="\t")]


def select(releases: list[Release], what: str) -> list[Release]:
    """The releases of one group, or all of them for ``what='all'``."""
    if what != "all" and what not in GROUPS:
        raise ValueError(f"--what: expected all or one of {', '.join(GROUPS)}, got {what!r}")
    return [r for r in releases if what == "all" or r.group == what]


def source_url(release: Release, mirror: Optional[str] = None) -> str:
    """Where ``release`` is read from: its published URL, or ``<mirror>/<file>``."""
    if not mirror:
        return release.url
    if "://" not in mirror:  # a local folder
        return (Path(mirror).resolve() / release.file).as_uri()
    return mirror.rstrip("/") + "/" + urllib.parse.quote(release.file)


def is_present(release: Release, folder: Path) -> bool:
    """``folder/<file>`` exists with the manifest's size and sha256."""
    path = folder / release.file
    return path.is_file() and path.stat().st_size == release.size and file_sha256(path) == release.sha256


def _read_into(url: str, part: Path, expected: int, timeout: float, on_bytes: Callable[[int], None]) -> None:
    """Append the rest of ``url`` to ``part``, asking for the bytes it lacks."""
    have = part.stat().st_size if part.exists() else 0
    if have >= expected:
        return
    request = urllib.request.Request(url, headers={"Range": f"bytes={have}-"} if have else {})
    with urllib.request.urlopen(request, timeout=timeout) as response:
        resumed = getattr(response, "status", None) == 206
        if have and not resumed:  # the server sent the whole file: start over
            on_bytes(-have)
            have = 0
        part.parent.mkdir(parents=True, exist_ok=True)  # only once the source answered
        with open(part, "ab" if resumed else "wb") as handle:
            for block in iter(lambda: response.read(CHUNK), b""):
                handle.write(block)
                on_bytes(len(block))


def download(release: Release, folder: Path, mirror: Optional[str] = None, retries: int = 3,
             timeout: float = 30.0, on_bytes: Callable[[int], None] = lambda n: None) -> Path:
    """Fetch ``release`` into ``folder/<file>``, resuming a ``.part`` left by an interrupted run.

    Network failures are retried ``retries`` times (1, 2, 4 s apart); a size or
    checksum mismatch discards the download and raises at once.
    """
    url = source_url(release, mirror)
    target = folder / release.file
    part = target.with_name(target.name + ".part")
    for attempt in range(retries + 1):
        try:
            _read_into(url, part, release.size, timeout, on_bytes)
            break
        except urllib.error.HTTPError as error:
            if error.code == 416:  # the part file is longer than the file: start over
                part.unlink()
                continue
            raise FetchError(f"{url}: HTTP {error.code} {error.reason}") from None
        except (urllib.error.URLError, OSError) as error:
            if attempt == retries:
                reason = getattr(error, "reason", error)
                host = urllib.parse.urlsplit(url).netloc or url
                raise FetchError(f"cannot reach {host} for {release.file}: {reason} "
                                 f"(no network? --mirror or ${MIRROR_ENV} points at a local copy)") from None
            time.sleep(2 ** attempt)
    size = part.stat().st_size
    digest = file_sha256(part)
    if size != release.size or digest != release.sha256:
        part.unlink()
        raise FetchError(f"{release.file}: got {size} bytes with sha256 {digest[:12]}..., expected "
                         f"{release.size} bytes with sha256 {release.sha256[:12]}... from {url}; discarded")
    os.replace(part, target)
    return target


def fetch(releases: list[Release], folder: Path, mirror: Optional[str] = None, progress: bool = True,
          retries: int = 3, timeout: float = 30.0) -> dict[str, list[str]]:
    """Download every release missing from ``folder``; ``{"fetched": [...], "present": [...]}``.

    One progress bar counts the bytes still to fetch (on a terminal only, so that
    an error stays the one line on stderr in logs).
    """
    from tqdm.auto import tqdm

    mirror = mirror if mirror is not None else os.environ.get(MIRROR_ENV) or None
    folder = Path(folder)
    missing = [r for r in releases if not is_present(r, folder)]
    report = {"fetched": [], "present": [r.file for r in releases if r not in missing]}
    with tqdm(total=sum(r.size for r in missing), unit="B", unit_scale=True, desc="public data",
              disable=True if not progress or not missing else None) as bar:  # None: only on a terminal
        for release in missing:
            bar.set_postfix_str(Path(release.file).name, refresh=False)
            download(release, folder, mirror, retries, timeout, on_bytes=bar.update)
            report["fetched"].append(release.file)
    return report


def copy_release(source: Path, target: Path) -> None:
    """A plain copy of a downloaded text release into the layout riskpred reads."""
    from riskpred.runtime.paths import atomic_write

    with open(source, "rb") as handle:
        atomic_write(target, lambda out: shutil.copyfileobj(handle, out))
