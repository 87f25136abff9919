"""The peak kernels' FLOP formulas (benchmarks/limits.py) agree with torch's flop counter, so a
share of peak is FLOPs done over FLOPs the kernel did, not over a miscounted rate."""
from torch.utils.flop_counter import FlopCounterMode

from benchmarks.limits import conv_gflops, conv_seconds, gemm_gflops, gemm_seconds


def _counted(call) -> int:
    with FlopCounterMode(display=False) as counter:
        call()
    return counter.get_total_flops()


def test_conv_peak_flops():
    args = dict(batch=2, channels=8, side=5)
    assert conv_gflops(1.0, **args) * 1e9 == _counted(conv_seconds(**args))


def test_gemm_peak_flops():
    assert gemm_gflops(1.0, n=16) * 1e9 == _counted(gemm_seconds(n=16))
