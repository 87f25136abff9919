"""Training loop, checkpoints, resume, DDP and augmentation, on a tiny stand-in planner.

The stand-in follows only the protocol (forward(image, speed, command) -> {"waypoints",
"quality_logit"}, batch dicts of tensors), which is all the loop may rely on.
"""
from __future__ import annotations

import os
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from selfd.errors import SelfdError
from selfd.train.augment import AugmentConfig, photometric
from selfd.train.checkpoint import load_checkpoint, save_checkpoint
from selfd.train.ddp import ShardedBatchSampler
from selfd.train.loop import Hook, TrainConfig, train

K = 5
TESTS = Path(__file__).parent


class ToyPlanner(nn.Module):
    """A conv over the image, then an MLP of (image features, speed, command) -> K waypoints + quality."""

    def __init__(self, hidden: int = 16, dropout: float = 0.1, seed: int = 0):
        super().__init__()
        torch.manual_seed(seed)
        self.conv = nn.Conv2d(3, 4, 3, padding=1)
        self.fc1 = nn.Linear(4 + 1 + 3, hidden)
        self.drop = nn.Dropout(dropout)
        self.fc2 = nn.Linear(hidden, K * 2 + 1)

    def forward(self, image, speed, command):
        f = F.relu(self.conv(image.float() / 255.0)).mean((2, 3))
        z = torch.cat([f, speed[:, None] / 10.0, F.one_hot(command, 3).float()], 1)
        o = self.fc2(self.drop(F.relu(self.fc1(z))))
        return {"waypoints": 5.0 * o[:, :-1].reshape(-1, K, 2), "quality_logit": o[:, -1]}


class ToyDataset(torch.utils.data.Dataset):
    """In-memory protocol items; the plan is a function of speed and command (learnable)."""

    def __init__(self, n: int = 40, size: tuple[int, int] = (16, 8), seed: int = 0):
        g = torch.Generator().manual_seed(seed)
        w, h = size
        self.image = torch.randint(0, 256, (n, 3, h, w), generator=g, dtype=torch.uint8)
        self.speed = torch.rand(n, generator=g) * 10.0
        self.command = torch.randint(0, 3, (n,), generator=g)
        t = torch.arange(1, K + 1) * 0.5
        x = self.speed[:, None] * t
        y = (1 - self.command[:, None]).float() * t * 1.5
        self.waypoints = torch.stack([x, y], -1).float()

    def __len__(self):
        return len(self.speed)

    def __getitem__(self, i):
        return {"image": self.image[i], "speed": self.speed[i], "command": self.command[i],
                "waypoints": self.waypoints[i], "labelled": torch.tensor(True), "index": torch.tensor(i)}


def toy_loss(model, out, batch, cfg):
    plan = (out["waypoints"] - batch["waypoints"]).abs().mean()
    bce = F.binary_cross_entropy_with_logits(out["quality_logit"], torch.ones_like(out["quality_logit"]))
    loss = plan + 0.1 * bce
    return loss, {"loss": loss.item(), "plan_l1": plan.item()}


def toy_config(**kw) -> TrainConfig:
    base = TrainConfig(epochs=2, batch_size=8, lr=1e-2, seed=3, device="cpu", checkpoint_every_steps=3,
                       deterministic=True)
    return replace(base, **kw)


def run_toy(out_dir, hooks=(), model=None, **kw):
    """Train a fresh ToyPlanner on a fresh ToyDataset; returns (model, result)."""
    model = ToyPlanner() if model is None else model
    result = train(model, ToyDataset(), toy_config(**kw), out_dir, toy_loss, None, hooks=hooks)
    return model, result


def same_weights(a: nn.Module, b: nn.Module) -> bool:
    return all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values()))


class FailAt(Hook):
    def __init__(self, step: int):
        self.step = step

    def after_step(self, state):
        if state.step == self.step:
            raise RuntimeError(f"stopped at step {state.step}")


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    return run_toy(tmp_path_factory.mktemp("full"))


def test_training_reduces_loss(tmp_path):
    _, res = run_toy(tmp_path, epochs=8, lr=3e-2, augment=AugmentConfig(enabled=False),
                     checkpoint_every_steps=None)
    losses = [h["loss"] for h in res.history]
    assert len(losses) == 8 and res.steps == 8 * 5
    assert losses[-1] < 0.5 * losses[0], losses
    assert res.samples_per_s > 0
    assert set(load_checkpoint(res.checkpoint)) >= {"model", "config", "step"}


def test_resume_after_exception_matches_uninterrupted(tmp_path, uninterrupted):
    full_model, full = uninterrupted
    with pytest.raises(RuntimeError, match="step 7"):
        run_toy(tmp_path, hooks=[FailAt(7)])
    assert load_checkpoint(tmp_path / "last.pt")["step"] == 6  # mid-epoch 2
    model, res = run_toy(tmp_path)
    assert same_weights(model, full_model)
    assert res.history == full.history and res.steps == full.steps == 10


