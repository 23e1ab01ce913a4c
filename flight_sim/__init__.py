"""flight_sim: JSBSim-backed multirotors that speak PX4's MAVLink, in one seeded world with one clock."""
