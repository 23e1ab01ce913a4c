"""D3ARC's shared library: what two or more roles use (the scenario configuration, the paper's decision
models, the channel model, the mission metrics, process helpers). It imports no role, no messaging and
no detector: every other package builds on it, and the ``d3arc`` command lives in ``launcher``."""

__version__ = "0.1.0"
