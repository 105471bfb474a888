"""A roofline line for a timed piece of work: the matrix-product FLOPs it
does (counted by ``torch.utils.flop_counter.FlopCounterMode``, which counts
mm / addmm / bmm / convolutions, not elementwise work), the GFLOP/s it
achieves, and the time it would take at the machine's measured matmul rate
(same thread count, measured in the same run) -- the floor no reordering of
the same products can go below."""
from __future__ import annotations

import time

import torch
from torch.utils.flop_counter import FlopCounterMode

# (rows, inner, columns): the sampled decoder's gate product and a large square one
PEAK_SHAPES = ((131072, 128, 128), (2048, 2048, 2048))


def matmul_gflops(repeats: int = 5) -> float:
    """The best GFLOP/s of float32 matrix products at torch's current thread count."""
    best = 0.0
    for rows, inner, cols in PEAK_SHAPES:
        a, b = torch.randn(rows, inner), torch.randn(inner, cols)
        a @ b  # warm-up
        for _ in range(repeats):
            t0 = time.perf_counter()
            a @ b
            best = max(best, 2.0 * rows * inner * cols / (time.perf_counter() - t0) / 1e9)
    return best


def counted_flops(work) -> int:
    """FLOPs of the matrix products ``work()`` runs (one extra, untimed call)."""
    with FlopCounterMode(display=False) as counter:
        work()
    return int(counter.get_total_flops())


def roofline_line(label: str, flops: int, median_s: float, peak_gflops: float) -> str:
    floor_s = flops / (peak_gflops * 1e9)
    return (f"roofline, {label}: {flops / 1e9:.1f} GFLOP of matrix products, {flops / 1e9 / median_s:.1f} GFLOP/s "
            f"achieved (median {median_s:.2f} s); measured matmul peak {peak_gflops:.1f} GFLOP/s -> floor "
            f"{floor_s:.2f} s; median / floor = {median_s / floor_s:.2f}x")



def speedup_cap_line(label: str, flops: int, peer_s: float, peak_gflops: float) -> str:
    """The largest speed-up over a peer taking ``peer_s`` seconds for a unit of
    work that a code doing ``flops`` of matrix products can reach on this
    machine: the peer's time over the floor of those products."""
    floor_s = flops / (peak_gflops * 1e9)
    return (f"speed-up cap, {label}: {flops / 1e9:.1f} GFLOP of matrix products take at least {floor_s:.3f} s at the "
            f"measured matmul peak {peak_gflops:.1f} GFLOP/s; the peer's median {peer_s:.3f} s / {floor_s:.3f} s = "
            f"{peer_s / floor_s:.2f}x at most")
