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


def pytest_collection_modifyitems(config, items):
    """Under pytest-xdist (``make test`` runs ``-n 2 --dist loadgroup``) every
    notebook cell goes to one worker, in collection order: a notebook's cells
    share a kernel, and 04/05 read the runs that the 03 notebooks before them
    rewrite. The unit tests spread over the other workers meanwhile."""
    for item in items:
        if item.nodeid.split("::", 1)[0].endswith(".ipynb"):
            item.add_marker(pytest.mark.xdist_group("notebooks"))
