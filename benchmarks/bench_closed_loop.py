"""Closed-loop simulation rate with a planner in the loop vs the planner's own inference rate.

Town 2 of the nocrash_regular suite (regular traffic), day_clear, policy at 10 Hz (every
simulator step), batch 1. The simulator's share of a step is everything but the policy
(rendering, controller, traffic, scoring); the design's target (<= 20 %) is set for a
ResNet-18 planner at 128 x 72 (bev_multi, untrained: its timing does not depend on its
weights). The laptop profile's narrow planner (resnet18_w16 at 96 x 54, 1/16 of the FLOPs)
is measured too: with it the simulator is most of a closed-loop step, which sets Table 5's
wall time. Table 5 drives a cell's episodes in lockstep batches (the planner called once per
step on every episode due a plan); the laptop planner's episodes/s one at a time and in one
batch of LOCKSTEP episodes (each cut at LOCKSTEP_STEPS steps) give that speed-up.
"""
from __future__ import annotations

import time

import numpy as np
import torch

from benchmarks.closed_loop_lockstep import drive, episodes
from benchmarks.harness import Result, rate
from selfd.evaluate.closed_loop import ClosedLoopConfig, planner_policy, run_episode
from selfd.evaluate.suites import NOCRASH_REGULAR, load_town, make_routes
from selfd.models.planner import PlannerConfig, build_planner
from selfd.world.render import Renderer

SIZE = (128, 72)
LAPTOP_SIZE = (96, 54)
STEPS = 400  # simulator steps measured per configuration
LOCKSTEP, LOCKSTEP_STEPS = 16, 100  # episodes of the lockstep comparison, steps each at most


def _loop(policy, camera, cfg: ClosedLoopConfig) -> tuple[float, float, int]:
    """Policy seconds, simulator seconds and steps over episodes of Town 2's routes."""
    st = NOCRASH_REGULAR.town("town2")
    town, _ = load_town(st.config)
    renderer = Renderer(camera, town.ground)
    app = NOCRASH_REGULAR.weather("day_clear").appearance(st.palette)
    policy_s = sim_s = steps = 0
    for r, route in enumerate(make_routes(NOCRASH_REGULAR, "town2")):
        res = run_episode(policy, town, route, app, camera, cfg, n_traffic=st.n_traffic, seed=r, renderer=renderer)
        policy_s, sim_s, steps = policy_s + res.policy_seconds, sim_s + res.sim_seconds, steps + res.steps
        if steps >= STEPS:
            break
    return policy_s, sim_s, steps


def _share(backbone: str, size: tuple[int, int], cfg: ClosedLoopConfig) -> tuple[float, float, float]:
    """(planner calls/s alone, closed-loop steps/s, simulator share) of a planner."""
    torch.manual_seed(0)
    model = build_planner(PlannerConfig(kind="bev_multi", backbone=backbone, image_size=size))
    policy = planner_policy(model, "cpu")
    image = np.random.default_rng(0).integers(0, 256, (size[1], size[0], 3), dtype=np.uint8)

    def one_call() -> int:
        policy(image, 5.0, 1)
        return 1

    infer = rate(one_call, min_seconds=3.0, warmup=3)
    start = time.perf_counter()
    policy_s, sim_s, steps = _loop(policy, NOCRASH_REGULAR.camera(*size), cfg)
    return infer, steps / (time.perf_counter() - start), sim_s / (sim_s + policy_s)


def _lockstep() -> tuple[float, float]:
    """Episodes/s of the laptop planner on LOCKSTEP Town 2 episodes: one at a time, in one batch."""
    torch.manual_seed(0)
    policy = planner_policy(build_planner(PlannerConfig(kind="bev_multi", backbone="resnet18_w16",
                                                        image_size=LAPTOP_SIZE)), "cpu")
    eps = episodes(LOCKSTEP, LAPTOP_SIZE)
    rates = []
    for batch in (1, LOCKSTEP):
        steps_per_s, results = drive(policy, eps, batch, LOCKSTEP_STEPS)
        rates.append(steps_per_s * len(results) / sum(r.steps for r in results))
    return rates[0], rates[1]


def run() -> list[Result]:
    cfg = ClosedLoopConfig(max_stopped_s=10.0)  # an untrained planner may stand: move on to the next route
    infer, steps, share = _share("resnet18", SIZE, cfg)
    _, laptop_steps, laptop_share = _share("resnet18_w16", LAPTOP_SIZE, cfg)
    _, alone_s, alone_steps = _loop(lambda im, v, c: np.column_stack([np.arange(1, 6) * 2.5, np.zeros(5)]),
                                    NOCRASH_REGULAR.camera(*SIZE), cfg)
    note = (f"Town 2, {NOCRASH_REGULAR.town('town2').n_traffic} vehicles, {SIZE[0]}x{SIZE[1]}, "
            f"torch threads {torch.get_num_threads()}")
    laptop = f"resnet18_w16 {LAPTOP_SIZE[0]}x{LAPTOP_SIZE[1]} (the laptop profile's planner), batch 1"
    one, together = _lockstep()
    episode = f"laptop planner, {LOCKSTEP} Town 2 episodes of <= {LOCKSTEP_STEPS} steps"
    return [
        Result("planner inference alone (batch 1)", infer, "calls/s", note="bev_multi resnet18, untrained"),
        Result("closed-loop steps with the planner", steps, "steps/s", note=note),
        Result("simulator share of a closed-loop step", 100 * share, "%", target="<= 20", note=note),
        Result("simulator alone (render, control, traffic, scoring)", alone_steps / alone_s, "steps/s", note=note),
        Result("closed-loop steps, laptop planner", laptop_steps, "steps/s", note=laptop),
        Result("simulator share, laptop planner", 100 * laptop_share, "%", note=laptop),
        Result("episodes, one at a time", one, "episodes/s", note=episode),
        Result(f"episodes, lockstep batch {LOCKSTEP}", together, "episodes/s", note=episode),
        Result("lockstep speed-up", together / one, "x", note=f"{episode}; Table 5 batches a cell's episodes"),
    ]
