"""The public releases riskpred reads: ETH/UCY, released weights, the paper's heatmap counts.

``fetch_public_data`` downloads what is missing (``fetch.py``, checked against
the packaged ``manifest.tsv``) and lays it out as the rest of the package reads
it (``layout.py``), under ``riskpred.runtime.paths.shared_data()``.
"""
from __future__ import annotations

from pathlib import Path
from typing import Optional

from riskpred.data.public.fetch import GROUPS, MIRROR_ENV, FetchError, load_manifest, select
from riskpred.data.public.layout import DOWNLOADS, install

__all__ = ["GROUPS", "MIRROR_ENV", "FetchError", "fetch_public_data"]


def fetch_public_data(what: str = "all", dest: Optional[Path] = None, mirror: Optional[str] = None,
                      progress: bool = True) -> dict:
    """Fetch the releases of group ``what`` into ``dest`` (default: the public-data
    folder) and install them; ``{"dest", "fetched", "present", "installed"}``."""
    from riskpred.data.public.fetch import fetch
    from riskpred.runtime import paths

    dest = Path(dest) if dest else paths.shared_data()
    releases = select(load_manifest(), what)
    report = fetch(releases, dest / DOWNLOADS, mirror=mirror, progress=progress)
    return {"dest": str(dest), **report, "installed": install(releases, dest)}


def missing_public_data(groups, root: Optional[Path] = None) -> Optional[str]:
    """None when every file that ``fetch-data`` installs for ``groups`` is in
    ``root`` (default: the public-data folder); else one line saying what is
    missing and the command that fetches it."""
    from riskpred.data.public.layout import installed_name
    from riskpred.runtime import paths

    root = Path(root) if root else paths.shared_data()
    groups = list(groups)
    wanted = [installed_name(r.file) for g in groups for r in select(load_manifest(), g)]
    absent = [name for name in wanted if name and not (root / name).is_file()]
    if not absent:
        return None
    what = groups[0] if len(groups) == 1 else "all"
    return (f"public data missing in {root}: {len(absent)} of {len(wanted)} files of {' and '.join(groups)} "
            f"(e.g. {absent[0]}); `riskpred fetch-data --what {what}` downloads them (make book runs it)")
