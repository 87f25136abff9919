"""Training: the step against the machine's limit, step variants side by side, trainer vs raw step.

The limit is this machine's fp32 peak (the higher of a 2048^2 torch.mm and a large oneDNN 3x3
convolution, all cores: benchmarks/limits.py) and the model's training FLOPs per sample (torch's
flop counter, forward + backward). Step variants (today's eager step, fused Adam, channels_last)
and the two peak kernels run interleaved, A B C A B C ..., and each is the median
of its rounds, so contention from other work on the cores hits them alike. The trainer (train():
loader, augmentation, logging) runs with the fastest variant's settings, interleaved with that
variant's raw step; its epoch end (sums, last.pt) is timed apart, as a share of a laptop epoch.
torch.compile (inductor) of the fastest variant's model runs beside them, its first step (the
compile) timed apart; it is not a training option: on this CPU the compile takes about a minute
and the compiled step was no faster than eager (2026-12-17).
Where the rest of the peak goes: the step's convolutions alone (benchmarks/limits.py), interleaved
with the fastest step, give their share of its time, the time of their backward over their forward
(the backward does twice the forward's FLOPs, so 2 is the GEMM-bound ideal) and the model's ceiling:
the share of peak the step would reach if everything but its convolutions took no time.
"""
from __future__ import annotations

import contextlib
import os
import shutil
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import torch
import yaml

from benchmarks.harness import Result
from benchmarks.limits import (conv_gflops, conv_seconds, convolutions_alone, gemm_gflops, gemm_seconds, interleaved,
                               training_flops)
from selfd.data.dataset import SampleDataset
from selfd.data.prepare import PrepareArgs, prepare, world_spec
from selfd.data.store import Store
from selfd.models import PlannerConfig, build_planner
from selfd.train.augment import AugmentConfig
from selfd.train.loop import Hook, TrainConfig, train
from selfd.train.losses import LossConfig, planner_loss

# issue 12's reference model: resnet18 at 128x72 (the laptop profile's before it moved to resnet18_w16)
SIZE, BATCH, STEPS, ROUNDS = (128, 72), 32, 3, 5  # 5 rounds: with 3, the host's drift read trainer/raw 1.085
_PROFILE = yaml.safe_load((Path(__file__).parents[1] / "conf" / "profile" / "laptop.yaml").read_text())
# steps per epoch of the laptop profile: the nS-Boston training frames prepare renders at its scale
LAPTOP_STEPS = world_spec(PrepareArgs(source="nuscenes_boston", out="", scale=_PROFILE["scale"])).samples // BATCH
LAPTOP = dict(backbone=_PROFILE["backbone"], image_size=tuple(_PROFILE["image_size"]))  # its planner
RIG_JITTER = dict(_PROFILE["rig_jitter"])  # its rig jitter: the trainer's augmentation pays it
VARIANTS = {"eager (today)": dict(fused=False, channels_last=False),
            "fused Adam": dict(fused=True, channels_last=False),
            "fused Adam + channels_last": dict(fused=True, channels_last=True)}


def model(channels_last: bool = False, backbone: str = "resnet18", image_size=SIZE) -> torch.nn.Module:
    torch.manual_seed(0)
    net = build_planner(PlannerConfig(kind="bev_multi", backbone=backbone, image_size=image_size))
    return net.to(memory_format=torch.channels_last) if channels_last else net


def _image(batch: dict, channels_last: bool) -> torch.Tensor:
    return batch["image"].contiguous(memory_format=torch.channels_last) if channels_last else batch["image"]


@contextlib.contextmanager
def conv_precision(precision: str | None):
    """oneDNN's internal precision for fp32 convolutions ("bf16": fp32 tensors, bf16 arithmetic,
    as TF32 on a GPU); None leaves it as it is."""
    conv = torch.backends.mkldnn.conv
    old = conv.fp32_precision
    conv.fp32_precision = precision or old
    try:
        yield
    finally:
        conv.fp32_precision = old


