"""Recovery data: the expert driving with injected control noise, labelled with its clean plan.

Imitation learning's compounding errors: a planner trained only on the expert's own states
never sees the car off the lane centre, at an angle, or too slow, so it cannot plan back
from there. CIL's remedy (Codevilla et al. 2018, noise injection) perturbs the expert's
controls while recording: short triangular impulses at random times, on the steering or the
throttle. The frames show the perturbed states; the labels are what the expert would drive
from each of them without noise, here the ego's positions over the next K waypoints in a
noise-free copy of the world (the clean labels' definition, continued from the perturbed
state). The noise itself is never a label.

New code only: the open-loop presets' worlds and renders do not use it.
"""
from __future__ import annotations

import copy
from collections import defaultdict
from dataclasses import dataclass

import numpy as np

from selfd.data.schema import DT, K, to_ego_frame
from selfd.errors import SelfdError
from selfd.world.generate import waypoints
from selfd.world.town import Town
from selfd.world.traffic import MAX_STEER, DriverProfile, Episode, TrafficWorld


LABELS = ("driven", "centre")


def centre_point(world: TrafficWorld) -> np.ndarray:
    """The ego's route centre line at its current distance along the route, (2,)."""
    d = world.drivers[0]
    return d.path.xy[d.path.index(d.s)].copy()


@dataclass(frozen=True)
class RecoveryNoise:
    """Triangular impulses on the ego's expert controls: one every gap_s (uniform) seconds,
    lasting duration_s, peaking at a uniform |offset| with a random sign; a throttle_share of
    them perturb the acceleration (m/s^2), the others the steering (rad). `labels`: "driven"
    (the positions the expert's ego reaches, as the clean scenes' labels) or "centre" (the
    route's centre line at the distances it reaches: ExpertPolicy's plan, which the closed-loop
    controller tracks to 100 % SR on Town 2 where the driven positions reach 60 %)."""
    gap_s: tuple[float, float] = (1.0, 4.0)
    duration_s: tuple[float, float] = (0.5, 1.5)
    steer: tuple[float, float] = (0.05, 0.25)
    accel: tuple[float, float] = (1.5, 4.0)
    throttle_share: float = 0.3
    labels: str = "driven"

    def __post_init__(self):
        pairs = (self.gap_s, self.duration_s, self.steer, self.accel)
        if any(len(p) != 2 or not 0 < p[0] <= p[1] for p in pairs) or not 0 <= self.throttle_share <= 1:
            raise SelfdError(f"RecoveryNoise: ranges must be 0 < lo <= hi and throttle_share in [0, 1]; got {self}")
        if self.labels not in LABELS:
            raise SelfdError(f"RecoveryNoise: labels must be one of {LABELS}, got {self.labels!r}")

    def schedule(self, rng: np.random.Generator, steps: int, dt: float) -> np.ndarray:
        """(steps, 2) offsets (steer, accel) added to the expert's controls at each step."""
        out, t, horizon = np.zeros((steps, 2)), 0.0, steps * dt
        while (t := t + rng.uniform(*self.gap_s)) < horizon:
            length, axis = rng.uniform(*self.duration_s), int(rng.random() < self.throttle_share)
            peak = rng.uniform(*(self.accel if axis else self.steer)) * rng.choice([-1.0, 1.0])
            k = np.arange(int(t / dt), min(int((t + length) / dt) + 1, steps))
            out[k, axis] += peak * (1 - np.abs(2 * (k * dt - t) / length - 1)).clip(0)
            t += length
        return out


class PerturbedWorld(TrafficWorld):
    """A TrafficWorld whose ego adds `offset` (steer, accel) to its expert controls."""

    offset = (0.0, 0.0)

    def _pursuit(self, target: np.ndarray) -> np.ndarray:
        steer = super()._pursuit(target)
        steer[0] = np.clip(steer[0] + self.offset[0], -MAX_STEER, MAX_STEER)
        return steer

    def _accel(self, v_target: np.ndarray, gap: np.ndarray, v_lead: np.ndarray) -> np.ndarray:
        accel = super()._accel(v_target, gap, v_lead)
        accel[0] += self.offset[1]
        return accel


