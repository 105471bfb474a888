"""Repository-wide pytest hooks: the notebook checks of ``tests/nbval_reference`` need
these whether or not the unit tests are collected too (``pytest --nbval tests/nbval_reference``)."""
from __future__ import annotations

import pytest

from riskpred.runtime.numerics import pin_portable_numerics

# before any test computes with torch, and inherited by every notebook kernel nbval
# starts: the committed references hold on every AVX2 or AVX-512 CPU (riskpred.runtime.numerics)
pin_portable_numerics()

# Notebooks that read what an earlier one writes: the experiment runs (03) and the
# chapters that read them (05 reads the first baseline, 07 every run), in this order.
EXPERIMENT_CHAIN = ("03_", "05_", "07_")


def pytest_collection_modifyitems(config, items):
    """Under pytest-xdist (``make test`` runs ``-n 2 --dist loadgroup``) a
    notebook's cells go to one worker, in order, since they share a kernel; the
    03-05-07 chain goes to one worker as a whole, in collection order, since 05
    and 07 read the runs that the 03 notebooks rewrite (``book_plan``'s ``after``).
    The other notebooks (which read only the scene cache and committed files)
    and the unit tests spread over the workers.

    nbval leaves PNG images out of its comparison; the book's figures are drawn
    from seeded data by one matplotlib build, so here they are compared byte for
    byte like every other output."""
    for item in items:
        path = item.nodeid.split("::", 1)[0]
        if path.endswith(".ipynb"):
            notebook = item.parent
            notebook.skip_compare = tuple(key for key in notebook.skip_compare if key != "image/png")
            stem = path.rsplit("/", 1)[-1][: -len(".ipynb")]
            group = "notebooks_experiments" if stem.startswith(EXPERIMENT_CHAIN) else f"notebook_{stem}"
            item.add_marker(pytest.mark.xdist_group(group))
