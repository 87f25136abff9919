"""Planner models (LBC image model + CIL / single / multi-branch BEV heads) and the loss."""
from __future__ import annotations

import numpy as np
import pytest
import torch
import torchvision

from selfd.core.camera import Camera
from selfd.data.schema import DT
from selfd.errors import SelfdError
from selfd.models import PlannerConfig, build_planner
from selfd.models.heads import GroundCamera, spatial_softmax
from selfd.train.losses import LossConfig, planner_loss, quality_target

W, H = 64, 32


pytestmark = pytest.mark.usefixtures("one_thread")


def small(kind="bev_multi", **kw) -> PlannerConfig:
    kw = {"camera": Camera(W, H) if kind == "cil" else None, "backbone": "resnet18", **kw}
    return PlannerConfig(kind=kind, image_size=(W, H), **{"hidden": 32, **kw})


def inputs(b=4, seed=0):
    g = torch.Generator().manual_seed(seed)
    image = torch.randint(0, 256, (b, 3, H, W), generator=g, dtype=torch.uint8)
    return image, torch.rand(b, generator=g) * 10, torch.arange(b) % 3


def planner(cfg, seed=0):
    torch.manual_seed(seed)
    return build_planner(cfg).eval()


def test_spatial_softmax_one_hot_returns_that_pixel():
    logits = torch.zeros(1, 2, H, W)
    logits[0, 0, 7, 21] = logits[0, 1, 0, W - 1] = 1e4
    assert torch.equal(spatial_softmax(logits, (W, H))[0], torch.tensor([[21.0, 7.0], [W - 1.0, 0.0]]))
    coarse = torch.zeros(1, 1, H // 4, W // 4)
    coarse[0, 0, 2, 3] = 1e4  # a stride-4 cell stands for its patch centre
    assert torch.allclose(spatial_softmax(coarse, (W, H))[0, 0], torch.tensor([3 * 4 + 1.5, 2 * 4 + 1.5]))


@pytest.mark.parametrize("kind", ["cil", "bev_single", "bev_multi"])
def test_branch_selection_returns_the_commanded_branch(kind):
    out = planner(small(kind))(*inputs(6))
    command = inputs(6)[2]
    assert out["all_waypoints"].shape == (6, 3, 5, 2) and out["image_points"].shape == (6, 3, 5, 2)
    assert torch.equal(out["all_waypoints"][torch.arange(6), command], out["waypoints"])
    assert not torch.allclose(out["all_waypoints"][:, 0], out["all_waypoints"][:, 2])


def test_ground_camera_inverts_the_pinhole_camera():
    cam = Camera(W, H, fov_deg=80, mount_height=1.7, pitch_deg=8, lateral_offset=0.4)
    xy = np.stack(np.meshgrid(np.linspace(6, 50, 7), np.linspace(-8, 8, 5)), -1).reshape(-1, 2)
    uv, depth = cam.project(np.concatenate([xy, np.zeros((len(xy), 1))], -1))
    inside = (depth > 0) & (uv[:, 0] >= 0) & (uv[:, 0] <= W - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= H - 1)
    assert inside.sum() > 10
    torch_cam = GroundCamera(cam)
    uv_t = torch.tensor(uv[inside], dtype=torch.float32)
    assert np.allclose(torch_cam.pixel_to_ground(uv_t).numpy(), xy[inside], atol=2e-3 * 50)
    assert np.allclose(torch_cam.ground_to_pixel(torch.tensor(xy[inside])).numpy(), uv[inside], atol=1e-3)
    sky = torch_cam.pixel_to_ground(torch.tensor([[W / 2, 0.0]]))  # above the horizon
    assert torch.isfinite(sky).all() and (sky - torch_cam.position[:2]).norm() == pytest.approx(60.0)


def test_cil_plans_are_the_camera_projection_of_its_image_points():
    cfg = small("cil")
    out = planner(cfg)(*inputs())
    expected = cfg.camera.pixel_to_ground(out["image_points"].detach().double().numpy())
    assert np.allclose(out["all_waypoints"].detach().numpy(), expected, atol=1e-2)


def test_cil_loss_is_image_plane_with_its_own_fixed_camera():
    """Image points where the ground truth appears in the images (true camera) cost an
    image-plane loss under CIL's assumed camera and land off the ground truth in the BEV."""
    net = planner(small("cil", camera=Camera(W, H, pitch_deg=9)))
    true_cam, assumed = GroundCamera(Camera(W, H, pitch_deg=5)), net.camera
    t = DT * torch.arange(1, 6)
    gt = torch.stack([8 + 4 * t, 0.5 * t], -1)[None]
    batch = {"waypoints": gt, "command": torch.tensor([1]), "labelled": torch.tensor([True])}
    for cam, l1_is_zero in ((assumed, True), (true_cam, False)):
        points = cam.ground_to_pixel(gt)
        out = {"image_points": points[:, None].expand(1, 3, 5, 2), "quality_logit": torch.zeros(1),
               "waypoints": net.camera.pixel_to_ground(points)}
        _, stats = planner_loss(net, out, batch, LossConfig())
        ade = (out["waypoints"] - gt).norm(dim=-1).mean().item()
        assert (stats["plan_l1"] < 1e-6) == l1_is_zero and (ade < 1e-3) == l1_is_zero
        assert l1_is_zero or ade > 1.0


def test_the_image_point_loss_grounds_a_bev_planners_points_in_its_camera():
    """lambda_points adds CIL's image-plane L1 to a bev planner's BEV loss; it needs a camera."""
    cam = Camera(W, H, pitch_deg=5)
    net = planner(small("bev_multi", camera=cam))
    t = DT * torch.arange(1, 6)
    gt = torch.stack([8 + 4 * t, 0.5 * t], -1)[None]
    batch = {"waypoints": gt, "command": torch.tensor([1]), "labelled": torch.tensor([True])}
    on = net.camera.ground_to_pixel(gt)
    for points, expected in ((on, 0.0), (on + 6.4, 6.4 / W)):
        out = {"image_points": points[:, None].expand(1, 3, 5, 2), "quality_logit": torch.zeros(1), "waypoints": gt}
        _, plain = planner_loss(net, out, batch, LossConfig())
        _, stats = planner_loss(net, out, batch, LossConfig(lambda_points=20.0))
        assert plain["plan_l1"] < 1e-6 and stats["plan_l1"].item() == pytest.approx(20.0 * expected, abs=1e-4)
    with pytest.raises(SelfdError, match="camera"):
        planner_loss(planner(small("bev_multi")), out, batch, LossConfig(lambda_points=1.0))


def test_query_equals_separate_forward_calls():
    net = planner(small())
    image, _, _ = inputs(3)
    speeds = torch.tensor([[0.0, 4.0, 9.0, 2.0]]).repeat(3, 1) + torch.arange(3.0)[:, None]
    commands = torch.tensor([[0, 1, 2, 1], [2, 2, 0, 1], [1, 0, 0, 2]])
    waypoints, quality = net.query(image, speeds, commands)
    assert waypoints.shape == (3, 4, 5, 2) and quality.shape == (3, 4)
    with torch.no_grad():
        for j in range(4):
            out = net(image, speeds[:, j], commands[:, j])
            assert torch.allclose(waypoints[:, j], out["waypoints"], atol=1e-5)
            assert torch.allclose(quality[:, j], torch.sigmoid(out["quality_logit"]), atol=1e-5)


@pytest.mark.parametrize("switch", ["use_speed", "use_command"])
def test_switched_off_inputs_do_not_change_the_output(switch):
    image, speed, command = inputs()
    other = (speed + 5, command) if switch == "use_speed" else (speed, (command + 1) % 3)
    with torch.no_grad():
        on = planner(small())
        assert not torch.allclose(on(image, speed, command)["waypoints"], on(image, *other)["waypoints"])
        off = planner(small(**{switch: False}))
        a, b = off(image, speed, command), off(image, *other)
    for key in ("waypoints", "quality_logit", "all_waypoints"):
        assert torch.equal(a[key], b[key])


def test_pretrained_weights_load_from_a_state_dict_file(tmp_path):
    torch.manual_seed(1)
    ref = torchvision.models.resnet18(weights=None)
    torch.save(ref.state_dict(), tmp_path / "r18.pth")
    net = build_planner(small(pretrained=str(tmp_path / "r18.pth")))
    assert torch.equal(net.backbone.layer4[1].conv2.weight, ref.layer4[1].conv2.weight)
    torch.save(torchvision.models.resnet34(weights=None).state_dict(), tmp_path / "r34.pth")
    (tmp_path / "junk.pth").write_bytes(b"not a checkpoint")
    for name in ("r34.pth", "missing.pth", "junk.pth"):
        with pytest.raises(SelfdError, match=name):
            build_planner(small(pretrained=str(tmp_path / name)))


def test_bad_configs_and_wrong_image_size_raise():
    image, speed, command = inputs(2)
    with pytest.raises(SelfdError, match="32 x 64"):
        planner(small())(torch.cat([image, image], 2), speed, command)
    for cfg in (small(kind="lbc"), small(backbone="resnet101"), small("cil", camera=None),
                small("cil", camera=Camera(2 * W, H))):
        with pytest.raises(SelfdError):
            build_planner(cfg)


def test_quality_target_and_labelled_rows():
    gt = torch.rand(2, 5, 2) * 10
    assert quality_target(gt.clone(), gt, 1.0).tolist() == [1.0, 1.0]
    assert quality_target(gt + 3.0, gt, 1.0).tolist() == [0.0, 0.0]
    net = planner(small()).train()
    image, speed, command = inputs()
    out = net(image, speed, command)
    labelled = torch.tensor([True, False, True, False])
    batch = {"waypoints": torch.rand(4, 5, 2), "command": command, "labelled": labelled}
    loss, stats = planner_loss(net, out, batch, LossConfig())
    batch["waypoints"][1] = float("nan")  # unlabelled rows are ignored entirely
    assert planner_loss(net, out, batch, LossConfig())[1] == stats
    none = planner_loss(net, out, {**batch, "labelled": torch.zeros(4, dtype=torch.bool)}, LossConfig())[0]
    assert none.item() == 0.0
    none.backward()


def cue_samples(n: int):
    """Waypoints set by speed (x), command (curvature) and a bright bar's position (offset)."""
    g = torch.Generator().manual_seed(0)
    command, speed = torch.arange(n) % 3, torch.rand(n, generator=g) * 8 + 1
    cue = torch.randint(0, 4, (n,), generator=g)
    image = torch.full((n, 3, H, W), 60, dtype=torch.uint8)
    for i, c in enumerate(cue.tolist()):
        image[i, :, :, 8 + 14 * c: 14 + 14 * c] = 230
    x = speed[:, None] * DT * torch.arange(1, 6)
    y = (1 - command[:, None]) * 0.25 * x ** 2 / x[:, -1:] + (cue[:, None] - 1.5) * 0.5
    return image, speed, command, torch.stack([x, y], -1)


@pytest.mark.slow  # ~50 s of training; test_train covers the loop at smoke
def test_small_planner_overfits_structured_samples(n=32):
    """~60 Adam steps on one core (about 20 s): the whole pipeline can learn."""
    torch.manual_seed(0)
    image, speed, command, waypoints = cue_samples(n)
    net = build_planner(small(dropout=0.0, hidden=64))
    batch = {"waypoints": waypoints, "command": command, "labelled": torch.ones(n, dtype=torch.bool)}
    opt = torch.optim.Adam(net.parameters(), 3e-3)
    ade = float("inf")
    for step in range(150):
        net.train()
        loss, _ = planner_loss(net, net(image, speed, command), batch, LossConfig())
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step % 10 == 9:
            with torch.no_grad():
                ade = (net.eval()(image, speed, command)["waypoints"] - waypoints).norm(dim=-1).mean().item()
            if ade < 0.3:
                break
    assert ade < 0.3
