"""Imported at start-up by every role process of an e2e test (this folder is on PYTHONPATH): when
``D3ARC_TEST_WEIGHTS_DIR`` is set, ``detectors.load`` reads the test's untrained weights from there."""

import os

_dir = os.environ.get("D3ARC_TEST_WEIGHTS_DIR")
if _dir:
    import detectors.detector as _detector

    _detector.WEIGHTS_DIR = __import__("pathlib").Path(_dir)
