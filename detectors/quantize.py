"""Post-training static quantization of a trained FireNet to qint8 (torch eager, x86 backend).

Flow: eval -> fuse conv+bn -> attach the x86 qconfig -> prepare (observers) -> run calibration frames
-> convert. ``quantized_skeleton`` repeats the same steps without calibration to get a network whose
state dict a saved quantized checkpoint fills: scales and zero points are part of that state dict.
"""

from __future__ import annotations

import copy
import warnings
from typing import Iterable

import torch
from torch.ao.quantization import convert, fuse_modules, get_default_qconfig, prepare

from .model import FireNet

BACKEND = "x86"


def _prepared(model: FireNet) -> FireNet:
    torch.backends.quantized.engine = BACKEND
    m = copy.deepcopy(model).eval()
    fuse_modules(m, m.fuse_names(), inplace=True)
    m.qconfig = get_default_qconfig(BACKEND)
    with warnings.catch_warnings():
        # The eager flow warns that it is deprecated in favour of torchao's PT2E; it still is the one
        # that ships with torch 2.13 and needs no extra package.
        warnings.simplefilter("ignore")
        prepare(m, inplace=True)
    return m


def _converted(m: FireNet) -> FireNet:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        convert(m, inplace=True)
    return m.eval()


def quantize(model: FireNet, calibration: Iterable[torch.Tensor]) -> FireNet:
    """A qint8 copy of ``model`` calibrated on normalised frame batches (N, 3, H, W)."""
    m = _prepared(model)
    with torch.no_grad():
        for batch in calibration:
            m(batch)
    return _converted(m)


def quantized_skeleton(model: FireNet) -> FireNet:
    """The quantized network's structure, for loading a saved quantized state dict into."""
    return _converted(_prepared(model))
