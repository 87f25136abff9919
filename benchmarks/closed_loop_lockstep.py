"""Lockstep batches vs one episode at a time (issue 13): the planner's batch-1 calls/s against its
batched samples/s (the same model and threads), and closed-loop steps/s of the same Town 2
episodes run one at a time and in one lockstep batch, whose outcomes must agree. The planner
is the default profile's (bev_multi, its backbone and image size), untrained: its timing does
not depend on its weights.

    nice -n 19 python -m benchmarks.closed_loop_lockstep            # 8 episodes, batch 8
    nice -n 19 python -m benchmarks.closed_loop_lockstep episodes=4 seconds=2

The two settings are measured alternately (A B A B ...) and each reported as its median, so
that other work on shared cores slows both alike; the load average is printed with them.
"""
from __future__ import annotations

import os
import statistics
import sys
import time

import numpy as np
import torch

from selfd.evaluate.closed_loop import ClosedLoopConfig, Episode, planner_policy, run_episodes
from selfd.evaluate.suites import NOCRASH_REGULAR, load_town, make_routes
from selfd.models.planner import PlannerConfig, build_planner
from selfd.sweep.config import compose_config
from selfd.world.render import Renderer



def _args(argv: list[str]) -> dict:
    out = {"episodes": 8, "seconds": 3.0, "repeats": 3, "steps": 150}
    for a in argv:
        key, _, value = a.partition("=")
        if key not in out:
            raise SystemExit(f"unknown argument {a!r}; known: {', '.join(f'{k}=' for k in out)}")
        out[key] = type(out[key])(value)
    return out


def inference(policy, batch: int, seconds: float) -> float:
    """Samples per second of policy.batch on batches of `batch` random frames."""
    rng, (w, h) = np.random.default_rng(0), policy.size
    images = rng.integers(0, 256, (batch, h, w, 3), dtype=np.uint8)
    speeds, commands = rng.uniform(0, 10, batch), rng.integers(0, 3, batch)
    policy.batch(images, speeds, commands)
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        policy.batch(images, speeds, commands)
        n += batch
    return n / (time.perf_counter() - start)


def episodes(n: int, size: tuple[int, int]) -> list[Episode]:
    """The first n Town 2 routes in day_clear, seen at `size`."""
    st = NOCRASH_REGULAR.town("town2")
    town, _ = load_town(st.config)
    camera = NOCRASH_REGULAR.camera(*size)
    renderer, look = Renderer(camera, town.ground), NOCRASH_REGULAR.weather("day_clear").appearance(st.palette)
    return [Episode(town, route, look, camera, st.n_traffic, seed=r, renderer=renderer)
            for r, route in enumerate(make_routes(NOCRASH_REGULAR, "town2")[:n])]


def drive(policy, eps: list[Episode], batch: int, steps: int):
    cfg = ClosedLoopConfig(timeout_speed=1e3, timeout_slack=steps * 0.1)  # episodes of <= ~`steps` steps
    start = time.perf_counter()
    results = run_episodes(policy, eps, cfg, batch)
    return sum(r.steps for r in results) / (time.perf_counter() - start), results


def main(argv: list[str]) -> int:
    a = _args(argv)
    profile = compose_config([])["profile"]
    size = tuple(profile["image_size"])
    torch.manual_seed(0)
    model = build_planner(PlannerConfig(kind="bev_multi", backbone=profile["backbone"], image_size=size))
    policy, b = planner_policy(model, "cpu"), a["episodes"]
    print(f"bev_multi {profile['backbone']} {size[0]}x{size[1]} (profile {profile['name']}), "
          f"torch threads {torch.get_num_threads()}, load average {os.getloadavg()[0]:.1f}", flush=True)
    one, many = [], []
    for _ in range(a["repeats"]):
        one.append(inference(policy, 1, a["seconds"]))
        many.append(inference(policy, b, a["seconds"]))
    r1, rb = statistics.median(one), statistics.median(many)
    print(f"inference: batch 1 {r1:.1f} calls/s; batch {b} {rb:.1f} samples/s ({rb / r1:.1f}x)", flush=True)
    eps = episodes(b, size)
    alone, alone_res = drive(policy, eps, 1, a["steps"])
    together, together_res = drive(policy, eps, b, a["steps"])
    same = all(x.outcome == y.outcome and x.steps == y.steps and np.allclose(x.ego, y.ego, atol=1e-3)
               for x, y in zip(alone_res, together_res))
    steps = sum(r.steps for r in alone_res)
    print(f"closed loop, {b} Town 2 episodes, {steps} steps: one at a time {alone:.1f} steps/s; lockstep batch {b} "
          f"{together:.1f} steps/s ({together / alone:.2f}x); same outcomes and traces: {same}; "
          f"load average {os.getloadavg()[0]:.1f}", flush=True)
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
