"""detectors: the wildfire CNNs (float32 Full, int8 Quantized), their training and evaluation."""
