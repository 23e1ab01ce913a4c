"""The ``d3arc`` command: it starts and supervises the roles of a mission. The only package that may
import the roles (flight_sim, uav_agent, rc_station); nothing imports it."""
