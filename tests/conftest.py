"""Shared fixtures: the repo root, the shared data folder, the sample city."""
from __future__ import annotations

from pathlib import Path

import pytest
import torch

from riskpred import paths


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return paths.REPO_ROOT


@pytest.fixture(scope="session")
def shared_data() -> Path:
    root = paths.shared_data()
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
