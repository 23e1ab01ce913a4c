"""Seeded random streams and the per-robot, per-timestep resource draws.

Every draw of a mission comes from a numpy Generator derived from (mission seed, stream name, robot id,
timestep), never from a shared generator: whichever process draws first, and in whatever order
messages arrive, robot 2 at timestep 7 gets the same CPU frequency. The RC and an agent that derive the
same stream get the same numbers, so neither has to send them to the other.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np

from d3arc.channel import ChannelModel
from d3arc.config import Config

# Robot id used for the streams that belong to the mission or the RC rather than to one robot.
MISSION = -1


def stream(seed: int, name: str, robot_id: int = MISSION, timestep: int = 0) -> np.random.Generator:
    """The Generator for one named purpose of one robot at one timestep of a seeded mission."""
    # crc32 is stable across processes and Python versions, unlike hash(); the offsets keep the
    # MISSION id (-1) and negative values valid entropy for SeedSequence.
    key = [int(seed), zlib.crc32(name.encode()), int(robot_id) + 1, int(timestep)]
    if min(key) < 0:
        raise ValueError(f"stream key must be non-negative, got {key}")
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(key)))


@dataclass(frozen=True)
class Resources:
    """What robot r has at timestep k: CPU frequency f_{k,r}, bandwidth b_{k,r}, shadow fading (dB)."""

    cpu_freq_hz: float
    bandwidth_hz: float
    shadowing_db: float

    def cpu_freq_ratio(self, config: Config) -> float:
        return self.cpu_freq_hz / config.compute.cpu_freq_max_hz


def draw_resources(config: Config, robot_id: int, timestep: int) -> Resources:
    """The time-varying resources of one robot at one timestep (docs/design.md#time-varying-resources).

    CPU frequency uniform in [f_min, f_max] unless the scenario fixes it, from its own stream. Bandwidth
    (uniform in [b_min, b_max] unless fixed) and shadowing (normal in dB, the scenario's sigma) are
    ``d3arc.channel``'s draw for the same robot and timestep, which the link shaper charges transfers
    with: the robot's state and the radio must see the same channel.
    """
    c = config.compute
    if c.cpu_freq_fixed_hz > 0:
        f = c.cpu_freq_fixed_hz
    else:
        f = float(stream(config.mission.seed, "cpu_freq", robot_id, timestep).uniform(c.cpu_freq_min_hz,
                                                                                     c.cpu_freq_max_hz))
    channel = ChannelModel.from_config(config).draw(robot_id, timestep)
    return Resources(cpu_freq_hz=f, bandwidth_hz=channel.bandwidth_hz, shadowing_db=channel.shadowing_db)


def link_rate_bps(config: Config, distance_m: float, resources: Resources) -> float:
    """d_{k,r}: the achievable robot-to-RC rate at this distance with this timestep's channel draw."""
    return ChannelModel.from_config(config).budget(distance_m, resources.bandwidth_hz,
                                                   resources.shadowing_db).rate_bps


def limited_detection_robots(config: Config) -> tuple[int, ...]:
    """The robots drawn as limited-detection for this mission: a random subset of at most
    ``limited_detection_share`` of them (possibly none), the same in every process."""
    n = config.mission.robots
    most = int(np.floor(config.mission.limited_detection_share * n + 1e-9))
    g = stream(config.mission.seed, "limited_detection")
    count = int(g.integers(0, most + 1))
    return tuple(sorted(int(i) for i in g.choice(n, size=count, replace=False)))
