"""flight_sim.sensors: range sensors (LiDAR) cast against the world."""
