"""uav_agent: one process per drone; reaches its autopilot only through MAVLink and its camera only through Zenoh."""
