"""The embedded world as a data source: labels are the expert's truth, presets differ, the
prepare CLI is deterministic, atomic and fails in one line."""
from __future__ import annotations

import numpy as np
import pytest
import yaml

from selfd.cli import prepare
from selfd.data.schema import DT, FORWARD, K, LEFT, RIGHT, to_ego_frame
from selfd.data.store import Store
from selfd.world.generate import (SIM_DT, SplitSpec, draw_look, frame_steps, render_scene, setup_scene,
                                  town_config, town_seed)
from selfd.world.presets import PRESETS, get_preset
from selfd.world.webvideo import WebSpec, web_statistics

SMALL = (64, 36)


def test_waypoints_are_the_experts_future_path():
    spec = SplitSpec("nuscenes_boston", samples=40, image_size=SMALL)
    samples, view = render_scene(spec, 1), setup_scene(spec, 1)
    ep, steps = view.episode, frame_steps(get_preset("nuscenes_boston"))
    stride = int(round(DT / SIM_DT))
    for sample, step in zip(samples[::7], steps[::7]):
        truth = to_ego_frame(ep.ego[step + stride * np.arange(1, K + 1), :2], tuple(ep.ego[step, :3]))
        np.testing.assert_allclose(sample.waypoints, truth, atol=1e-4)
        assert sample.speed == pytest.approx(ep.ego[step, 3], abs=1e-5)
        assert sample.command == ep.command[step]


def test_commands_match_the_turn_then_made():
    spec = SplitSpec("nuscenes_singapore", samples=400, image_size=SMALL)
    samples = [s for scene in range(10) for s in render_scene(spec, scene)]
    final_y = {c: [s.waypoints[-1, 1] for s in samples if s.command == c] for c in (LEFT, FORWARD, RIGHT)}
    assert len(final_y[LEFT]) >= 5 and len(final_y[RIGHT]) >= 5
    assert np.mean(final_y[LEFT]) > 1.0 > np.mean(final_y[FORWARD]) > -1.0 > np.mean(final_y[RIGHT])


def test_agents_are_other_vehicles_in_the_ego_frame():
    spec = SplitSpec("waymo", samples=40, image_size=SMALL)
    sample = render_scene(spec, 0)[10]
    assert sample.agents.ndim == 3 and sample.agents.shape[0] == K and sample.agents.shape[2] == 5
    d = np.hypot(sample.agents[0, :, 0], sample.agents[0, :, 1])
    assert d.min() > 1.5  # nobody sits on the ego
    assert (sample.agents[..., 3] > sample.agents[..., 4]).all()  # length > width: vehicles


def test_presets_differ_where_the_datasets_do():
    sg, boston = town_config(get_preset("nuscenes_singapore"), 1), town_config(get_preset("nuscenes_boston"), 1)
    assert sg.handedness == "left" and boston.handedness == "right"
    fovs = {name: p.rig.fov_deg for name, p in PRESETS.items()}
    assert fovs["waymo"] != fovs["argoverse"] != fovs["nuscenes_boston"]
    assert get_preset("nuscenes_singapore").weather_probs["rain"] == 0
    assert get_preset("waymo").time_probs["night"] == pytest.approx(0.19)
    ratio = {n: p.paper_samples for n, p in PRESETS.items() if p.labelled}
    assert ratio == {"nuscenes_boston": 13000, "nuscenes_singapore": 11000, "argoverse": 11000, "waymo": 26000}


def test_web_scenes_randomise_the_camera():
    spec = SplitSpec("web", samples=1, image_size=SMALL)
    fovs = {round(setup_scene(spec, s).camera.fov_deg, 3) for s in range(4)}
    assert len(fovs) == 4


def test_night_scenes_are_darker():
    spec = SplitSpec("nuscenes_singapore", samples=1, image_size=SMALL)
    light = {}
    for scene in range(30):
        view = setup_scene(spec, scene)
        light.setdefault(view.appearance.time_of_day, []).append(view.frame(30).mean())
        if "night" in light and "day" in light:
            break
    assert np.mean(light["night"]) < 0.5 * np.mean(light["day"])


def test_a_relit_twin_is_the_same_scenes_in_other_light():
    """time_of_day relights a split: every scene's drive, labels and weather stay; only the light changes."""
    base = SplitSpec("waymo", "val", 1, SMALL)
    for scene in range(3):
        day, night = (render_scene(SplitSpec("waymo", "val", 1, SMALL, time_of_day=t), scene)[:2]
                      for t in ("day", "night"))
        original = render_scene(base, scene)[:2]
        for a, b, c in zip(day, night, original):
            assert a.meta["scene"] == b.meta["scene"] == c.meta["scene"]
            assert (a.meta["time_of_day"], b.meta["time_of_day"]) == ("day", "night")
            assert a.meta["weather"] == b.meta["weather"] == c.meta["weather"]
            np.testing.assert_array_equal(a.waypoints, b.waypoints)
            np.testing.assert_array_equal(a.waypoints, c.waypoints)
            assert a.speed == b.speed and a.command == b.command
            assert b.image.mean() < 0.5 * a.image.mean()


