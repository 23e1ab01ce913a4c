"""Loading, overriding, validating and printing the scenario configuration.

A scenario file is TOML whose tables are the sections of :class:`Config`; any field may be given,
none is required. ``--set section.key=value`` overrides one field after the file. Every error names
where the bad value came from (the file or ``--set``) and the key, and nothing is half-applied: the
caller gets either a whole valid :class:`Config` or a :class:`ConfigError`.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import tomllib
from pathlib import Path
from typing import Any, Iterable, get_args, get_origin, get_type_hints

import tomli_w

from d3arc.cli_options import add_deprecated

from .schema import ORDERED_PAIRS, Config


class ConfigError(ValueError):
    """A scenario value that cannot be used; ``source`` is the file (or ``--set``) and ``key`` the field."""

    def __init__(self, source: str, key: str, message: str):
        self.source, self.key, self.message = source, key, message
        super().__init__(f"{source}: {key}: {message}" if key else f"{source}: {message}")


def sections() -> dict[str, type]:
    """Section name -> section dataclass, in file order."""
    hints = get_type_hints(Config)
    return {f.name: hints[f.name] for f in dataclasses.fields(Config)}


def _check_value(source: str, key: str, f: dataclasses.Field, hint: Any, value: Any) -> Any:
    """Type-check and range-check one value; return it normalised (int -> float where a float is due)."""
    meta = f.metadata
    origin = get_origin(hint)
    if origin is list:
        (item_type,) = get_args(hint)
        if not isinstance(value, list):
            raise ConfigError(source, key, f"expected a list of {item_type.__name__}, got {value!r}")
        if meta.get("length") is not None and len(value) != meta["length"]:
            raise ConfigError(source, key, f"expected {meta['length']} items, got {len(value)}")
        return [_check_scalar(source, f"{key}[{i}]", meta, item_type, v) for i, v in enumerate(value)]
    return _check_scalar(source, key, meta, hint, value)


def _check_scalar(source: str, key: str, meta: dict, typ: type, value: Any) -> Any:
    if typ is bool:
        if not isinstance(value, bool):
            raise ConfigError(source, key, f"expected true or false, got {value!r}")
        return value
    if typ is str:
        if not isinstance(value, str):
            raise ConfigError(source, key, f"expected a string, got {value!r}")
        if meta.get("choices") and value not in meta["choices"]:
            raise ConfigError(source, key, f"{value!r} is not one of {', '.join(meta['choices'])}")
        return value
    if typ is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(source, key, f"expected an integer, got {value!r}")
    elif typ is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(source, key, f"expected a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(source, key, f"expected a finite number, got {value!r}")
    else:  # pragma: no cover - the schema only uses the types above
        raise TypeError(f"unsupported field type {typ} for {key}")
    unit = f" {meta['unit']}" if meta.get("unit") else ""
    if meta.get("lo") is not None and value < meta["lo"]:
        raise ConfigError(source, key, f"{value}{unit} is below the minimum {meta['lo']}{unit}")
    if meta.get("hi") is not None and value > meta["hi"]:
        raise ConfigError(source, key, f"{value}{unit} is above the maximum {meta['hi']}{unit}")
    return value


def _apply(config: Config, source: str, data: dict[str, Any]) -> Config:
    """Return ``config`` with the sections/fields of ``data`` applied, after checking each one."""
    known = sections()
    replaced: dict[str, Any] = {}
    for section_name, values in data.items():
        if section_name not in known:
            raise ConfigError(source, section_name, f"unknown section (known: {', '.join(known)})")
        if not isinstance(values, dict):
            raise ConfigError(source, section_name, "expected a table of settings")
        cls = known[section_name]
        hints = get_type_hints(cls)
        fields = {f.name: f for f in dataclasses.fields(cls)}
        changes = {}
        for name, value in values.items():
            key = f"{section_name}.{name}"
            if name not in fields:
                raise ConfigError(source, key, f"unknown key (known in [{section_name}]: {', '.join(fields)})")
            changes[name] = _check_value(source, key, fields[name], hints[name], value)
        current = replaced.get(section_name, getattr(config, section_name))
        replaced[section_name] = dataclasses.replace(current, **changes)
    return dataclasses.replace(config, **replaced)


def _check_relations(config: Config, source: str) -> None:
    """Constraints between fields: minimums below maximums and the paper's threshold ordering."""
    for section, lo_name, hi_name in ORDERED_PAIRS:
        sec = getattr(config, section)
        lo, hi = getattr(sec, lo_name), getattr(sec, hi_name)
        if lo > hi:
            raise ConfigError(source, f"{section}.{lo_name}",
                              f"{lo} is above {section}.{hi_name} = {hi}; a minimum cannot exceed its maximum")
    d = config.d3arc
    if not d.eta_int < d.eta_cfa < d.eta_min:
        raise ConfigError(source, "d3arc.eta_cfa", f"needs eta_int < eta_cfa < eta_min, got "
                                                   f"{d.eta_int} < {d.eta_cfa} < {d.eta_min}")
    if config.mission.limited_detection_cap >= d.eta_min:
        raise ConfigError(source, "mission.limited_detection_cap",
                          f"{config.mission.limited_detection_cap} must stay below d3arc.eta_min = {d.eta_min}")
    if abs(sum(config.rfnn.split) - 1.0) > 1e-6:
        raise ConfigError(source, "rfnn.split", f"shares must add up to 1, got {sum(config.rfnn.split)}")


