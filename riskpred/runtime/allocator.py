"""Large CPU tensors on transparent huge pages (THP), asked of torch's allocator.

The sampled evaluation makes fresh tensors of 50-300 MB at every decoding step
(2000 samples of a 256-agent batch). glibc gives each allocation over 32 MB its
own mapping and unmaps it on free, so each step faults all of them in again,
4 KiB at a time: the sampled evaluation of univ (24,334 agents) spends more
system time than user time that way, with about 1.45e9 minor page faults. With ``THP_MEM_ALLOC_ENABLE=1``
(read by torch from release 2.2, pull request 115990) torch aligns allocations of 2 MB and more to 2 MB and
advises the kernel to back them with huge pages, so they fault 2 MiB at a time. Only addresses change, not
what is computed (``tests/test_allocator.py`` requires bit-identical results;
``bench/bench_huge_pages.py`` times both).

torch reads the variable once, at its first allocation, so it must be set
before any tensor exists: the ``riskpred`` command does so on import, and the
notebook kernels of ``riskpred book`` and other processes it starts inherit it.
"""
from __future__ import annotations

import os
from typing import MutableMapping

HUGE_PAGES_VARIABLE = "THP_MEM_ALLOC_ENABLE"


def request_huge_pages(environ: MutableMapping[str, str] = os.environ) -> str:
    """Set ``THP_MEM_ALLOC_ENABLE=1`` unless the user chose a value (``0``
    keeps torch's default allocation); returns the value in force."""
    return environ.setdefault(HUGE_PAGES_VARIABLE, "1")