def raw_steps(batch: dict, fused: bool, channels_last: bool, compile: bool = False, bf16: bool = False,
              conv_bf16: bool = False, **planner):
    """A call of STEPS forward + loss + backward + Adam steps on one batch already in memory
    (through torch.compile where `compile`, under bf16 autocast where `bf16`, fp32 convolutions
    computed in bf16 where `conv_bf16`); made with one warm-up call."""
    net = model(channels_last, **planner)
    opt = torch.optim.Adam(net.parameters(), 1e-3, fused=fused)
    image = _image(batch, channels_last)
    forward = torch.compile(net) if compile else net

    def run() -> None:
        with conv_precision("bf16" if conv_bf16 else None):
            for _ in range(STEPS):
                with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                    out = forward(image, batch["speed"], batch["command"])
                    loss, _ = planner_loss(net, out, batch, LossConfig())
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
    run()  # warm-up: allocator, Adam state (and the compile)
    return run


def compiled_steps(batch: dict, variant: dict, tmp: str) -> tuple:
    """(raw steps of `variant` through torch.compile, the first call's seconds), or (None, why).
    Inductor compiles into an empty cache under `tmp`: the first call is a cold compile."""
    old = os.environ.get("TORCHINDUCTOR_CACHE_DIR")
    os.environ["TORCHINDUCTOR_CACHE_DIR"] = os.path.join(tmp, "inductor")
    start = time.perf_counter()
    try:
        return raw_steps(batch, **variant, compile=True), time.perf_counter() - start
    except Exception as e:  # no C++ compiler, an unsupported op: the row says so
        return None, f"torch.compile failed: {type(e).__name__}: {str(e).splitlines()[0][:80]}"
    finally:
        if old is None:
            del os.environ["TORCHINDUCTOR_CACHE_DIR"]
        else:
            os.environ["TORCHINDUCTOR_CACHE_DIR"] = old


class _EpochClock(Hook):
    """Seconds of an epoch's steps after its first, and of the epoch's end (sums, last.pt)."""

    def after_step(self, state) -> None:
        if state.epoch_step == 1:
            self.start = time.perf_counter()
        self.last = time.perf_counter()

    def after_epoch(self, state) -> None:
        self.steps, self.end = self.last - self.start, time.perf_counter() - self.last


def trainer_steps(dataset, out_dir: str, channels_last: bool, ends: list[float]):
    """A call of train() for one epoch of STEPS steps; returns the seconds of its last STEPS - 1
    steps (loader, augmentation, logging), per STEPS steps as the raw call, and appends the epoch
    end's seconds to `ends` (model building and model.pt happen once per training, left out)."""
    # num_workers=0 as in conf (runtime.num_workers): on 2 cores, loader processes would compete
    # with torch's threads, and a memmap store serves ~40K samples/s from the main process
    cfg = TrainConfig(epochs=1, batch_size=BATCH, num_workers=0, seed=0, device="cpu", channels_last=channels_last,
                      augment=AugmentConfig(**RIG_JITTER))
    calls = iter(range(10 ** 6))

    def run() -> float:
        clock = _EpochClock()
        train(model(), dataset, cfg, f"{out_dir}/run{next(calls)}", hooks=[clock])
        ends.append(clock.end)
        return clock.steps * STEPS / (STEPS - 1)
    run()  # warm-up: page cache, threads
    return run


def _dataset(tmp: str, size=SIZE) -> SampleDataset:
    out = f"{tmp}/store{size[0]}"
    prepare(PrepareArgs(source="nuscenes_boston", out=out, samples=BATCH * STEPS, size=size))
    return SampleDataset(Store(out))


def _batch(dataset: SampleDataset) -> dict:
    return {k: torch.stack([dataset[i][k] for i in range(BATCH)]) for k in dataset[0]}


