"""profile.web_clip_seconds: the smoke profile's short web clips. Set, every clip is that long and
keeps its other draws; unset (laptop, paper), the web set's prepare keys and clips are what they
were before the knob existed."""
from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from selfd.errors import SelfdError
from selfd.stages.prepare import prepare_args
from selfd.sweep.build import prepare_node
from selfd.sweep.config import Composer
from selfd.world.generate import draw_look
from selfd.world.webvideo import WebSpec, write_web_videos

# The web set's prepare keys per profile and web_hours (the hours table's three and Table 2's),
# and nuScenes-Boston's train split as a control, as computed by the code before
# profile.web_clip_seconds existed (commit f2eb395). The profile values that enter a prepare
# config are pinned to that commit's, so a later resizing of a profile does not change these
# keys, and a change in how a prepare config is built (a null knob leaking into it) does. If a
# change of these keys is meant (it recomputes every table of that profile), regenerate them:
#   python -c "import sys; sys.path.insert(0, 'tests'); import test_web_clip_seconds as t; print(t.current_keys())"
PINNED = {"laptop": ["profile.image_size=[96,54]", "profile.scale=0.1", "profile.web_seconds_per_hour=340.0"],
          "paper": ["profile.image_size=[400,225]", "profile.scale=1.0", "profile.web_seconds_per_hour=3600.0"]}
KEYS = {
    ("laptop", "web", 1.0): "977af612da7da5462c5e",
    ("laptop", "web", 3.0): "57d0ff0fa645c8f61737",
    ("laptop", "web", 10.0): "92356b576fe87effb1b6",
    ("laptop", "nuscenes_boston", 10.0): "1d429aa2131ed1a42632",
    ("paper", "web", 10.0): "618873fb10508f0fd9d6",
    ("paper", "web", 30.0): "6c182ee738f6e083e7bc",
    ("paper", "web", 100.0): "22e53087b244d3817ecc",
    ("paper", "nuscenes_boston", 10.0): "b1638087441e3885599f",
}


@pytest.fixture(scope="module")
def compose():
    return Composer()


def current_keys(compose: Composer | None = None) -> dict:
    """KEYS as the code computes them now."""
    compose = compose or Composer()
    return {(profile, dataset, hours): prepare_node(compose([f"profile={profile}", *PINNED[profile],
                                                             f"profile.web_hours={hours}"]), dataset, "train").key
            for profile, dataset, hours in KEYS}


def test_laptop_and_paper_prepare_keys_are_unchanged(compose):
    assert current_keys(compose) == KEYS
    for profile in PINNED:  # the profiles as they are now set no clip length either
        assert "clip_seconds" not in prepare_node(compose([f"profile={profile}"]), "web", "train").config


def test_smoke_web_prepare_asks_for_short_clips(compose):
    cfg = compose(["profile=smoke"])
    web, source = prepare_node(cfg, "web", "train"), prepare_node(cfg, "nuscenes_boston", "train")
    assert web.config["clip_seconds"] == cfg["profile"]["web_clip_seconds"] == 5.0
    assert "clip_seconds" not in source.config  # only the web set has clips
    args = prepare_args(web.config, out="unused")
    assert args.clip_seconds == 5.0 and args.hours == cfg["profile"]["web_hours"]


def test_clip_seconds_keeps_every_other_draw_of_a_clip():
    laptop = WebSpec(10.0, 170.0, image_size=(128, 72))
    # the laptop set's first clips, as drawn before the knob existed
    assert [round(look.seconds, 3) for look in laptop.looks[:4]] == [22.91, 22.204, 21.014, 23.742]
    short = replace(laptop, clip_seconds=5.0)
    assert short.split.scene_seconds == 5.0 and laptop.split.scene_seconds is None
    for clip in range(4):
        assert draw_look(short.split, clip) == replace(draw_look(laptop.split, clip), seconds=5.0)
    assert len(WebSpec(1.0, 10.0, clip_seconds=5.0).looks) == 2  # the smoke hour: two 5 s clips
    with pytest.raises(SelfdError, match="clip_seconds must be > 0"):
        _ = WebSpec(clip_seconds=0.0).looks


def test_short_clips_render_and_an_unset_knob_is_not_recorded(tmp_path):
    spec = WebSpec(hours=1.0, seconds_per_hour=3.0, video_fps=2.0, image_size=(32, 16), clip_seconds=1.5)
    folder = write_web_videos(tmp_path / "v", spec)
    done = json.loads((folder / "videos.json").read_text())
    assert done["spec"]["clip_seconds"] == 1.5 and len(done["videos"]) == 2
    truth = np.load(folder / f"{done['videos'][0]}.truth.npz")
    assert len(truth["t"]) == 3  # 1.5 s at 2 fps
    assert "clip_seconds" not in replace(spec, clip_seconds=None).record  # older folders still match
