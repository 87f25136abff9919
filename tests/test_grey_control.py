"""The grey control: the same weights evaluated on mid-grey images, its rows, and the image-use
claims that read it (Tables 2 and 3)."""
from __future__ import annotations

import typing

import numpy as np
import pytest
import torch
from test_blind import write_source
from test_claims import SCENES, _data, _runs, _scene_effect
from test_sweep import SMOKE

from selfd.data.schema import K
from selfd.data.store import Store
from selfd.errors import SelfdError
from selfd.report.claims import CLAIMS, FAILS, HOLDS, UNRESOLVED, Claim, better, judge
from selfd.report.layouts import BY_NAME
from selfd.stages import StageContext
from selfd.stages.evaluate import GREY, score_planner
from selfd.sweep.cells import expand
from selfd.sweep.config import ConfigError

pytestmark = pytest.mark.usefixtures("one_thread")


class Brightness(torch.nn.Module):
    """A planner that drives as far as its image is bright: x = mean pixel / GREY, y = 0."""

    image_size = (32, 32)   # test_blind's store

    def forward(self, image, speed, command):
        x = image.float().mean(dim=(1, 2, 3)) / GREY
        waypoints = torch.stack([x[:, None].expand(-1, K), torch.zeros(len(x), K)], -1)
        return {"waypoints": waypoints, "quality_logit": torch.zeros(len(x))}


def test_grey_images_are_what_the_planner_sees(tmp_path):
    write_source(tmp_path / "store", np.linspace(1, 11, 12), np.arange(12) % 3)
    store, ctx = Store(tmp_path / "store"), StageContext()
    model = Brightness()
    grey = score_planner(model, store, {}, ctx, "grey")[0]["all"]
    real = score_planner(model, store, {}, ctx)[0]["all"]
    dist = np.hypot(store.waypoints[:, :, 0] - 1.0, store.waypoints[:, :, 1])  # on mid-grey it plans x = 1
    assert grey["ade"] == pytest.approx(dist.mean(), abs=1e-5)
    assert abs(real["ade"] - grey["ade"]) > 1e-3   # the random images are not mid-grey
    with pytest.raises(SelfdError, match="image='dark': unknown; known: real, grey"):
        score_planner(model, store, {}, ctx, "dark")


def test_a_grey_row_is_its_rows_weights_on_grey_images():
    cells = {c.row: c for c in expand(["+table=pseudo_labeling", *SMOKE, "rows=[bev_planner,grey_bev_planner]"])}
    real, grey = cells["bev_planner"].plan, cells["grey_bev_planner"].plan
    assert real.nodes["train"].ref == grey.nodes["train"].ref   # trained once, for both
    for target, node in real.metrics.items():
        other = grey.metrics[target]
        assert "image" not in node.config   # the real images: the key it always had
        assert other.config == node.config | {"image": "grey"} and other.inputs == node.inputs
    with pytest.raises(ConfigError, match=r"eval_image='dark': expected one of real, grey \(RootOptions.eval_image\)"):
        expand(["+table=pseudo_labeling", *SMOKE, "rows=[bev_planner]", "eval_image=dark"])
    # the options' choices are the stage's (declared apart so a config check needs no torch)
    from selfd.stages.evaluate import IMAGES
    from selfd.sweep.schema import RootOptions
    assert typing.get_args(typing.get_type_hints(RootOptions)["eval_image"]) == tuple(IMAGES)


def _harsh_gates(waymo_gap: float) -> list:
    """bev_planner and its grey twin on both relit-day twins; grey is worse by 20 % on
    nS-Singapore and by `waymo_gap` on Waymo; a claim that SelfD beats the baseline there."""
    base, rng = _scene_effect(), np.random.default_rng(5)
    cells = {}
    for seed in (0, 1, 2):
        day = {t: base + 0.01 * rng.standard_normal(SCENES) for t in ("nuscenes_singapore_day", "waymo_day")}
        cells[("bev_planner", seed)] = day
        cells[("grey_bev_planner", seed)] = {"nuscenes_singapore_day": 1.2 * day["nuscenes_singapore_day"],
                                             "waymo_day": day["waymo_day"] + waymo_gap}
        cells[("finetuned", seed)] = {"waymo_day": base - 0.3}
    claims = [c for c in CLAIMS if c.table == "harsh" and c.text.startswith("Image-use gate")]
    claims.append(Claim("harsh", "finetuned beats the baseline", better("finetuned", "bev_planner", target="waymo_day")))
    return judge(claims, _data(_runs(cells), BY_NAME["harsh"]))


def test_image_use_gate_says_where_night_has_nothing_to_take():
    gate, claim = _harsh_gates(0.2)
    assert gate.status == HOLDS and claim.status == HOLDS
    gate, claim = _harsh_gates(0.0)                  # Waymo's score owes nothing to the image
    assert gate.status == UNRESOLVED and claim.status == UNRESOLVED
    assert claim.reason.startswith('gate "Image-use gate" unresolved')
    gate, _ = _harsh_gates(-0.2)                     # grey images score better: does not hold
    assert gate.status == FAILS and "Waymo relit day ADE" in gate.evidence
