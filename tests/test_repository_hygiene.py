"""The repository describes the code and the data: result files name no machine's folders."""
from __future__ import annotations

import json
import re

from riskpred.runtime import paths

RESULTS = paths.REPO_ROOT / "results"


def _strings(value):
    if isinstance(value, str):
        yield value
    elif isinstance(value, dict):
        for item in value.values():
            yield from _strings(item)
    elif isinstance(value, list):
        for item in value:
            yield from _strings(item)


def test_committed_result_files_hold_no_absolute_paths():
    offenders = [(str(p.relative_to(paths.REPO_ROOT)), s) for p in sorted(RESULTS.rglob("*.json"))
                 for s in _strings(json.loads(p.read_text())) if re.match(r"^(/|[A-Za-z]:\\)", s)]
    assert offenders == []


def test_portable_paths_are_repo_relative_inside_the_repo(tmp_path):
    assert paths.portable(paths.REPO_ROOT / "cache" / "sample_city") == "cache/sample_city"
    assert paths.portable("cache/x.pt") == "cache/x.pt"
    outside = tmp_path / "nuscenes"
    assert paths.portable(outside) == str(outside)
