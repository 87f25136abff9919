"""Table 5's machinery beyond a single episode: lockstep batches (the same trajectories as one
episode at a time), recovery data (the expert's noise injection, labelled with its clean
plan), per-route scenes for the claims' bootstrap and the closed-loop claims' verdicts."""
from __future__ import annotations

import copy
import math
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from selfd.core.camera import Camera
from selfd.data.schema import K
from selfd.errors import SelfdError
from selfd.evaluate.closed_loop import ClosedLoopConfig, Episode, planner_policy, run_episodes
from selfd.evaluate.suites import NOCRASH_REGULAR, load_town, recovery_scene, suite_samples
from selfd.report.aggregate import runs_to_long, summarize
from selfd.report.claims import FAILS, HOLDS, UNRESOLVED, not_worse
from selfd.report.layouts import BY_NAME
from selfd.report.paired import table_data
from selfd.stages.closed_loop import route_scenes
from selfd.world.appearance import Appearance, get_palette
from selfd.world.generate import waypoints
from selfd.world.recovery import PerturbedWorld, RecoveryNoise, clean_plan, simulate_recovery
from selfd.world.routes import LaneGraph
from selfd.world.town import TownConfig, make_town
from selfd.world.traffic import DriverProfile, simulate

CAMERA = Camera(64, 36, fov_deg=90.0, mount_height=1.4, pitch_deg=0.0)
SHORT = ClosedLoopConfig(timeout_speed=50.0, timeout_slack=3.0)  # episodes of a few seconds


class ImagePolicy:
    """Plans at a speed set by the image's brightness, bending with the command: what it does
    depends on what it sees, and each sample only on itself."""

    def __init__(self):
        self.sizes = []

    def batch(self, images, speeds, commands):
        self.sizes.append(len(images))
        v = 3.0 + images.reshape(len(images), -1).mean(1) / 64.0
        x = v[:, None] * 0.5 * np.arange(1, K + 1)
        return np.stack([x, 0.02 * (1 - commands)[:, None] * x ** 2], -1)


@pytest.fixture(scope="module")
def episodes():
    town = make_town(TownConfig(seed=7, blocks=(2, 2)))
    lanes = LaneGraph(town)
    routes = [lanes.random_route(np.random.default_rng(s), 3) for s in range(3)]
    look = Appearance(get_palette("boston"))
    return [Episode(town, r, look, CAMERA, n_traffic=4, seed=10 + i) for i, r in enumerate(routes)]


def _same(a, b) -> bool:
    return (a.outcome, a.steps, a.route_completion, a.collisions) == (b.outcome, b.steps, b.route_completion,
                                                                      b.collisions)


def test_lockstep_batches_give_one_at_a_time_trajectories(episodes):
    batched, single = ImagePolicy(), ImagePolicy()
    together = run_episodes(batched, episodes, SHORT)
    alone = run_episodes(single, episodes, SHORT, batch=1)
    assert max(batched.sizes) == 3 and set(single.sizes) == {1} and len(batched.sizes) < len(single.sizes)
    for a, b in zip(together, alone):
        assert _same(a, b) and np.array_equal(a.ego, b.ego) and np.array_equal(a.contact, b.contact)
    two = run_episodes(ImagePolicy(), episodes, SHORT, batch=2)  # the third waits for a free place
    assert all(np.array_equal(a.ego, b.ego) for a, b in zip(two, alone))
    with pytest.raises(SelfdError, match="batch"):
        run_episodes(ImagePolicy(), episodes, SHORT, batch=0)


def _planner():
    import torch

    from selfd.models.planner import PlannerConfig, build_planner

    torch.manual_seed(0)
    model = build_planner(PlannerConfig(kind="bev_multi", backbone="resnet18", image_size=(64, 36), hidden=16))
    return planner_policy(model, "cpu")


def test_planner_batches_match_its_single_calls():
    policy = _planner()
    images = np.random.default_rng(0).integers(0, 256, (4, 36, 64, 3), dtype=np.uint8)
    speeds, commands = np.array([0.0, 3.0, 6.0, 9.0]), np.array([0, 1, 2, 1])
    one = np.stack([policy(im, s, c) for im, s, c in zip(images, speeds, commands)])
    assert np.allclose(policy.batch(images, speeds, commands), one, atol=1e-5)


