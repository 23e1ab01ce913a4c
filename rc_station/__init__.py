"""rc_station: the remote controller / ground station that decides every robot's next motion."""
