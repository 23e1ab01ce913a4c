"""The detector the agents and the RC call: frames in, one fire probability per frame out."""

from __future__ import annotations

import functools
import warnings
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np
import torch

from .model import FireNet, ModelSpec, count_flops, count_params
from .quantize import BACKEND, quantized_skeleton

KINDS = ("full", "quantized")
WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"


def stable_confidence_score(confidences: Sequence[float] | np.ndarray) -> float:
    """The paper's Stable Confidence Score of one sensing window: max(0, mean - std).

    The standard deviation is the population one (ddof=0): the window is the whole set of frames the
    robot saw, not a sample of a larger one. An empty window has no evidence and scores 0.
    """
    c = np.asarray(confidences, dtype=np.float64).ravel()
    if c.size == 0:
        return 0.0
    if not np.all(np.isfinite(c)):
        raise ValueError("confidences must be finite")
    return float(max(0.0, c.mean() - c.std()))


def _as_bgr(frame, index: int) -> np.ndarray:
    a = np.asarray(frame)
    if a.dtype != np.uint8:
        raise ValueError(f"frame {index}: expected uint8 pixels, got {a.dtype}")
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if a.ndim == 2:
        # A single-channel frame is a grey image: give it three equal channels, as a grey BGR frame has.
        a = np.repeat(a[:, :, None], 3, axis=2)
    if a.ndim != 3 or a.shape[2] != 3:
        raise ValueError(f"frame {index}: expected an HxWx3 BGR frame, got shape {a.shape}")
    if a.shape[0] < 1 or a.shape[1] < 1:
        raise ValueError(f"frame {index}: empty frame of shape {a.shape}")
    return a


def preprocess(frames, spec: ModelSpec) -> torch.Tensor:
    """A batch of BGR uint8 frames of any sizes -> the normalised (N, 3, H, W) float tensor the net takes."""
    if isinstance(frames, np.ndarray):
        if frames.ndim == 3 and frames.dtype == np.uint8 and frames.shape[-1] == 3:
            raise ValueError(f"got one frame of shape {frames.shape}; predict() takes a batch: pass [frame]")
        if frames.ndim not in (3, 4):
            raise ValueError(f"expected a batch of frames (N, H, W, 3), got an array of shape {frames.shape}")
    frames = list(frames)
    if not frames:
        raise ValueError("empty batch: predict() needs at least one frame")
    size = (spec.input_width, spec.input_height)
    out = np.empty((len(frames), spec.input_height, spec.input_width, 3), dtype=np.uint8)
    for i, f in enumerate(frames):
        a = _as_bgr(f, i)
        if a.shape[:2] == (spec.input_height, spec.input_width):
            out[i] = a
        else:
            shrink = a.shape[0] * a.shape[1] > spec.input_height * spec.input_width
            out[i] = cv2.resize(a, size, interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
    return to_tensor(out, spec)


def to_tensor(images: np.ndarray, spec: ModelSpec) -> torch.Tensor:
    """(N, H, W, 3) uint8 BGR at the input size -> normalised (N, 3, H, W) float32."""
    x = torch.from_numpy(np.ascontiguousarray(images)).permute(0, 3, 1, 2).float().div_(255.0)
    mean = torch.tensor(spec.mean).view(1, 3, 1, 1)
    std = torch.tensor(spec.std).view(1, 3, 1, 1)
    return (x - mean) / std


class Detector:
    """One trained CNN, Full (float32) or Quantized (qint8). ``predict`` is thread-compatible, not
    thread-safe: give each thread its own detector."""

    def __init__(self, kind: str, net: torch.nn.Module, spec: ModelSpec, float_net: FireNet, meta: dict):
        self.kind, self.net, self.spec, self.meta = kind, net.eval(), spec, meta
        self.params = count_params(float_net)
        self._float_net = float_net

    @functools.cached_property
    def flops_per_frame(self) -> int:
        # Counted when asked, not at load: FlopCounterMode pulls in torch._dynamo, over a second of
        # start-up for every agent and RC that only needs the predictions.
        return count_flops(self._float_net, self.spec)

    @property
    def gflops(self) -> float:
        return self.flops_per_frame / 1e9

    def predict(self, frames) -> np.ndarray:
        """Fire probability in [0, 1] per frame, for a batch (list or (N, H, W, 3) array) of uint8 BGR
        frames of any size. The whole batch (a 33-frame sensing window) goes through the net at once."""
        x = preprocess(frames, self.spec)
        with torch.inference_mode():
            return torch.sigmoid(self.net(x)).numpy().astype(np.float64)

    def __repr__(self) -> str:
        return (f"Detector({self.kind!r}, input {self.spec.input_width}x{self.spec.input_height}, "
                f"{self.params} params, {self.gflops:.3f} GFLOPs/frame)")


def weights_path(kind: str, weights_dir: str | Path | None = None) -> Path:
    if kind not in KINDS:
        raise ValueError(f"unknown detector kind {kind!r}: expected one of {', '.join(KINDS)}")
    return Path(weights_dir or WEIGHTS_DIR) / f"{kind}.pt"


# Detectors loaded ahead by a process that forks roles (launcher/stack.py): each forked role's first
# load() of that file takes one, so the role does not pay for it; a later load() reads the file again,
# so no two users in one process ever share a model.
_preloaded: dict[tuple[str, str], Detector] = {}


def preload(kinds=KINDS, weights_dir: str | Path | None = None) -> None:
    """Load ``kinds`` now for the first ``load()`` of each in this process or its forked children."""
    for kind in kinds:
        if weights_path(kind, weights_dir).is_file():
            _preloaded[(kind, str(weights_path(kind, weights_dir)))] = load(kind, weights_dir)


def load(kind: str = "full", weights_dir: str | Path | None = None) -> Detector:
    """The trained detector ``kind`` ("full" or "quantized") from ``weights_dir`` (default: the weights
    shipped in the package). Reads local files only."""
    path = weights_path(kind, weights_dir)
    ready = _preloaded.pop((kind, str(path)), None)
    if ready is not None:
        return ready
    if not path.is_file():
        raise FileNotFoundError(f"no {kind} weights at {path}: train them with `d3arc detector train`")
    with warnings.catch_warnings():
        # torch 2.13 warns on every quantized tensor it rebuilds (qint8 is deprecated in favour of
        # torchao) and on the TypedStorage path it takes to do so: nothing a caller can act on.
        warnings.simplefilter("ignore", UserWarning)
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    spec = ModelSpec.from_dict(ckpt["spec"])
    float_net = FireNet(spec)
    if kind == "full":
        float_net.load_state_dict(ckpt["state_dict"])
        net = float_net
    else:
        torch.backends.quantized.engine = BACKEND
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            net = quantized_skeleton(float_net)
            net.load_state_dict(ckpt["state_dict"])
    return Detector(kind, net, spec, float_net, ckpt.get("meta", {}))
