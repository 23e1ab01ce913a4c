"""How a uav-agent process ends: its exit statuses, what each means, and the words it leaves with.

``d3arc run`` reads the status back to say why a robot was lost; the agent itself tells the RC the
same words over the radio before it goes (``RobotOut``), so that the RC's summary says it too when the
roles were started by hand.
"""

OK = 0
CONFIG_ERROR = 1    # a bad scenario or option, or a vehicle whose home is not in the scenario's world
NO_TAKEOFF = 2      # the vehicle could not be brought up (connected, armed, taken off)
FAILURE = 3         # anything else: weights, networks, no Zenoh router, camera, an autopilot error
CRASHED = 4
NO_GIMBAL = 5       # the vehicle has no gimbal: found before arming, the robot never took off

MEANING = {CONFIG_ERROR: "configuration error", NO_TAKEOFF: "could not take off", FAILURE: "agent failure",
           CRASHED: "crashed (the vehicle disarmed in flight)", NO_GIMBAL: "no gimbal (not armed)"}

# The agent's log line when it leaves a mission it was flying; its own words follow the marker.
OUT_OF_MISSION = "is out of the mission: "


def out_reason(status: int, words: str = "") -> str:
    """What a robot leaving with exit ``status`` says: the status's meaning and its own words."""
    return MEANING.get(status, f"exit status {status}") + (f": {words}" if words else "")
