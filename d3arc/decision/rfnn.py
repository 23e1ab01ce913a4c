"""The forward-looking regression networks (RFNN): one for the robots, one for the RC.

Robot: 11 inputs -> [128, 64, 32] -> 1; RC: 13 inputs -> [128, 64, 64, 32] -> 1; ReLU, dropout 0.1,
output the estimated mutual reward rr_k. The network standardises its raw inputs (the encodings of
``state.py``) with the mean and spread stored beside its weights, so one file is all a strategy needs.

File format (``torch.save`` of a plain dict, loaded with ``weights_only=True``): ``kind`` ("robot" or
"rc"), ``inputs``, ``layers``, ``dropout``, ``state_dict`` (tensors), ``input_mean``/``input_std`` (lists).
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

KINDS = ("robot", "rc")
FILE_NAMES = {"robot": "rfnn-robot.pt", "rc": "rfnn-rc.pt"}
NORMALISER_FILE = "reward-normaliser.json"
# The largest per-mission MAE of each network on the evaluation split: MAE^max of the paper's LFA.
LOOK_FORWARD_FILE = "look-forward.json"
# The shipped networks, trained on the committed warm-up dataset (docs/learning.md); the default
# wherever a strategy loads them, so that d3arc and d3ar run from any working directory.
NETWORKS_DIR = Path(__file__).resolve().parent / "networks"


class NetworkFileError(Exception):
    """A network file a strategy cannot start with (missing, or made for another layout)."""


class MissingNetworkError(NetworkFileError, FileNotFoundError):
    """A strategy that needs a trained network was asked to start without it."""

    def __init__(self, path: Path, strategy: str, kind: str):
        self.path = path
        super().__init__(
            f"strategy {strategy!r} needs the trained {kind} RFNN {path}, which does not exist. Train the "
            f"networks from warm-up data first, or run a strategy that needs none (ch-rbs, h-rbs, random).")


class IncompatibleNetworkError(NetworkFileError, ValueError):
    """A network file whose layout is not the one the scenario configures: never run in its place."""


def _torch():
    import torch  # noqa: PLC0415 - torch costs a second to import; the heuristic strategies never need it
    return torch


def build(inputs: int, layers: Sequence[int], dropout: float):
    """A fresh RFNN module (untrained) with unit input scaling."""
    torch = _torch()
    nn = torch.nn

    class Rfnn(nn.Module):
        def __init__(self):
            super().__init__()
            blocks, width = [], inputs
            for h in layers:
                blocks += [nn.Linear(width, h), nn.ReLU(), nn.Dropout(dropout)]
                width = h
            blocks.append(nn.Linear(width, 1))
            self.net = nn.Sequential(*blocks)
            self.register_buffer("input_mean", torch.zeros(inputs))
            self.register_buffer("input_std", torch.ones(inputs))
            self.spec = {"inputs": inputs, "layers": list(layers), "dropout": float(dropout)}

        def forward(self, x):
            return self.net((x - self.input_mean) / self.input_std).squeeze(-1)

    return Rfnn()


def build_for(config, kind: str):
    r = config.rfnn
    if kind == "robot":
        return build(r.robot_inputs, r.robot_layers, r.dropout)
    if kind == "rc":
        return build(r.rc_inputs, r.rc_layers, r.dropout)
    raise ValueError(f"kind must be one of {KINDS}")


def set_input_scaling(model, features: np.ndarray) -> None:
    """Fit the stored input standardisation to training features (a zero spread counts as 1)."""
    torch = _torch()
    f = np.asarray(features, dtype=np.float64)
    std = f.std(axis=0)
    model.input_mean.copy_(torch.as_tensor(f.mean(axis=0), dtype=torch.float32))
    model.input_std.copy_(torch.as_tensor(np.where(std > 0, std, 1.0), dtype=torch.float32))


def save(model, path: str | Path, kind: str) -> None:
    torch = _torch()
    state = {k: v for k, v in model.state_dict().items() if k not in ("input_mean", "input_std")}
    torch.save({"kind": kind, **model.spec, "state_dict": state,
                "input_mean": model.input_mean.tolist(), "input_std": model.input_std.tolist()}, str(path))


def load(path: str | Path, kind: str, strategy: str = "d3arc", config=None):
    """The network in ``path``, in eval mode; :class:`MissingNetworkError` when the file is absent and,
    given the scenario's ``config``, :class:`IncompatibleNetworkError` when its layout is not the one
    ``rfnn.<kind>_inputs`` / ``<kind>_layers`` configure."""
    path = Path(path)
    if not path.is_file():
        raise MissingNetworkError(path, strategy, kind)
    torch = _torch()
    blob = torch.load(str(path), map_location="cpu", weights_only=True)
    if blob.get("kind") != kind:
        raise ValueError(f"{path} holds a {blob.get('kind')!r} RFNN, expected {kind!r}")
    inputs, layers = int(blob["inputs"]), [int(h) for h in blob["layers"]]
    if config is not None:
        want = (getattr(config.rfnn, f"{kind}_inputs"), list(getattr(config.rfnn, f"{kind}_layers")))
        if (inputs, layers) != want:
            raise IncompatibleNetworkError(
                f"{path} is a {kind} RFNN of {inputs} inputs and layers {layers}, but the scenario configures "
                f"{want[0]} inputs and layers {want[1]} (rfnn.{kind}_inputs, rfnn.{kind}_layers): train it again "
                f"with d3arc rfnn train, or set the scenario to the file's layout")
    model = build(inputs, layers, float(blob["dropout"]))
    model.net.load_state_dict(_strip(blob["state_dict"], "net."))
    model.input_mean.copy_(torch.tensor(blob["input_mean"], dtype=torch.float32))
    model.input_std.copy_(torch.tensor(blob["input_std"], dtype=torch.float32))
    model.eval()
    return model


def _strip(state: dict, prefix: str) -> dict:
    return {k[len(prefix):]: v for k, v in state.items() if k.startswith(prefix)}


class Estimator:
    """A loaded RFNN as a plain function: raw feature rows (M x inputs) -> estimated rr (M,)."""

    def __init__(self, model):
        self.model = model
        self.inputs = model.spec["inputs"]

    def __call__(self, features: np.ndarray) -> np.ndarray:
        torch = _torch()
        x = np.atleast_2d(np.asarray(features, dtype=np.float32))
        if x.shape[1] != self.inputs:
            raise ValueError(f"RFNN expects {self.inputs} inputs, got {x.shape[1]}")
        with torch.no_grad():
            return self.model(torch.from_numpy(x)).numpy().astype(np.float64)
