"""paths: whole files with ordinary modes (atomic_write), machine-free recorded paths (portable)."""
from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from riskpred.runtime import paths
from riskpred.runtime.paths import atomic_write


def test_atomic_write_gives_the_umask_mode_not_the_temp_files(tmp_path):
    old = os.umask(0o022)
    try:
        path = atomic_write(tmp_path / "a.json", lambda handle: handle.write(b"{}"))
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == 0o644
    assert path.read_bytes() == b"{}"


def test_atomic_write_leaves_nothing_behind_on_failure(tmp_path):
    def fail(handle):
        handle.write(b"half")
        raise RuntimeError("interrupted")

    with pytest.raises(RuntimeError):
        atomic_write(tmp_path / "b.json", fail)
    assert list(tmp_path.iterdir()) == []


def test_a_command_line_names_repository_paths_relative_to_it(monkeypatch):
    from riskpred.training import provenance
    monkeypatch.delenv(provenance.COMMAND_VARIABLE, raising=False)
    inside = str(paths.REPO_ROOT / "results" / "run")
    with provenance.recorded_command(["train", "--out", inside, f"--dataroot={inside}", "/elsewhere/data"]):
        assert provenance.command_line() == "riskpred train --out results/run --dataroot=results/run /elsewhere/data"
        with provenance.recorded_command(["evaluate"]):  # an inner command keeps the outer one's line
            assert provenance.command_line().startswith("riskpred train ")
    assert provenance.COMMAND_VARIABLE not in os.environ  # restored: the next command notes its own


def test_a_path_in_a_cache_outside_the_repository_is_recorded_as_cache(monkeypatch, tmp_path):
    # The study runs in a second clone whose cache is another folder: its results must still
    # name the sample city as cache/sample_city, and read back to this machine's cache.
    monkeypatch.setenv("RISKPRED_CACHE", str(tmp_path / "elsewhere"))
    city = tmp_path / "elsewhere" / "sample_city"
    assert paths.portable(city) == "cache/sample_city"
    assert paths.from_portable("cache/sample_city") == city
    assert paths.portable(paths.REPO_ROOT / "results" / "run") == "results/run"
    assert paths.from_portable("results/run") == paths.REPO_ROOT / "results" / "run"
    assert paths.portable("/elsewhere/data") == "/elsewhere/data"
    assert paths.from_portable("/elsewhere/data") == Path("/elsewhere/data")


def test_a_path_in_the_default_cache_is_recorded_relative_to_the_repository(monkeypatch):
    monkeypatch.delenv("RISKPRED_CACHE", raising=False)
    city = paths.REPO_ROOT / "cache" / "sample_city"
    assert paths.portable(city) == "cache/sample_city"
    assert paths.from_portable("cache/sample_city") == city
