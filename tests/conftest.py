"""Shared fixtures: the repo root, the shared data folder, the sample city."""
from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch

from riskpred.runtime import paths


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return paths.REPO_ROOT


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The developers' and CI's copy of the public data with the reference files made
    by the original code (env ``RISKPRED_SHARED_DATA``, default ``<repo>/../shared/data``);
    users' machines have the fetched folder instead (``riskpred fetch-data``)."""
    root = paths.resolve(os.environ.get("RISKPRED_SHARED_DATA") or paths.REPO_ROOT.parent / "shared" / "data")
    if not root.is_dir():
        pytest.skip(f"shared data not found at {root} (set RISKPRED_SHARED_DATA)")
    return root


@pytest.fixture(scope="module")
def one_thread():
    """One intra-op torch thread: the CI box is small and shared, and more
    threads than cores slow the model tests down."""
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)
