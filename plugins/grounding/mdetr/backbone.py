"""Image backbones: a small from-scratch CNN (the shipped size) and the published ResNets.

``TinyBackbone``: four stride-2 stages (conv3×3-BN-ReLU ×2 each, the first strided), stride
16 overall, trained from scratch. ``ResNetBackbone``: torchvision-layout ResNet (``conv1``,
``bn1``, ``layer1..4`` of bottleneck / basic blocks) with frozen batch norm, the last (stride
32) map only — the names MDETR checkpoints use under ``backbone.0.body.``. No torchvision
dependency: the blocks are written here.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from cell.plugins.grounding.mdetr.config import MdetrModelConfig


def _cbr(cin: int, cout: int, stride: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class TinyBackbone(nn.Module):
    """From-scratch CNN, stride 16; ``num_channels`` = last stage width."""

    def __init__(self, channels: tuple[int, ...]) -> None:
        super().__init__()
        stages = []
        cin = 3
        for c in channels:
            stages.append(nn.Sequential(_cbr(cin, c, 2), _cbr(c, c, 1)))
            cin = c
        self.body = nn.Sequential(*stages)
        self.num_channels = cin
        self.stride = 2 ** len(channels)

    def forward(self, x: Tensor) -> Tensor:
        """B×3×H×W normalised image → B×C×H/16×W/16."""
        return self.body(x)


class FrozenBatchNorm2d(nn.Module):
    """Batch norm with fixed statistics and affine parameters (buffers, as in DETR)."""

    def __init__(self, n: int) -> None:
        super().__init__()
        self.register_buffer("weight", torch.ones(n))
        self.register_buffer("bias", torch.zeros(n))
        self.register_buffer("running_mean", torch.zeros(n))
        self.register_buffer("running_var", torch.ones(n))

    def forward(self, x: Tensor) -> Tensor:
        scale = self.weight * (self.running_var + 1e-5).rsqrt()
        shift = self.bias - self.running_mean * scale
        return x * scale[None, :, None, None] + shift[None, :, None, None]


class Bottleneck(nn.Module):
    """ResNet-50/101 block (torchvision names)."""

    expansion = 4

    def __init__(self, cin: int, width: int, stride: int, downsample: nn.Module | None) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(cin, width, 1, bias=False)
        self.bn1 = FrozenBatchNorm2d(width)
        self.conv2 = nn.Conv2d(width, width, 3, stride, 1, bias=False)
        self.bn2 = FrozenBatchNorm2d(width)
        self.conv3 = nn.Conv2d(width, width * 4, 1, bias=False)
        self.bn3 = FrozenBatchNorm2d(width * 4)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = downsample

    def forward(self, x: Tensor) -> Tensor:
        idt = x if self.downsample is None else self.downsample(x)
        y = self.relu(self.bn1(self.conv1(x)))
        y = self.relu(self.bn2(self.conv2(y)))
        return self.relu(self.bn3(self.conv3(y)) + idt)


class BasicBlock(nn.Module):
    """ResNet-18/34 block (torchvision names)."""

    expansion = 1

    def __init__(self, cin: int, width: int, stride: int, downsample: nn.Module | None) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(cin, width, 3, stride, 1, bias=False)
        self.bn1 = FrozenBatchNorm2d(width)
        self.conv2 = nn.Conv2d(width, width, 3, 1, 1, bias=False)
        self.bn2 = FrozenBatchNorm2d(width)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = downsample

    def forward(self, x: Tensor) -> Tensor:
        idt = x if self.downsample is None else self.downsample(x)
        y = self.relu(self.bn1(self.conv1(x)))
        return self.relu(self.bn2(self.conv2(y)) + idt)


_RESNETS: dict[str, tuple[type[BasicBlock | Bottleneck], tuple[int, int, int, int]]] = {
    "resnet18": (BasicBlock, (2, 2, 2, 2)),
    "resnet34": (BasicBlock, (3, 4, 6, 3)),
    "resnet50": (Bottleneck, (3, 4, 6, 3)),
    "resnet101": (Bottleneck, (3, 4, 23, 3)),
}


class ResNetBackbone(nn.Module):
    """ResNet trunk with frozen BN; returns the stride-32 map."""

    def __init__(self, name: str) -> None:
        super().__init__()
        block, counts = _RESNETS[name]
        self.conv1 = nn.Conv2d(3, 64, 7, 2, 3, bias=False)
        self.bn1 = FrozenBatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        cin = 64
        for i, (n, width) in enumerate(zip(counts, (64, 128, 256, 512))):
            layers = []
            for j in range(n):
                stride = 2 if (j == 0 and i > 0) else 1
                down = None
                if j == 0 and (stride != 1 or cin != width * block.expansion):
                    down = nn.Sequential(nn.Conv2d(cin, width * block.expansion, 1, stride, bias=False),
                                         FrozenBatchNorm2d(width * block.expansion))
                layers.append(block(cin, width, stride, down))
                cin = width * block.expansion
            setattr(self, f"layer{i + 1}", nn.Sequential(*layers))
        self.num_channels = cin
        self.stride = 32

    def forward(self, x: Tensor) -> Tensor:
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        return self.layer4(self.layer3(self.layer2(self.layer1(x))))


def build_backbone(cfg: MdetrModelConfig) -> nn.Module:
    """The backbone named by ``cfg.backbone``."""
    if cfg.backbone == "tiny":
        return TinyBackbone(tuple(cfg.backbone_channels))
    return ResNetBackbone(cfg.backbone)