def test_max_steps_then_continue_matches_uninterrupted(tmp_path, uninterrupted):
    _, part = run_toy(tmp_path, max_steps=4)
    assert part.steps == 4 and len(part.history) == 1  # the partial epoch's mean
    model, _ = run_toy(tmp_path)
    assert same_weights(model, uninterrupted[0])


KILL_SCRIPT = """
import os, signal, sys
sys.path.insert(0, {tests!r})
from test_train import Hook, run_toy

class KillAt(Hook):
    def after_step(self, state):
        if state.step == 8:
            os.kill(os.getpid(), signal.SIGKILL)

run_toy(sys.argv[1], hooks=[KillAt()])
"""


def _env(threads: int = 1) -> dict:
    return {**os.environ, "OMP_NUM_THREADS": str(threads),
            "PYTHONPATH": os.pathsep.join([str(TESTS.parent), os.environ.get("PYTHONPATH", "")])}


def test_resume_after_sigkill_matches_uninterrupted(tmp_path, uninterrupted):
    script = tmp_path / "kill.py"
    script.write_text(KILL_SCRIPT.format(tests=str(TESTS)))
    out = tmp_path / "run"
    env = _env(torch.get_num_threads())  # another thread count would round differently
    proc = subprocess.run([sys.executable, str(script), str(out)], env=env, capture_output=True, timeout=120)
    assert proc.returncode == -9, proc.stderr.decode()[-2000:]
    assert load_checkpoint(out / "last.pt")["step"] == 6 and not (out / "model.pt").exists()
    assert [p.name for p in out.iterdir()] == ["last.pt"]  # no temp file left behind
    model, _ = run_toy(out)
    assert same_weights(model, uninterrupted[0])


DDP_SCRIPT = """
import sys
sys.path.insert(0, {tests!r})
from test_train import AugmentConfig, ToyPlanner, run_toy

max_steps = int(sys.argv[2]) if len(sys.argv) > 2 else None
run_toy(sys.argv[1], model=ToyPlanner(dropout=0.0), augment=AugmentConfig(enabled=False), batch_size=8,
        max_steps=max_steps)
"""


def test_ddp_two_processes_resumed_match_one(tmp_path):
    """Two ranks stopped mid-epoch 2 (max_steps 7 of 10) and resumed from last.pt end where one
    uninterrupted process does: weights and every epoch's mean loss (over steps and ranks)."""
    # No dropout or augmentation: their draws are seeded per rank, so they differ from one process's
    # (the toy has no BatchNorm either; BN statistics are per rank under DDP).
    script = tmp_path / "ddp.py"
    script.write_text(DDP_SCRIPT.format(tests=str(TESTS)))
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           str(script), str(tmp_path / "ddp")]
    for extra in (["7"], []):
        proc = subprocess.run(cmd + extra, env=_env(), capture_output=True, timeout=180)
        assert proc.returncode == 0, proc.stderr.decode()[-3000:]
    single, res = run_toy(tmp_path / "one", model=ToyPlanner(dropout=0.0),
                          augment=AugmentConfig(enabled=False))
    ddp = load_checkpoint(tmp_path / "ddp" / "model.pt")
    for k, v in single.state_dict().items():
        torch.testing.assert_close(ddp["model"][k], v, atol=1e-5, rtol=1e-4)
    assert ddp["step"] == res.steps
    for a, b in zip(ddp["history"], res.history):
        assert a["loss"] == pytest.approx(b["loss"], rel=1e-4)


def test_augment_keeps_dtype_shape_and_is_seeded():
    g = torch.Generator().manual_seed(0)
    img = torch.randint(30, 220, (1, 3, 16, 24), generator=g, dtype=torch.uint8).repeat(4, 1, 1, 1)
    cfg = AugmentConfig(blur_prob=0.5)
    a, b, c = photometric(img, cfg, 11), photometric(img, cfg, 11), photometric(img, cfg, 12)
    assert a.dtype == torch.uint8 and a.shape == img.shape
    assert torch.equal(a, b) and not torch.equal(a, c)
    assert not torch.equal(a[0], a[1])  # each sample draws its own jitter
    assert (a.float() - img.float()).abs().mean() > 1.0
    assert torch.equal(photometric(img, AugmentConfig(enabled=False), 11), img)


def test_augment_zero_magnitudes_are_identity_and_blur_smooths():
    off = AugmentConfig(brightness=0, contrast=0, saturation=0, gamma=0, noise_std=0)
    img = torch.randint(0, 256, (3, 3, 8, 8), generator=torch.Generator().manual_seed(1), dtype=torch.uint8)
    assert torch.equal(photometric(img, off, 5), img)
    checker = ((torch.arange(8)[:, None] + torch.arange(8)) % 2 * 200).to(torch.uint8).expand(2, 3, 8, 8)
    blurred = photometric(checker, replace(off, blur_prob=1.0), 5)
    assert blurred.float().std() < 0.5 * checker.float().std()
    assert blurred.float().mean() == pytest.approx(checker.float().mean(), abs=2)