# TrafficWorld's per-vehicle arrays (index 0 the ego), cut down with its drivers
PER_VEHICLE = ("state", "size", "wheelbase", "height", "color", "amax", "bcomf", "headway", "gap0")
NEAR = 100.0  # metres: farther vehicles cannot enter the ego's 60 m look-ahead within a plan's 2.5 s


def near_copy(world: TrafficWorld, radius: float = NEAR) -> TrafficWorld:
    """A noise-free copy of the world with the ego and the vehicles within `radius` only (the
    others cannot reach the ego's look-ahead within a plan): a plan's rollout costs a fraction."""
    keep = np.flatnonzero(np.hypot(*(world.state[:, :2] - world.state[0, :2]).T) <= radius)
    memo = {id(world.town): world.town, id(world.lanes): world.lanes}
    ghost = copy.copy(world)
    ghost.drivers = [copy.deepcopy(world.drivers[i], memo) for i in keep]
    for name in PER_VEHICLE:
        setattr(ghost, name, getattr(world, name)[keep].copy())
    new = {int(old): i for i, old in enumerate(keep)}
    ghost.holders = defaultdict(set, {node: {new[i] for i in held if i in new} for node, held in world.holders.items()})
    ghost.rng, ghost.offset = copy.deepcopy(world.rng), (0.0, 0.0)
    return ghost


def clean_plan(world: TrafficWorld, radius: float = NEAR, centre: bool = False) -> np.ndarray:
    """(K, 2) ego-frame positions the ego reaches every DT in a noise-free copy of the world;
    centre: the route's centre line at the distances it reaches instead (ExpertPolicy's plan)."""
    ghost, stride, future = near_copy(world, radius), int(round(DT / world.dt)), []
    for n in range(1, K * stride + 1):
        ghost.step()
        if n % stride == 0:
            future.append(centre_point(ghost) if centre else ghost.state[0, :2].copy())
    return to_ego_frame(np.array(future), tuple(world.state[0, :3])).astype(np.float32)


def simulate_recovery(town: Town, profile: DriverProfile, duration_s: float, n_traffic: int,
                      rng: np.random.Generator, noise_rng: np.random.Generator, dt: float = 0.1,
                      start_at_rest: bool = False, noise: RecoveryNoise = RecoveryNoise(),
                      label_steps=()) -> tuple[Episode, dict[int, np.ndarray]]:
    """traffic.simulate with the ego's controls perturbed by `noise` (drawn from noise_rng);
    also the clean plan (K, 2) at each of label_steps: a rollout of a noise-free copy, or,
    where no noise acts during the plan's horizon, the ego's own future (the same path); with
    noise.labels == "centre", the route's centre line at the distances either reaches."""
    world = PerturbedWorld(town, profile, rng, dt)
    world.reset(n_traffic)
    if start_at_rest:
        world.state[0, 3] = 0.0
    steps, stride = int(round(duration_s / dt)), int(round(DT / dt))
    horizon = K * stride
    offsets = noise.schedule(noise_rng, steps, dt)
    noisy = {k for k in label_steps if offsets[k:k + horizon].any()}
    n, centre = len(world.drivers) - 1, noise.labels == "centre"
    ego, command, others = np.empty((steps, 4)), np.empty(steps, np.int8), np.empty((steps, n, 5), np.float32)
    on_route = np.empty((steps, 2))
    plans = {}
    for k in range(steps):
        ego[k], command[k], others[k] = world.state[0], world.command, world.others
        if centre:
            on_route[k] = centre_point(world)
        if k in noisy:
            plans[k] = clean_plan(world, centre=centre)
        world.offset = tuple(offsets[k])
        world.step()
    ep = Episode(dt * np.arange(steps), ego, command, others, world.height[1:], world.color[1:])

    def own(k: int) -> np.ndarray:
        if not centre:
            return waypoints(ep, k)
        return to_ego_frame(on_route[k + stride * np.arange(1, K + 1)], tuple(ep.ego[k, :3])).astype(np.float32)

    return ep, {k: plans[k] if k in plans else own(k) for k in label_steps}
