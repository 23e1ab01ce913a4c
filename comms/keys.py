"""The one key-expression layout of the stack, namespaced by mission: ``d3arc/<mission>/...``.

Nothing else in the code base spells a key. Layout (``<i>`` is the robot index 0..N-1):

    d3arc/<m>/radio/tx/<node>      RadioEnvelope       a node's radio -> the link shaper
    d3arc/<m>/radio/rx/<node>      RadioEnvelope       the link shaper -> a node's radio (``all``: broadcasts
                                                       in direct mode, where no shaper runs)
    d3arc/<m>/radio/log            TransferRecord      every transfer, for loggers
    d3arc/<m>/uav/<i>/frames       camera window       flight-sim -> robot, a queryable (pull-based)
    d3arc/<m>/control              MissionControl      RC / operator -> everyone
    d3arc/<m>/clock                TimeGrant           time master -> observers (progress, the stop)
    d3arc/<m>/clock/req/<pid>      TimeRequest         participant -> time master
    d3arc/<m>/clock/grant/<pid>    TimeGrant           time master -> that participant
    d3arc/<m>/presence/<node>      liveliness token    one per running agent, RC, flight-sim

Every message between the robots and the RC crosses the radio: its envelope names the topic
(``state`` ReadinessReport, ``offload`` OffloadBatch, ``out`` RobotOut, ``cfa`` Cfa from a robot;
``cmd`` MotionCommand, ``detection`` DetectionResult, ``cfa`` relayed, ``control`` from the RC).

Node ids (radio and clock participants) are ``rc``, ``uav/<i>`` and ``sim``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

ROOT = "d3arc"
RC = "rc"
SIM = "sim"

_NAME = re.compile(r"^[A-Za-z0-9_\-.]+$")


def uav_node(index: int) -> str:
    return f"uav/{int(index)}"


def uav_index(node: str) -> int | None:
    """The robot index of a node id ``uav/<i>``, None for ``rc`` or other nodes."""
    if node.startswith("uav/"):
        try:
            return int(node[4:])
        except ValueError:
            return None
    return None


def check_node(node: str) -> str:
    parts = node.split("/")
    if not parts or not all(_NAME.match(p) for p in parts):
        raise ValueError(f"bad node id {node!r}: use rc, sim or uav/<i>")
    return node


@dataclass(frozen=True)
class Keys:
    mission: str = "default"

    def __post_init__(self):
        # A wildcard or slash in the mission name would let one mission's subscribers hear another's.
        if not _NAME.match(self.mission):
            raise ValueError(f"mission name {self.mission!r} must match {_NAME.pattern} to be a key chunk")

    @property
    def root(self) -> str:
        return f"{ROOT}/{self.mission}"

    def all(self) -> str:
        return f"{self.root}/**"

    # per robot -------------------------------------------------------------------------------
    def uav(self, index: int | str) -> str:
        return f"{self.root}/uav/{index}"

    def state(self, index: int | str) -> str:
        return f"{self.uav(index)}/state"

    def cmd(self, index: int | str) -> str:
        return f"{self.uav(index)}/cmd"

    def frames(self, index: int | str) -> str:
        return f"{self.uav(index)}/frames"

    def offload(self, index: int | str) -> str:
        return f"{self.uav(index)}/offload"

    def detection(self, index: int | str) -> str:
        return f"{self.uav(index)}/detection"

    def all_states(self) -> str:
        return self.state("*")

    def all_offloads(self) -> str:
        return self.offload("*")

    # mission-wide ----------------------------------------------------------------------------
    def cfa(self) -> str:
        return f"{self.root}/cfa"

    def control(self) -> str:
        return f"{self.root}/control"

    def clock(self) -> str:
        """The mission clock's progress for observers (a few grants per wall second) and its stop."""
        return f"{self.root}/clock"

    def clock_grant(self, participant: str) -> str:
        """The grants that end a participant's time requests."""
        return f"{self.root}/clock/grant/{check_node(participant)}"

    def clock_request(self, participant: str) -> str:
        return f"{self.root}/clock/req/{check_node(participant)}"

    def clock_requests(self) -> str:
        return f"{self.root}/clock/req/**"

    def radio_tx(self, node: str) -> str:
        return f"{self.root}/radio/tx/{check_node(node)}"

    def radio_tx_all(self) -> str:
        return f"{self.root}/radio/tx/**"

    def radio_rx(self, node: str) -> str:
        return f"{self.root}/radio/rx/{check_node(node)}"

    def radio_log(self) -> str:
        return f"{self.root}/radio/log"

    def presence(self, node: str) -> str:
        return f"{self.root}/presence/{check_node(node)}"

    def all_presence(self) -> str:
        return f"{self.root}/presence/**"

    def node_of(self, key: str, prefix: str) -> str:
        """The node id at the end of ``key`` under ``<root>/<prefix>/``, e.g. prefix ``radio/tx``."""
        head = f"{self.root}/{prefix}/"
        if not key.startswith(head):
            raise ValueError(f"{key!r} is not under {head!r}")
        return key[len(head):]
