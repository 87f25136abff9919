"""ResNet image encoder (torchvision) truncated to stride 32, as in LBC's image model.

Weights are never downloaded: the network is built with `weights=None` and, when asked,
ImageNet weights are read from a user-given state_dict file (as torchvision saves them).
`resnet18_w16` / `resnet18_w32` are ResNet-18 with base width 16 / 32 instead of 64 (1/16 and
1/4 of its FLOPs): the CPU profiles' backbones, sized by the learning curve
(docs/ARCHITECTURE.md, "Profiles"); they have no ImageNet weights.
"""
from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from selfd.errors import SelfdError


class NarrowResNet18(nn.Module):
    """ResNet-18's layout (stem, 4 stages of 2 BasicBlocks, stride 32) at base width `width`,
    with torchvision's module names, so Backbone takes it like a torchvision ResNet."""

    def __init__(self, width: int):
        from torchvision.models.resnet import BasicBlock  # torchvision loads when a model is built
        super().__init__()
        self.conv1 = nn.Conv2d(3, width, 7, 2, 3, bias=False)
        self.bn1, self.relu, self.maxpool = nn.BatchNorm2d(width), nn.ReLU(inplace=True), nn.MaxPool2d(3, 2, 1)
        c = width
        for i in range(4):
            out, stride = width * 2 ** i, 1 if i == 0 else 2
            down = None if stride == 1 else nn.Sequential(nn.Conv2d(c, out, 1, stride, bias=False),
                                                           nn.BatchNorm2d(out))
            setattr(self, f"layer{i + 1}", nn.Sequential(BasicBlock(c, out, stride, down), BasicBlock(out, out)))
            c = out
        self.fc = nn.Linear(c, 1000)  # only its in_features is read (the feature width)
        for m in self.modules():  # torchvision's ResNet initialisation
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")


def _narrow(width: int):
    return lambda weights=None: NarrowResNet18(width)


def _torchvision(name: str):
    def build(weights=None):
        import torchvision.models  # ~1.7 s of imports: only a command that builds a model pays them
        return getattr(torchvision.models, name)(weights=weights)
    return build


BACKBONES = {"resnet18": _torchvision("resnet18"), "resnet34": _torchvision("resnet34"),
             "resnet50": _torchvision("resnet50"),
             "resnet18_w16": _narrow(16), "resnet18_w32": _narrow(32)}
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


class Backbone(nn.Module):
    """uint8 (or 0-255 float) RGB images B x 3 x H x W -> features B x C x H/32 x W/32.

    Keeps torchvision's module names (conv1, bn1, layer1..4) so ImageNet state_dicts load
    unchanged; avgpool and fc are dropped.
    """

    def __init__(self, name: str, image_size: tuple[int, int], pretrained: str | None = None):
        super().__init__()
        if name not in BACKBONES:
            raise SelfdError(f"unknown backbone {name!r}; expected one of {sorted(BACKBONES)}")
        net = BACKBONES[name](weights=None)
        self.conv1, self.bn1, self.relu, self.maxpool = net.conv1, net.bn1, net.relu, net.maxpool
        self.layer1, self.layer2, self.layer3, self.layer4 = net.layer1, net.layer2, net.layer3, net.layer4
        self.out_channels = net.fc.in_features
        self.image_size = tuple(image_size)  # (W, H)
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1) * 255, persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1) * 255, persistent=False)
        if pretrained is not None:
            load_imagenet_weights(self, name, pretrained)

    def check_image(self, image: torch.Tensor) -> None:
        w, h = self.image_size
        if image.dim() != 4 or image.shape[1] != 3 or tuple(image.shape[2:]) != (h, w):
            raise SelfdError(f"planner expects images B x 3 x {h} x {w} (image_size {w}x{h}), "
                             f"got {tuple(image.shape)}")

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        self.check_image(image)
        x = (image.float() - self.mean) / self.std
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        return self.layer4(self.layer3(self.layer2(self.layer1(x))))


def load_imagenet_weights(backbone: Backbone, name: str, path: str) -> None:
    """Load a torchvision ResNet state_dict file into `backbone` (fc.* ignored); one-line errors."""
    file = Path(path)
    if not file.is_file():
        raise SelfdError(f"{file}: pretrained weights file not found")
    try:
        state = torch.load(file, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises many kinds on a corrupt file
        raise SelfdError(f"{file}: cannot read pretrained weights ({type(e).__name__})") from None
    if not isinstance(state, dict):
        raise SelfdError(f"{file}: expected a {name} state_dict, got {type(state).__name__}")
    state = {k: v for k, v in state.items() if not k.startswith("fc.")}
    problem = state_dict_mismatch(backbone.state_dict(), state)
    if problem:
        raise SelfdError(f"{file}: not a torchvision {name} state_dict ({problem})")
    backbone.load_state_dict(state, strict=True)


def state_dict_mismatch(own: dict, given: dict) -> str:
    """'' when `given` has exactly `own`'s keys and shapes, else a short description."""
    problems = []
    for what, keys in (("missing", own.keys() - given.keys()), ("unexpected", given.keys() - own.keys())):
        if keys:
            problems.append(f"{len(keys)} {what} keys, e.g. {min(keys)}")
    for key in sorted(own.keys() & given.keys()):
        if not isinstance(given[key], torch.Tensor) or given[key].shape != own[key].shape:
            shape = tuple(getattr(given[key], "shape", ()))
            problems.append(f"{key} has shape {shape}, expected {tuple(own[key].shape)}")
            break
    return "; ".join(problems)