@pytest.mark.slow
def test_planner_in_lockstep_drives_as_one_at_a_time(episodes):
    """The convolutions round differently per batch size (~1e-7 m), nothing more."""
    policy, short = _planner(), replace(SHORT, timeout_slack=0.5)
    for a, b in zip(run_episodes(policy, episodes[:2], short), run_episodes(policy, episodes[:2], short, batch=1)):
        assert _same(a, b) and np.allclose(a.ego, b.ego, atol=1e-3)


# ---- recovery data ----

def test_noise_schedule_is_triangular_impulses():
    noise = RecoveryNoise()
    off = noise.schedule(np.random.default_rng(0), 600, 0.1)
    active = np.flatnonzero(np.abs(off).sum(1) > 0)
    runs = np.split(active, np.flatnonzero(np.diff(active) > 1) + 1)
    assert len(runs) >= 8
    for run in runs:
        seg = off[run]
        axis = int(np.abs(seg[:, 1]).max() > 0)
        assert not np.abs(seg[:, 1 - axis]).any()          # one control per impulse
        peak = np.abs(seg[:, axis]).max()
        lo, hi = noise.accel if axis else noise.steer
        assert peak <= hi and (len(run) < 5 or peak >= 0.5 * lo)
        top = int(np.abs(seg[:, axis]).argmax())
        assert np.all(np.diff(np.abs(seg[: top + 1, axis])) >= 0) and np.all(np.diff(np.abs(seg[top:, axis])) <= 0)
    gaps = [b[0] - a[-1] for a, b in zip(runs, runs[1:])]
    assert min(gaps) * 0.1 >= noise.gap_s[0] - 0.2
    with pytest.raises(SelfdError, match="RecoveryNoise"):
        RecoveryNoise(steer=(0.3, 0.1))


@pytest.fixture(scope="module")
def town1():
    return load_town(NOCRASH_REGULAR.town("town1").config)[0]


def test_recovery_without_noise_is_the_clean_expert(town1):
    prof, steps = DriverProfile(cruise=8.0), list(range(20, 50, 5))
    clean = simulate(town1, prof, 8.0, 15, np.random.default_rng(5))
    quiet = RecoveryNoise(gap_s=(1e3, 1e3))
    ep, plans = simulate_recovery(town1, prof, 8.0, 15, np.random.default_rng(5), np.random.default_rng(6),
                                  noise=quiet, label_steps=steps)
    assert np.array_equal(ep.ego, clean.ego) and np.array_equal(ep.others, clean.others)
    assert all(np.array_equal(plans[k], waypoints(clean, k)) for k in steps)


def test_recovery_labels_are_the_clean_plan_from_the_perturbed_state(town1):
    prof, steps = DriverProfile(cruise=8.0), list(range(20, 60, 5))
    clean = simulate(town1, prof, 9.0, 15, np.random.default_rng(5))
    ep, plans = simulate_recovery(town1, prof, 9.0, 15, np.random.default_rng(5), np.random.default_rng(6),
                                  label_steps=steps)
    assert np.abs(ep.ego[:, :2] - clean.ego[:, :2]).max() > 0.3            # the noise moved the ego
    moved = [k for k in steps if np.abs(plans[k] - waypoints(ep, k)).max() > 0.05]
    assert moved  # labels are not the noisy future
    # a label is the rollout of the noise-free world from that state (the near copy is exact)
    again = PerturbedWorld(town1, prof, np.random.default_rng(5), 0.1)
    again.reset(15)
    offsets = RecoveryNoise().schedule(np.random.default_rng(6), 90, 0.1)
    for k in range(max(steps) + 1):
        if k in moved[:2]:
            full = copy.deepcopy(again, memo={id(again.town): again.town, id(again.lanes): again.lanes})
            assert np.array_equal(plans[k], clean_plan(full, radius=math.inf))
        again.offset = tuple(offsets[k])
        again.step()