def test_rig_jitter_zooms_about_the_centre_and_shifts_vertically():
    off = AugmentConfig(brightness=0, contrast=0, saturation=0, gamma=0, noise_std=0)
    rows = (torch.arange(32)[:, None] * 8).to(torch.uint8).expand(32, 48)  # brightness = row index
    img = rows.expand(4, 3, 32, 48).contiguous()
    shifted = photometric(img, replace(off, shift=0.25), 3)
    moved = shifted[:, 0, 16, 24].float() - img[:, 0, 16, 24].float()   # rows move by up to 4 (of 16)
    assert moved.abs().max() > 8 and moved.abs().max() <= 4 * 8 + 1 and torch.equal(shifted[..., 0], shifted[..., -1])
    zoomed = photometric(img, replace(off, zoom=0.3), 3)
    assert (zoomed[:, 0, 16].float() - img[:, 0, 16].float()).abs().max() <= 8   # the centre stays
    assert not torch.equal(zoomed, img) and torch.equal(zoomed, photometric(img, replace(off, zoom=0.3), 3))
    flat = torch.full((2, 3, 8, 8), 77, dtype=torch.uint8)                # edges replicated: nothing to see
    assert torch.equal(photometric(flat, replace(off, zoom=0.3, shift=0.2), 4), flat)


def test_rig_jitter_is_the_profiles_and_enters_a_train_key_only_when_set():
    from test_sweep import SMOKE

    from selfd.sweep.cells import expand
    def train(table="pseudo_labeling", *extra):
        return expand([f"+table={table}", *SMOKE, "rows=[bev_planner]", *extra])[0].plan.nodes["train"]
    jitter, off = train(), train("pseudo_labeling", "profile.rig_jitter.zoom=0", "profile.rig_jitter.shift=0")
    assert "zoom" not in off.config["train"]["augment"] and off.ref != jitter.ref
    assert jitter.config["train"]["augment"] | {} == off.config["train"]["augment"] | {"zoom": 0.34, "shift": 0.1}
    # a known camera (CIL's projection, the closed loop's projected labels) never gets it
    cil = train("pseudo_labeling", "model=cil").config["train"]["augment"]
    closed_loop = train("closed_loop").config["train"]["augment"]
    assert not {"zoom", "shift"} & (cil.keys() | closed_loop.keys())


def test_init_weights_loads_the_weights_only(tmp_path, uninterrupted):
    _, full = uninterrupted
    model = ToyPlanner(seed=99)
    train(model, ToyDataset(), toy_config(lr=0.0, epochs=1), tmp_path, toy_loss, init_weights=full.checkpoint)
    assert same_weights(model, uninterrupted[0])  # lr 0: still exactly the loaded weights


def _one_line_error(excinfo, path) -> str:
    msg = str(excinfo.value)
    assert "\n" not in msg and str(path) in msg, msg
    return msg


def test_checkpoint_of_another_model_shape(tmp_path, uninterrupted):
    _, full = uninterrupted
    with pytest.raises(SelfdError) as e:
        train(ToyPlanner(hidden=32), ToyDataset(), toy_config(), tmp_path / "ft", toy_loss,
              init_weights=full.checkpoint)
    assert "shape" in _one_line_error(e, full.checkpoint)
    out = tmp_path / "resume"
    out.mkdir()
    (out / "last.pt").write_bytes(Path(full.checkpoint).read_bytes())
    with pytest.raises(SelfdError) as e:
        run_toy(out, model=ToyPlanner(hidden=32))
    _one_line_error(e, out / "last.pt")
    with pytest.raises(SelfdError, match="not a resumable") as e:  # model.pt fits, but holds no optimiser
        run_toy(out)
    _one_line_error(e, out / "last.pt")


def test_truncated_checkpoint_and_other_run(tmp_path, uninterrupted):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(Path(uninterrupted[1].checkpoint).read_bytes()[:300])
    with pytest.raises(SelfdError) as e:
        train(ToyPlanner(), ToyDataset(), toy_config(), tmp_path / "x", toy_loss, init_weights=bad)
    _one_line_error(e, bad)
    run_toy(tmp_path / "r", max_steps=2)
    with pytest.raises(SelfdError, match="another run") as e:
        run_toy(tmp_path / "r", batch_size=4)
    _one_line_error(e, tmp_path / "r" / "last.pt")


