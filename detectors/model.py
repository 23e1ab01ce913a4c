"""The wildfire CNN of the paper's CV table: 11 convolutional + 2 fully connected layers, LeakyReLU.

One architecture serves both detectors. The Full model runs it in float32; the Quantized one is the same
trained network after eager post-training static quantization to qint8 (``quantize.py``). The layers
are laid out so that eager fusion and quantization apply without rewriting: every conv is a
``ConvBlock`` (conv, batch norm, LeakyReLU) whose conv and bn fuse, the input passes a ``QuantStub`` and
the logit a ``DeQuantStub``, and the one place two tensors meet (the pooled features) goes through a
``FloatFunctional`` so that its quantized twin has its own scale.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn
from torch.ao.nn.quantized import FloatFunctional
from torch.ao.quantization import DeQuantStub, QuantStub

LEAKY_SLOPE = 0.1


@dataclass(frozen=True)
class ModelSpec:
    """What a checkpoint needs to rebuild its network: input size, widths, strides, head, normalisation.

    ``widths`` and ``strides`` have one entry per convolution. ``mean``/``std`` are per BGR channel on
    the 0..1 scale and are applied before the ``QuantStub`` so that the int8 input range is centred.
    """
    input_height: int = 90
    input_width: int = 160
    widths: tuple[int, ...] = (32, 32, 64, 64, 64, 64, 128, 128, 128, 128, 128)
    strides: tuple[int, ...] = (2, 1, 2, 1, 2, 1, 2, 1, 2, 1, 1)
    hidden: int = 64
    mean: tuple[float, float, float] = (0.45, 0.45, 0.45)
    std: tuple[float, float, float] = (0.25, 0.25, 0.25)

    def __post_init__(self):
        if len(self.widths) != len(self.strides):
            raise ValueError(f"{len(self.widths)} widths but {len(self.strides)} strides")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "ModelSpec":
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


class ConvBlock(nn.Sequential):
    def __init__(self, c_in: int, c_out: int, stride: int):
        super().__init__()
        self.conv = nn.Conv2d(c_in, c_out, 3, stride=stride, padding=1, bias=False)
        self.bn = nn.BatchNorm2d(c_out)
        self.act = nn.LeakyReLU(LEAKY_SLOPE)


class FireNet(nn.Module):
    """Frames (N, 3, H, W), normalised, -> fire logits (N,). Apply a sigmoid for probabilities."""

    def __init__(self, spec: ModelSpec = ModelSpec()):
        super().__init__()
        self.spec = spec
        self.quant = QuantStub()
        blocks, c_in = [], 3
        for c_out, stride in zip(spec.widths, spec.strides):
            blocks.append(ConvBlock(c_in, c_out, stride))
            c_in = c_out
        self.features = nn.Sequential(*blocks)
        # Average pooling says how much of the view burns, max pooling whether any small patch does:
        # a fire 250 m away covers a few cells of the last feature map and would vanish in a mean alone.
        # Fixed-window pools rather than adaptive ones: int8 has no adaptive max pool kernel, and the
        # input size is fixed by the spec, so the last map's size is known here.
        h, w = spec.input_height, spec.input_width
        for stride in spec.strides:
            h, w = -(-h // stride), -(-w // stride)
        self.avg = nn.AvgPool2d((h, w))
        self.max = nn.MaxPool2d((h, w))
        self.cat = FloatFunctional()
        self.fc1 = nn.Linear(2 * c_in, spec.hidden)
        self.fc1_act = nn.LeakyReLU(LEAKY_SLOPE)
        self.fc2 = nn.Linear(spec.hidden, 1)
        self.dequant = DeQuantStub()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.features(self.quant(x))
        x = self.cat.cat([self.avg(x), self.max(x)], dim=1).flatten(1)
        x = self.fc2(self.fc1_act(self.fc1(x)))
        return self.dequant(x).squeeze(1)

    def fuse_names(self) -> list[list[str]]:
        """Module groups that eager ``fuse_modules`` merges: conv+bn (LeakyReLU has no fused int8 kernel)."""
        return [[f"features.{i}.conv", f"features.{i}.bn"] for i in range(len(self.features))]


def count_params(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def count_flops(model: nn.Module, spec: ModelSpec) -> int:
    """FLOPs of one frame through the float network, as torch's FlopCounterMode counts them.

    FlopCounterMode knows aten convolutions and matmuls but not the quantized kernels, so the int8
    model's count is taken on the float graph it was converted from: the same multiply-adds, in int8.
    """
    from torch.utils.flop_counter import FlopCounterMode

    was_training = model.training
    model.eval()
    x = torch.zeros(1, 3, spec.input_height, spec.input_width)
    with torch.no_grad(), FlopCounterMode(display=False) as counter:
        model(x)
    model.train(was_training)
    return int(counter.get_total_flops())


__all__ = ["ModelSpec", "FireNet", "ConvBlock", "count_params", "count_flops", "LEAKY_SLOPE"]
