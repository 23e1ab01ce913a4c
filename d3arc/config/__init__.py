"""The scenario configuration shared by every role: see ``schema`` for the fields, ``loader`` for I/O."""

from .loader import ConfigError, dumps, load, parse_override, sections, to_dict
from .schema import STRATEGIES, Config

__all__ = ["Config", "ConfigError", "STRATEGIES", "dumps", "load", "parse_override", "sections", "to_dict"]
