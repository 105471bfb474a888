"""The CPU numerics the tests and the nbval references run under (riskpred.runtime.numerics)."""
from __future__ import annotations

import os
import subprocess
import sys

import pytest

from riskpred.runtime.numerics import PORTABLE_CPU_NUMERICS, pin_portable_numerics


def test_pinning_sets_what_is_missing_and_keeps_what_the_caller_set():
    environ = {"MKL_CBWR": "COMPATIBLE", "PATH": "/bin"}
    added = pin_portable_numerics(environ)
    assert "MKL_CBWR" not in added and environ["MKL_CBWR"] == "COMPATIBLE"
    assert environ["ATEN_CPU_CAPABILITY"] == "avx2" and environ["ONEDNN_MAX_CPU_ISA"] == "AVX2"
    assert pin_portable_numerics(environ) == {}


@pytest.mark.skipif(not os.path.isfile("/proc/cpuinfo") or " avx2" not in open("/proc/cpuinfo").read(),
                    reason="the cap is AVX2: a CPU without it runs torch's default kernels either way")
def test_the_test_session_and_its_kernels_run_torch_at_avx2():
    """The conftest pinned the session before torch ran; a process it starts
    (a notebook kernel) inherits the variables and takes the AVX2 kernels
    even on an AVX-512 machine."""
    assert all(os.environ.get(name) == value for name, value in PORTABLE_CPU_NUMERICS.items())
    probe = "import torch; print(torch.backends.cpu.get_cpu_capability())"
    shown = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    assert shown.strip() == "AVX2"
