"""``python -m uav_agent``: the same as the ``uav-agent`` command."""

import sys

from .cli import main

sys.exit(main())
