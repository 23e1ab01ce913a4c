"""Untrained detector weights for the end-to-end tests while detectors/weights/ ships none.

The e2e tests check the mission's processes and wires, not the CNN: an untrained FireNet (seeded, so
every run gives the same confidences) exercises the same load/predict path. ``stub_site/sitecustomize.py``
points ``detectors.load`` at the folder named by ``D3ARC_TEST_WEIGHTS_DIR`` in each role process.
"""

from __future__ import annotations

from pathlib import Path


def write_stub_weights(folder: Path, seed: int = 0) -> Path:
    import torch

    from detectors.detector import weights_path
    from detectors.model import FireNet, ModelSpec
    from detectors.quantize import quantize

    folder.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(seed)
    spec = ModelSpec()
    net = FireNet(spec).eval()
    meta = {"stub": "untrained, for the e2e tests"}
    torch.save({"spec": spec.to_dict(), "state_dict": net.state_dict(), "meta": meta}, weights_path("full", folder))
    gen = torch.Generator().manual_seed(seed + 1)
    cal = [torch.randn(8, 3, spec.input_height, spec.input_width, generator=gen) for _ in range(2)]
    qnet = quantize(net, cal)
    torch.save({"spec": spec.to_dict(), "state_dict": qnet.state_dict(), "meta": meta},
               weights_path("quantized", folder))
    return folder


if __name__ == "__main__":
    import sys

    print(write_stub_weights(Path(sys.argv[1])))
