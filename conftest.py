"""Repository-wide pytest hooks: the notebook checks of ``build/nbval`` need
these whether or not ``tests/`` is collected too (``pytest --nbval build/nbval``)."""
from __future__ import annotations

import pytest

# Notebooks that read what an earlier one writes: the experiment runs (03) and the
# chapters that read them (04 reads every run, 05 the first baseline), in this order.
EXPERIMENT_CHAIN = ("03_", "04_", "05_")


def pytest_collection_modifyitems(config, items):
    """Under pytest-xdist (``make test`` runs ``-n 2 --dist loadgroup``) a
    notebook's cells go to one worker, in order, since they share a kernel; the
    03-05 chain goes to one worker as a whole, in collection order, since 04 and
    05 read the runs that the 03 notebooks rewrite (``book_plan``'s ``after``).
    The other notebooks (which read only the scene cache that ``riskpred book``
    filled, and committed files) and the unit tests spread over the workers."""
    for item in items:
        path = item.nodeid.split("::", 1)[0]
        if path.endswith(".ipynb"):
            stem = path.rsplit("/", 1)[-1][: -len(".ipynb")]
            group = "notebooks_experiments" if stem.startswith(EXPERIMENT_CHAIN) else f"notebook_{stem}"
            item.add_marker(pytest.mark.xdist_group(group))
