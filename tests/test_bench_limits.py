"""The peak kernels' FLOP formulas (benchmarks/limits.py) agree with torch's flop counter, so a
share of peak is FLOPs done over FLOPs the kernel did, not over a miscounted rate."""
import torch
from torch.utils.flop_counter import FlopCounterMode

from benchmarks.limits import conv_gflops, conv_seconds, convolutions_alone, gemm_gflops, gemm_seconds


def _counted(call) -> int:
    with FlopCounterMode(display=False) as counter:
        call()
    return counter.get_total_flops()


def test_conv_peak_flops():
    args = dict(batch=2, channels=8, side=5)
    assert conv_gflops(1.0, **args) * 1e9 == _counted(conv_seconds(**args))


def test_gemm_peak_flops():
    assert gemm_gflops(1.0, n=16) * 1e9 == _counted(gemm_seconds(n=16))


def _net() -> torch.nn.Module:
    torch.manual_seed(0)
    return torch.nn.Sequential(torch.nn.Conv2d(3, 8, 3, padding=1), torch.nn.BatchNorm2d(8), torch.nn.ReLU(),
                               torch.nn.ConvTranspose2d(8, 4, 2, stride=2))


def test_convolutions_alone_do_the_steps_convolution_flops():
    """The replay counts what a step's forward + backward counts (batch norm and ReLU are not FLOPs to
    torch's counter), with the first convolution's input gradient skipped in both."""
    net, x = _net(), torch.randn(2, 3, 6, 6).contiguous(memory_format=torch.channels_last)
    step = _counted(lambda: net(x).sum().backward())
    _, both, flops = convolutions_alone(net, x)
    assert flops == step
    assert _counted(both) == step


def test_convolutions_alone_write_weight_gradients_afresh():
    net = _net()
    _, both, _ = convolutions_alone(net, torch.randn(2, 3, 6, 6))
    both()
    once = [p.grad.clone() for p in net.parameters() if p.grad is not None]
    both()
    again = [p.grad for p in net.parameters() if p.grad is not None]
    assert len(once) == 4 and all(torch.equal(a, b) for a, b in zip(once, again))
