"""``python -m uav_agent.camera``: the same as the ``uav-camera`` command."""

import sys

from .cli import main

sys.exit(main())