def parse_override(text: str) -> tuple[str, str, Any]:
    """Split ``section.key=value``; the value is read as TOML (``3``, ``0.5``, ``true``, ``[1, 2]``)
    and taken as a plain string when it is not valid TOML (``strategy=d3arc``)."""
    if "=" not in text:
        raise ConfigError("--set", text, "expected section.key=value")
    path, raw = text.split("=", 1)
    path = path.strip()
    if path.count(".") != 1 or not all(path.split(".")):
        raise ConfigError("--set", path, "expected section.key=value, e.g. mission.robots=3")
    section, key = path.split(".")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return section, key, value


def load(path: str | Path | None = None, overrides: Iterable[str] = ()) -> Config:
    """The resolved configuration: defaults, then the scenario file, then each ``--set`` override."""
    config = Config()
    source = "defaults"
    if path is not None:
        source = str(path)
        try:
            text = Path(path).read_text(encoding="utf-8")
        except OSError as exc:
            raise ConfigError(source, "", f"cannot read the scenario file: {exc.strerror or exc}") from exc
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(source, "", f"not valid TOML: {exc}") from exc
        config = _apply(config, source, data)
        _check_relations(config, source)
    for text in overrides:
        section, key, value = parse_override(text)
        config = _apply(config, "--set", {section: {key: value}})
        _check_relations(config, "--set")
    _check_relations(config, source)
    return config


def to_dict(config: Config) -> dict[str, dict[str, Any]]:
    return {name: dataclasses.asdict(getattr(config, name)) for name in sections()}


def dumps(config: Config, *, comments: bool = True) -> str:
    """The configuration as TOML that :func:`load` reads back to an equal :class:`Config`.

    With ``comments`` every key is preceded by its description and unit.
    """
    if not comments:
        return tomli_w.dumps(to_dict(config))
    lines: list[str] = []
    for name, cls in sections().items():
        lines.append(f"[{name}]")
        section = getattr(config, name)
        for f in dataclasses.fields(cls):
            unit = f" [{f.metadata['unit']}]" if f.metadata.get("unit") else ""
            lines.append(f"# {f.metadata['description']}{unit}")
            lines.append(tomli_w.dumps({f.name: getattr(section, f.name)}).rstrip("\n"))
        lines.append("")
    return "\n".join(lines)


def add_scenario_options(parser: argparse.ArgumentParser, *, old: tuple[str, ...] = ()) -> None:
    """``--scenario FILE`` and the ``--set`` overrides, the same in every command that takes a scenario,
    parsed into ``args.scenario`` and ``args.overrides`` (the arguments of :func:`load`). ``old``:
    former spellings of the file, still accepted, hidden and deprecated (``"--config"``, or
    ``"SCENARIO"`` for the optional positional argument ``d3arc`` took)."""
    parser.add_argument("--scenario", metavar="FILE", default=None,
                        help="scenario TOML file (default: the paper's values)")
    for spelling in old:
        add_deprecated(parser, spelling, "--scenario FILE", dest="scenario")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                        help="override one field, e.g. --set mission.robots=3 (repeatable)")