def test_centre_labels_are_the_route_centre_line(town1):
    """labels="centre": the route's centre line at the distances the ego reaches (ExpertPolicy's
    plan); without noise they differ from the driven positions by the expert's tracking error
    only, and from a perturbed state they lead back onto the centre line."""
    prof, steps = DriverProfile(cruise=8.0), list(range(20, 60, 5))
    kw = dict(label_steps=steps)
    quiet = RecoveryNoise(gap_s=(1e3, 1e3), labels="centre")
    ep, plans = simulate_recovery(town1, prof, 9.0, 15, np.random.default_rng(5), np.random.default_rng(6),
                                  noise=quiet, **kw)
    gaps = [np.abs(plans[k] - waypoints(ep, k)).max() for k in steps]
    assert max(gaps) < 0.8 and max(gaps) > 0  # the expert's own lateral error, < 0.8 m
    noisy, centre = (simulate_recovery(town1, prof, 9.0, 15, np.random.default_rng(5), np.random.default_rng(6),
                                       noise=RecoveryNoise(labels=labels), **kw)[1] for labels in ("driven", "centre"))
    # from a perturbed state the centre labels lead back to the line at once: they differ from
    # the driven rollouts (which return over a second or two) by up to the offset
    gaps = [np.abs(noisy[k] - centre[k]).max() for k in steps]
    assert min(gaps) > 0.1 and max(gaps) < 1.0
    with pytest.raises(SelfdError, match="labels"):
        RecoveryNoise(labels="middle")


def test_suite_samples_recovery_share():
    assert [recovery_scene(s, 0.5) for s in range(6)] == [True, False, True, False, True, True]
    assert sum(recovery_scene(s, 0.3) for s in range(100)) in (29, 30, 31)
    assert not any(recovery_scene(s, 0.0) for s in range(50))
    kw = dict(image_size=(48, 32), scene_seconds=4.0)  # 8 frames per scene: scene 1 = frames 8..15
    clean = list(suite_samples(NOCRASH_REGULAR, "town1", 16, **kw))
    mixed = list(suite_samples(NOCRASH_REGULAR, "town1", 16, recovery=0.5, **kw))
    assert all(np.array_equal(a.image, b.image) and np.array_equal(a.waypoints, b.waypoints)
               for a, b in zip(clean[8:], mixed[8:]))                 # a clean scene stays as it was
    assert not all(np.array_equal(a.waypoints, b.waypoints) for a, b in zip(clean[:8], mixed[:8]))  # recovery
    free = list(suite_samples(NOCRASH_REGULAR, "town1", 2, labelled=False, split="unlabelled", recovery=1.0, **kw))
    assert all(s.waypoints is None for s in free)
    with pytest.raises(SelfdError, match="recovery"):
        next(suite_samples(NOCRASH_REGULAR, "town1", 2, recovery=1.5, **kw))


# ---- per-route scenes and the claims ----

def test_route_scenes_pool_a_routes_weathers():
    rows = [dict(town="town2", route=r, weather=w, success=s, route_completion=rc)
            for r, w, s, rc in ((0, "day_clear", True, 100.0), (0, "dusk_rain", False, 40.0),
                                (1, "day_clear", False, 10.0), (1, "dusk_rain", False, 30.0))]
    scenes = route_scenes(rows)
    assert scenes["all"]["town2-r00"] == {"sr": 50.0, "rc": 70.0, "n": 2}
    assert scenes["dusk_rain"]["town2-r01"] == {"sr": 0.0, "rc": 30.0, "n": 1} and set(scenes) == {
        "all", "day_clear", "dusk_rain"}


def _closed_loop_runs(sr: dict, seeds=(0, 1, 2), routes: int = 25) -> pd.DataFrame:
    """Runs whose per-route success (0/100) is drawn at each row's rate: {row: rate %}."""
    rng, records = np.random.default_rng(0), []
    for row, rate in sr.items():
        for seed in seeds:
            wins = rng.random((routes, 2)) < rate / 100  # routes x 2 weathers
            scenes = {f"town2-r{r:02d}": {"sr": 50.0 * wins[r].sum(), "n": 2} for r in range(routes)}
            records.append({"run_id": f"{row}-{seed}", "start_time": len(records), "tags.row": row,
                            "tags.seed": str(seed), "tags.profile": "smoke", "tags.data": "synthetic",
                            "metrics.town2/all/sr": 100.0 * wins.mean(), "scenes": {"town2": {"all": scenes}}})
    return pd.DataFrame(records)


def test_not_worse_verdicts_over_routes_and_seeds():
    layout = BY_NAME["closed_loop"]
    runs = _closed_loop_runs({"good": 60.0, "same": 60.0, "bad": 10.0})
    data = table_data(layout, summarize(runs_to_long(runs, layout)).drop(columns=["profile", "data"]), runs)
    verdict = not_worse("good", "bad")(data)
    assert verdict.status == HOLDS and "3 seeds × 25 scenes" in verdict.evidence
    assert not_worse("bad", "good")(data).status == FAILS
    assert not_worse("same", "good")(data).status == UNRESOLVED   # equal rates: within the interval
