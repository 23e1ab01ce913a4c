"""How a uav-agent process ends: its exit statuses, what each means, and the words it leaves with.

``d3arc run`` reads the status back to say why a robot was lost; the agent itself tells the RC the
same words over the radio before it goes (``RobotOut``), so that the RC's summary says it too when the
roles were started by hand.
"""

OK = 0
CONFIG_ERROR = 1
NO_TAKEOFF = 2
FAILURE = 3
CRASHED = 4

MEANING = {CONFIG_ERROR: "configuration error", NO_TAKEOFF: "could not take off", FAILURE: "agent failure",
           CRASHED: "crashed (the vehicle disarmed in flight)"}

# The agent's log line when it leaves a mission it was flying; its own words follow the marker.
OUT_OF_MISSION = "is out of the mission: "


def out_reason(status: int, words: str = "") -> str:
    """What a robot leaving with exit ``status`` says: the status's meaning and its own words."""
    return MEANING.get(status, f"exit status {status}") + (f": {words}" if words else "")
