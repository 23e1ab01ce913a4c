"""D3ARC shared package: what the RC station and the UAV agents both use (configuration, decision
models, metrics) and the ``d3arc`` command that orchestrates the processes."""

__version__ = "0.1.0"