def test_interrupted_save_keeps_previous_checkpoint(tmp_path, monkeypatch):
    path = tmp_path / "last.pt"
    save_checkpoint({"step": 1}, path)

    def dying_save(obj, f):
        f.write(b"half a checkpoint")
        raise KeyboardInterrupt

    monkeypatch.setattr(torch, "save", dying_save)
    with pytest.raises(KeyboardInterrupt):
        save_checkpoint({"step": 2}, path)
    monkeypatch.undo()
    assert load_checkpoint(path) == {"step": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["last.pt"]


def test_batch_order_is_seeded_and_shards_add_up():
    one = ShardedBatchSampler(20, 8, seed=4)
    two = [ShardedBatchSampler(20, 8, seed=4, rank=r, world_size=2) for r in range(2)]
    for s in (one, *two):
        s.set_epoch(1)
    full = list(one)
    assert len(full) == 2 and all(len(b) == 8 for b in full)  # the short last batch is dropped
    assert [a + b for a, b in zip(*two)] == full
    one.set_epoch(1, start=1)
    assert list(one) == full[1:]
    one.set_epoch(2)
    assert list(one) != full
    with pytest.raises(SelfdError):
        ShardedBatchSampler(20, 7, seed=0, world_size=2)


def test_non_finite_loss_stops_with_one_line(tmp_path):
    def nan_loss(model, out, batch, cfg):
        loss = out["waypoints"].sum() * float("nan")
        return loss, {"loss": float("nan")}

    with pytest.raises(SelfdError, match="step 1") as e:
        train(ToyPlanner(), ToyDataset(), toy_config(), tmp_path, nan_loss)
    _one_line_error(e, tmp_path)


def test_empty_dataset(tmp_path):
    with pytest.raises(SelfdError) as e:
        train(ToyPlanner(), ToyDataset(n=0), toy_config(), tmp_path, toy_loss)
    assert "empty" in _one_line_error(e, tmp_path)
    assert not any(tmp_path.iterdir())


# ---- trainer overhead (for benchmarks/; run with -m slow -s) ----

class SmallConv(nn.Module):
    """A small conv planner for 128x64 inputs: 4 stride-2 convs, pooled, then the plan head."""

    def __init__(self):
        super().__init__()
        chans = [3, 16, 32, 64, 64]
        self.convs = nn.Sequential(*[m for a, b in zip(chans, chans[1:])
                                     for m in (nn.Conv2d(a, b, 3, 2, 1), nn.ReLU())])
        self.head = nn.Linear(64 + 1 + 3, K * 2 + 1)

    def forward(self, image, speed, command):
        f = self.convs(image.float() / 255.0).mean((2, 3))
        o = self.head(torch.cat([f, speed[:, None], F.one_hot(command, 3).float()], 1))
        return {"waypoints": o[:, :-1].reshape(-1, K, 2), "quality_logit": o[:, -1]}


def _raw_loop(model, batches) -> float:
    """samples/s of forward/backward/Adam over batches already on the device."""
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    t0 = time.perf_counter()
    for b in batches:
        loss, _ = toy_loss(model, model(b["image"], b["speed"], b["command"]), b, None)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    if batches[0]["image"].is_cuda:
        torch.cuda.synchronize()
    return sum(len(b["image"]) for b in batches) / (time.perf_counter() - t0)


def trainer_overhead(tmp_dir, n: int = 640, batch_size: int = 32, device: str = "cpu", augment: bool = False,
                     repeats: int = 3) -> tuple[float, float]:
    """Best-of-`repeats` samples/s of train() and of a bare loop on the same in-memory data (128x64)."""
    data = ToyDataset(n=n, size=(128, 64))
    dev = torch.device("cuda" if device != "cpu" and torch.cuda.is_available() else "cpu")
    cols = {"image": data.image, "speed": data.speed, "command": data.command, "waypoints": data.waypoints}
    batches = [{k: v[i:i + batch_size].to(dev) for k, v in cols.items()} for i in range(0, n, batch_size)]
    cfg = TrainConfig(epochs=1, batch_size=batch_size, device=device, augment=AugmentConfig(enabled=augment))
    _raw_loop(SmallConv().to(dev), batches)  # warm-up
    ours, raw = [], []
    for _ in range(repeats):
        res = train(SmallConv(), data, cfg, Path(tmp_dir) / f"run{time.time_ns()}", toy_loss)
        ours.append(res.samples_per_s)
        raw.append(_raw_loop(SmallConv().to(dev), batches))
    return max(ours), max(raw)


@pytest.mark.slow
def test_trainer_overhead(tmp_path):
    for augment in (False, True):
        ours, raw = trainer_overhead(tmp_path, augment=augment)
        print(f"\naugment={augment}: train() {ours:.0f} samples/s, raw loop {raw:.0f} samples/s, "
              f"overhead {100 * (raw / ours - 1):.1f}%")
        assert ours > 0.5 * raw
