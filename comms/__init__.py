"""comms: Zenoh messaging, the shaped 2.4 GHz channel model, and the clock every process uses."""
