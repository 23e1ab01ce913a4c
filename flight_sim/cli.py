"""``flight-sim``: the simulator, or (first argument ``render`` / ``map``) the world's tools."""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in ("render", "map"):
        from .tools.cli import main as tools_main
        return tools_main(argv)
    from .app import main as app_main
    return app_main(argv)


if __name__ == "__main__":
    from d3arc.process_exit import exit_process
    exit_process(main())
