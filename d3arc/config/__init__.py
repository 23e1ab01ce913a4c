"""The scenario configuration shared by every role: see ``schema`` for the fields, ``loader`` for I/O."""

from .loader import ConfigError, add_scenario_options, dumps, load, parse_override, sections, to_dict
from .schema import STRATEGIES, Config

__all__ = ["Config", "ConfigError", "STRATEGIES", "add_scenario_options", "dumps", "load", "parse_override", "sections", "to_dict"]
