"""The detector's training set, rendered from the project's world and camera in the D-Fire layout.

    d3arc detector dataset --out out/detector-data      # train/, val/, test/ with images/ + labels/

See ``generate`` for the sampling and the held-out split, ``augment`` for what is added in image space.
"""

from .generate import DatasetOptions, generate, label, plan

__all__ = ["DatasetOptions", "generate", "label", "plan"]