def run() -> list[Result]:
    torch.set_num_threads(os.cpu_count() or 1)  # an earlier benchmark in this process may have lowered it
    tmp = tempfile.mkdtemp()
    try:
        dataset = _dataset(tmp)
        batch, small = _batch(dataset), _batch(_dataset(tmp, LAPTOP["image_size"]))
        backbone, heads = training_flops(model(), batch)
        laptop_flops = sum(training_flops(model(**LAPTOP), small))
        fns = {name: raw_steps(batch, **v) for name, v in VARIANTS.items()}
        fns["laptop"] = raw_steps(small, fused=True, channels_last=False, **LAPTOP)
        fns["laptop cl"] = raw_steps(small, fused=True, channels_last=True, **LAPTOP)
        fns["gemm"], fns["conv peak"] = gemm_seconds(), conv_seconds()
        fastest = "fused Adam + channels_last"  # the compile's base: the trainer's default (runtime.channels_last)
        fns["compiled"], compile_first = compiled_steps(batch, VARIANTS[fastest], tmp)
        if fns["compiled"] is None:
            del fns["compiled"]
        step = interleaved(fns, ROUNDS)
        peaks = {"mm": gemm_gflops(step.pop("gemm")), "conv": conv_gflops(step.pop("conv peak"))}
        peak = max(peaks.values())
        laptop = [STEPS * BATCH / step.pop(k) for k in ("laptop", "laptop cl")]
        compiled = (step.pop("compiled", None), compile_first, fastest)
        best = min(step, key=step.get)
        ends: list[float] = []
        conv_forward, convs, conv_flops = _convolutions(batch, VARIANTS[best]["channels_last"])
        fns = {"raw": raw_steps(batch, **VARIANTS[best]),
               "trainer": trainer_steps(dataset, tmp, VARIANTS[best]["channels_last"], ends),
               "convs": convs, "conv forward": conv_forward}
        pair = interleaved(fns, ROUNDS)
        pair["epoch end"] = statistics.median(ends)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return (_peak_results(peaks) + _results(step, best, pair, peak, backbone, heads)
            + _compile_results(step, compiled) + _laptop_result(laptop, laptop_flops, peak)
            + _conv_results(pair, conv_flops, backbone + heads, peak, best))


def _compile_results(step: dict, compiled: tuple) -> list[Result]:
    seconds, first, base = compiled
    note = f"{base} + torch.compile (inductor); resnet18 bev_multi {SIZE[0]}x{SIZE[1]}, batch {BATCH}"
    if seconds is None:
        return [Result("torch.compile step / its eager variant", float("nan"), "x", note=first)]
    return [Result("torch.compile step / its eager variant", step[base] / seconds, "x", note=note),
            Result("torch.compile first call (cold compile + 3 steps)", first, "s", note=note)]


def _laptop_result(rates: list[float], flops: float, peak: float) -> list[Result]:
    """The planner the science trains: narrow convolutions and the heads' transposed ones are
    far from GEMM-bound, which is what a laptop table's training time is made of; channels_last
    (runtime.channels_last, on by default) is measured beside it."""
    note = (f"{flops / 1e9:.3f} GFLOP/sample; bev_multi {LAPTOP['backbone']} {LAPTOP['image_size'][0]}x"
            f"{LAPTOP['image_size'][1]}, batch {BATCH}, {torch.get_num_threads()} threads")
    rows = [Result(f"laptop-profile planner, fused Adam{cl}: share of fp32 peak", 100 * r * flops / 1e9 / peak, "%",
                   "", f"{r:.1f} samples/s = {r * flops / 1e9:.1f} GFLOP/s, {note}")
            for cl, r in zip(("", " + channels_last"), rates)]
    return rows + [Result("laptop-profile planner, channels_last / not", rates[1] / rates[0], "x", "", note)]


