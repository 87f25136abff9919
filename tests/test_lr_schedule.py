"""train.lr_schedule: constant (the paper's) or cosine decay to 0 over the run, resumed exactly."""
from __future__ import annotations

import pytest
import torch
from conftest import torch_threads
from test_train import FailAt, ToyPlanner, run_toy, same_weights

from selfd.errors import SelfdError
from selfd.sweep.cells import expand
from selfd.train.loop import Hook

pytestmark = pytest.mark.usefixtures("one_thread")
LR, EPOCHS, STEPS = 1e-2, 4, 4 * 5  # the toy set: 40 samples, batches of 8


class RecordLr(Hook):
    """The lr each step used (set before its optimiser step)."""

    def __init__(self):
        self.lrs = []

    def after_step(self, state):
        self.lrs.append(state.optimizer.param_groups[0]["lr"])


def torch_cosine(steps: int) -> list[float]:
    opt = torch.optim.SGD([torch.zeros(1, requires_grad=True)], lr=LR)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=steps, eta_min=0.0)
    lrs = []
    for _ in range(steps):
        lrs.append(opt.param_groups[0]["lr"])
        opt.step()
        sched.step()
    return lrs


@pytest.fixture(scope="module")
def cosine(tmp_path_factory):
    """The uninterrupted run, on one thread as the tests comparing with it (a module fixture runs
    before the function fixture one_thread, and another thread count rounds differently)."""
    record = RecordLr()
    with torch_threads(1):
        model, _ = run_toy(tmp_path_factory.mktemp("cosine"), hooks=[record], epochs=EPOCHS, lr=LR,
                           lr_schedule="cosine")
    return model, record.lrs


def test_cosine_decays_to_zero_as_torch_does(cosine):
    lrs = cosine[1]
    assert len(lrs) == STEPS and lrs[0] == LR and lrs[-1] < 0.01 * LR
    assert lrs == pytest.approx(torch_cosine(STEPS), rel=1e-9, abs=1e-12)


def test_constant_keeps_the_lr(tmp_path):
    record = RecordLr()
    run_toy(tmp_path, hooks=[record], epochs=1, lr=LR)
    assert record.lrs == [LR] * 5


def test_resume_continues_the_schedule(tmp_path, cosine):
    with pytest.raises(RuntimeError, match="step 8"):
        run_toy(tmp_path, hooks=[FailAt(8)], epochs=EPOCHS, lr=LR, lr_schedule="cosine")  # last.pt at step 6
    record = RecordLr()
    model, res = run_toy(tmp_path, hooks=[record], epochs=EPOCHS, lr=LR, lr_schedule="cosine")
    assert res.steps == STEPS and record.lrs == cosine[1][6:]
    assert same_weights(model, cosine[0])


def test_unknown_schedule_is_one_line_error(tmp_path):
    with pytest.raises(SelfdError, match="train.lr_schedule: unknown 'linear'; known: constant, cosine"):
        run_toy(tmp_path, model=ToyPlanner(), lr_schedule="linear")
    assert not list(tmp_path.iterdir())  # nothing written


def test_the_profile_default_is_constant_and_the_option_reaches_the_train_stage():
    def schedule(*extra):
        cell = expand(["+table=architecture", "profile=smoke", "rows=[bev_none]", *extra])[0]
        return cell.plan.nodes["train"].config["train"]["lr_schedule"]
    assert schedule() == "constant" and schedule("train.lr_schedule=cosine") == "cosine"
