"""detectors: the wildfire CNNs (float32 Full, int8 Quantized), their training and evaluation.

    det = detectors.load("quantized")          # or "full"; weights shipped in detectors/weights/
    p = det.predict(window)                    # 33 BGR uint8 frames of any size -> 33 probabilities
    scs = detectors.stable_confidence_score(p) # the paper's SCS: max(0, mean - std)

A library: it imports no role package (flight_sim, uav_agent, rc_station). See README.md here.
"""

from .detector import KINDS, WEIGHTS_DIR, Detector, load, preload, preprocess, stable_confidence_score, weights_path
from .model import FireNet, ModelSpec

__all__ = ["KINDS", "WEIGHTS_DIR", "Detector", "FireNet", "ModelSpec", "load", "preload", "preprocess",
           "stable_confidence_score", "weights_path"]