def _convolutions(batch: dict, channels_last: bool):
    """The convolutions of STEPS steps alone: (forward call, forward + backward call, its FLOPs a sample)."""
    net = model(channels_last)
    image = _image(batch, channels_last)
    forward, both, flops = convolutions_alone(net, image, batch["speed"], batch["command"])

    def repeat(call):
        return lambda: [call() for _ in range(STEPS)]
    return repeat(forward), repeat(both), flops / BATCH


def _conv_results(pair: dict, conv_flops: float, flops: float, peak: float, best: str) -> list[Result]:
    """The convolutions' share of the step, their backward / forward, and the ceiling: the step's
    FLOPs over its convolutions' time alone (they do all but a sliver of its FLOPs, shown here)."""
    note = f"{best}, its convolutions replayed alone (shapes and layouts of its forward), interleaved with it"
    backward = pair["convs"] - pair["conv forward"]
    ceiling = 100 * STEPS * BATCH * flops / pair["convs"] / 1e9 / peak
    return [Result("convolutions' share of the step", 100 * pair["convs"] / pair["raw"], "%", note=note),
            Result("convolution backward / forward time", backward / pair["conv forward"], "x",
                   note=f"2 = GEMM-bound (twice the FLOPs); {note}"),
            Result("ceiling: the step with all but its convolutions free, share of fp32 peak", ceiling, "%", note=(
                f"the most any change outside the convolutions can reach; they do {100 * conv_flops / flops:.1f} % "
                f"of its FLOPs; {note}"))]


def _peak_results(peaks: dict) -> list[Result]:
    """Both peak kernels and the limit, their higher: a share of MKL's sgemm alone can exceed 100 %
    where oneDNN's kernels run faster (an AMD CPU with AVX-512)."""
    note = f"{torch.get_num_threads()} threads"
    return [Result("fp32 GEMM (2048^2 torch.mm, MKL)", peaks["mm"], "GFLOP/s", note=note),
            Result("fp32 convolution (3x3, 512 channels, 16x16, batch 32, oneDNN)", peaks["conv"], "GFLOP/s",
                   note=note),
            Result("fp32 peak: the higher", max(peaks.values()), "GFLOP/s", note="the limit each share below is of")]


def _results(step, best, pair, peak, backbone, heads) -> list[Result]:
    flops = backbone + heads
    rate = {name: STEPS * BATCH / s for name, s in step.items()}
    note = f"resnet18 bev_multi {SIZE[0]}x{SIZE[1]}, batch {BATCH}, {torch.get_num_threads()} threads"
    rows = [Result("training FLOPs per sample, backbone", backbone / 1e9, "GFLOP", note="forward + backward"),
            Result("training FLOPs per sample, heads", heads / 1e9, "GFLOP", note="forward + backward")]
    for name, r in rate.items():
        share = 100 * r * flops / 1e9 / peak
        rows.append(Result(f"raw step, {name}: share of fp32 peak", share, "%", ">= 75" if name == best else "",
                           f"{r:.1f} samples/s = {r * flops / 1e9:.1f} GFLOP/s; {note}"))
    rows.append(Result(f"fastest step ({best}) / eager", rate[best] / rate["eager (today)"], "x", "", note))
    rows.append(Result("trainer / raw step", pair["raw"] / pair["trainer"], "ratio", ">= 0.95",
                       f"{best}, train() incl. loader, augmentation with rig jitter, logging (epoch end apart); {note}: "
                       f"{STEPS * BATCH / pair['trainer']:.1f} vs {STEPS * BATCH / pair['raw']:.1f} samples/s"))
    laptop_epoch = LAPTOP_STEPS * pair["raw"] / STEPS
    rows.append(Result("epoch end (sums, last.pt) / a laptop epoch", 100 * pair["epoch end"] / laptop_epoch, "%",
                       "<= 5", f"{pair['epoch end']:.2f} s vs {LAPTOP_STEPS} raw steps"))
    return rows