def test_prepare_is_deterministic_and_seeded(tmp_path, run_cli):
    common = ["source=argoverse", "samples=50", "image_size=[48,32]", "workers=2"]
    for name, seed in (("a", 0), ("b", 0), ("c", 1)):
        assert run_cli(prepare.main, *common, f"seed={seed}", f"out={tmp_path / name}")[0] == 0
    a, b, c = (Store(tmp_path / n) for n in "abc")
    assert len(a) == 50 and a.digest == b.digest != c.digest
    assert set(a.index["split"]) == {"train"} and a.index["labelled"].all()


def test_prepare_web_renders_video_and_reads_it_back(tmp_path, run_cli):
    out = tmp_path / "web"
    code, _, err = run_cli(prepare.main, "source=web", "hours=0.01", "fps=1", "video_fps=4", "image_size=[48,32]",
                           f"out={out}")
    assert code == 0, err
    store = Store(out)
    stats = web_statistics(WebSpec(0.01, 3600.0, 4.0, (48, 32)), fps=1.0)  # 36 s: two 20-30 s clips
    assert stats["clips"] == 2 == store.index["scene"].nunique() and len(store) == stats["frames"]
    assert not store.index["labelled"].any()
    assert (tmp_path / "web.videos" / "web_00001.truth.npz").exists()


def test_web_is_many_short_clips_and_more_hours_extend_fewer():
    few, more = WebSpec(1.0, 170.0).looks, WebSpec(3.0, 170.0).looks
    assert more[:len(few)] == few and len(more) > 2.5 * len(few)  # a superset, drawn clip by clip
    assert all(20.0 <= look.seconds <= 30.0 for look in more)
    assert len({(look.camera.fov_deg, look.handedness, look.appearance) for look in more}) == len(more)


def test_laptop_web_hours_are_web_scale():
    laptop = yaml.safe_load(open("conf/profile/laptop.yaml"))
    hours = laptop["hours"]
    stats = web_statistics(WebSpec(laptop["web_hours"], laptop["web_seconds_per_hour"]))
    source_frames = round(get_preset("nuscenes_boston").paper_samples * laptop["scale"])
    assert stats["clips"] >= 60 and stats["frames"] >= 5 * source_frames and max(hours) >= 10 * min(hours)
    assert stats["night"] > 0.2 and stats["rain"] > 0.15 and 0.3 < stats["left_hand"] < 0.7
    assert stats["fov_deg_max"] - stats["fov_deg_min"] > 40


def test_val_splits_have_power_in_unseen_towns():
    val = SplitSpec("nuscenes_singapore", "val", 480, SMALL)
    looks = [draw_look(val, s) for s in range(val.scenes)]
    assert val.scenes == 60 and len({look.town for look in looks}) == 8
    assert sum(look.appearance.time_of_day == "night" for look in looks) >= 10
    train_towns = {town_seed(SplitSpec("nuscenes_singapore"), i) for i in range(4)}
    assert not train_towns & {town_seed(val, look.town) for look in looks}
    samples = render_scene(val, 0)
    assert len(samples) == 8 and np.allclose(np.diff([s.meta["timestamp"] for s in samples]), 2.5)


@pytest.mark.parametrize("args, message", [
    (["source=nowhere", "out=x"], "unknown source 'nowhere'"),
    (["source=waymo", "scale=0", "out=x"], "scale must be > 0"),
    (["source=waymo", "samples=5", "out=/proc/none/x"], "cannot write here"),
    (["source=waymo", "split=test", "samples=5", "out=x"], "unknown split 'test'"),
    (["source=waymo", "colour=red", "out=x"], "unknown option 'colour'"),
    (["source=waymo", "time_of_day=noon", "samples=5", "out=x"], "unknown time_of_day 'noon'"),
    (["source=web", "time_of_day=night", "out=x"], "cannot be relit"),
])
def test_prepare_bad_input_is_one_line(tmp_path, monkeypatch, run_cli, args, message):
    monkeypatch.chdir(tmp_path)
    code, _, err = run_cli(prepare.main, *args)
    assert code == 2 and err.count("\n") == 1 and message in err
    assert not (tmp_path / "x").exists()


def test_web_videos_are_reused_and_a_changed_spec_is_refused(tmp_path):
    from selfd.errors import SelfdError
    from selfd.world.webvideo import WebSpec, write_web_videos
    spec = WebSpec(hours=0.01, video_fps=2, image_size=(48, 32))
    folder = write_web_videos(tmp_path / "v", spec)
    stamp = (folder / "web_00000.mp4").stat().st_mtime_ns
    assert write_web_videos(tmp_path / "v", spec) == folder  # complete: reused, not re-rendered
    assert (folder / "web_00000.mp4").stat().st_mtime_ns == stamp
    with pytest.raises(SelfdError, match="another spec"):
        write_web_videos(tmp_path / "v", WebSpec(hours=0.01, video_fps=3, image_size=(48, 32)))
