"""An eWaSR-style water segmentation network: a ResNet-18 encoder and a light decoder.

The encoder has torchvision's ResNet-18 layout (`conv1`, `bn1`, `layer1` ... `layer4`, blocks
with `conv1`/`bn1`/`conv2`/`bn2`/`downsample`), so a state dict of torchvision's model loads
into it at width 1; here it is trained from scratch (nothing is downloaded), and `width`
scales every channel count so that the shipped model stays a few megabytes. The decoder
merges the encoder's four scales top-down through 1x1 lateral convolutions (skip
connections), then predicts water vs non-water at a quarter of the resolution and upsamples.
The input is RGB in [0, 1]; ImageNet normalisation happens inside, so ONNX callers need not.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn

__all__ = ["CLASSES", "ModelConfig", "WaterSegNet"]

CLASSES = ("non-water", "water")
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


@dataclass(frozen=True)
class ModelConfig:
    width: float = 0.25  # channels relative to ResNet-18's (64, 128, 256, 512)
    decoder_channels: int = 32
    classes: int = len(CLASSES)

    def as_dict(self) -> dict[str, float | int]:
        return asdict(self)


class BasicBlock(nn.Module):
    def __init__(self, cin: int, cout: int, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(cout)
        self.relu = nn.ReLU(inplace=True)
        self.downsample: nn.Module | None = None
        if stride != 1 or cin != cout:
            self.downsample = nn.Sequential(
                nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout)
            )

    def forward(self, x: Tensor) -> Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out: Tensor = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        result: Tensor = self.relu(out + identity)
        return result


def _layer(cin: int, cout: int, stride: int) -> nn.Sequential:
    return nn.Sequential(BasicBlock(cin, cout, stride), BasicBlock(cout, cout))


class WaterSegNet(nn.Module):
    def __init__(self, config: ModelConfig | None = None) -> None:
        super().__init__()
        self.config = config or ModelConfig()
        c = [max(8, round(w * self.config.width)) for w in (64, 128, 256, 512)]
        d = self.config.decoder_channels
        self.conv1 = nn.Conv2d(3, c[0], 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(c[0])
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        self.layer1 = _layer(c[0], c[0], 1)
        self.layer2 = _layer(c[0], c[1], 2)
        self.layer3 = _layer(c[1], c[2], 2)
        self.layer4 = _layer(c[2], c[3], 2)
        self.lateral = nn.ModuleList(nn.Conv2d(ci, d, 1) for ci in c)
        self.head = nn.Sequential(
            nn.Conv2d(d, d, 3, 1, 1, bias=False),
            nn.BatchNorm2d(d),
            nn.ReLU(inplace=True),
            nn.Conv2d(d, self.config.classes, 1),
        )
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1))
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")

    def forward(self, image: Tensor) -> Tensor:
        """Logits (N, classes, H, W) for RGB images (N, 3, H, W) in [0, 1]."""
        size = image.shape[-2:]
        x = (image - self.get_buffer("mean")) / self.get_buffer("std")
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        f1 = self.layer1(x)
        f2 = self.layer2(f1)
        f3 = self.layer3(f2)
        f4 = self.layer4(f3)
        top = self.lateral[3](f4)
        for lateral, skip in zip(
            (self.lateral[2], self.lateral[1], self.lateral[0]), (f3, f2, f1), strict=True
        ):
            top = lateral(skip) + F.interpolate(
                top, size=skip.shape[-2:], mode="bilinear", align_corners=False
            )
        logits = self.head(top)
        return F.interpolate(logits, size=size, mode="bilinear", align_corners=False)
