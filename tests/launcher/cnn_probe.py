"""A role for the launcher tests: loads both shipped CNNs, runs them on seeded frames and writes what
it saw (confidences as exact hex floats, torch's thread count, its session) to the file it is given."""

import json
import os
import sys

import numpy as np


def main(out_path: str) -> None:
    import torch

    import detectors

    frames = np.random.default_rng(7).integers(0, 256, (6, 120, 160, 3), dtype=np.uint8)
    seen = {"threads": torch.get_num_threads(), "session_leader": os.getsid(0) == os.getpid(),
            "env": os.environ.get("CNN_PROBE_MARK"), "argv": sys.argv[1:]}
    for kind in ("full", "quantized"):
        seen[kind] = [float(c).hex() for c in detectors.load(kind).predict(frames)]
    with open(out_path, "w") as f:
        json.dump(seen, f)
    print("probe done", flush=True)


if __name__ == "__main__":
    main(sys.argv[1])
