"""Subcommands of ``d3arc``: each module here defines ``register(subparsers)`` and adds its own parser
with ``set_defaults(func=handler)``; a handler takes the parsed namespace and returns an exit status.
A module exists only once its command does real work."""

import importlib
import pkgutil


def register_all(subparsers) -> None:
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        importlib.import_module(f"{__name__}.{info.name}").register(subparsers)
