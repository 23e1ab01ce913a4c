"""Sensing and detection of one window: camera frames over Zenoh, the onboard CNNs, the SCS.

Frames are pull-based (docs/design.md#lockstep-traps): the agent asks the camera for the window it is
sensing, ``n`` frames at ``fps`` from ``t0`` on the mission clock, on the key ``uav/<i>/frames``.
The onboard CNN runs for real on every frame (its outputs are the confidences), while the time it is
charged is the paper's T_computation at this timestep's CPU frequency, never this machine's.
"""

from __future__ import annotations

import collections
import logging
import time
from dataclasses import dataclass
from typing import Callable, Protocol, Sequence

import numpy as np

from comms.keys import Keys
from comms.messages import Frame, OffloadBatch, WindowQuery, decode, drop

log = logging.getLogger("uav_agent.sensing")


class CameraUnavailable(RuntimeError):
    """The camera gave no frames for a window: the agent cannot sense, and says so."""


class Camera(Protocol):
    def window(self, t0_s: float, n: int, fps: float) -> list[Frame]:
        """``n`` frames at ``fps`` from mission time ``t0_s``."""

    def request(self, t0_s: float, n: int, fps: float) -> "PendingWindow":
        """Ask for that window now and collect it later (``PendingWindow.frames``)."""


class PendingWindow(Protocol):
    def frames(self) -> list[Frame]:
        """The window asked for; CameraUnavailable if none came."""


class ZenohCamera:
    """The camera of robot ``index``, served by a Zenoh queryable (flight-sim renders the window; on a
    drone ``uav-camera`` captures it).

    Query parameters: ``t0`` (mission seconds), ``n`` (frames), ``fps`` (``WindowQuery``). The reply is an
    ``OffloadBatch``-shaped window or a sequence of ``Frame`` records; ``timeout_s`` is wall-clock
    (rendering 33 frames on a loaded machine may take a while, and costs no mission time). ``now``
    (the asker's clock, ``WallClock.now``) adds ``now=`` to each query, which a real camera needs to
    place ``t0`` on its own clock; in lockstep it stays None and the query is as it always was.
    """

    def __init__(self, session, keys: Keys, index: int, timeout_s: float = 60.0,
                 now: Callable[[], float] | None = None):
        self.session, self.key, self.timeout_s = session, keys.frames(index), timeout_s
        self.now = now

    def window(self, t0_s: float, n: int, fps: float) -> list[Frame]:
        return self.request(t0_s, n, fps).frames()

    def request(self, t0_s: float, n: int, fps: float) -> "_ZenohWindow":
        """Send the query now; the camera renders while the agent senses (the reply depends only on
        t0, n and fps: flight-sim renders from the pose it recorded at t0 and the fire at each frame's
        time, both functions of mission time), so in lockstep rendering overlaps the mission time the
        window takes instead of holding every clock while it is drawn."""
        params = WindowQuery(t0_s, int(n), fps, None if self.now is None else self.now()).parameters()
        return _ZenohWindow(self.key, t0_s, int(n), self.session.get(f"{self.key}?{params}", timeout=self.timeout_s))


class _ZenohWindow:
    def __init__(self, key: str, t0_s: float, n: int, replies):
        self._key, self._t0, self._n, self._replies = key, t0_s, n, replies
        self._started = time.monotonic()

    def frames(self) -> list[Frame]:
        frames: list[Frame] = []
        refusals: list[str] = []
        for reply in self._replies:
            if reply.ok is None:
                text = reply.err.payload.to_bytes()[:200]
                drop("error-reply", repr(text), self._key)
                refusals.append(text.decode("utf-8", "replace"))
                continue
            frames.extend(_frames_of(reply.ok.payload.to_bytes(), self._key))
        if not frames:
            # The camera's own words when it refused: "window starts before the buffer" says what to fix.
            why = f"the camera said: {'; '.join(refusals)}" if refusals else \
                "is flight-sim's camera, or uav-camera, running?"
            raise CameraUnavailable(f"no frames on {self._key} for t0={self._t0:.3f} s, n={self._n} within "
                                    f"{time.monotonic() - self._started:.1f} s ({why})")
        return frames


def _frames_of(payload: bytes, key: str = "") -> list[Frame]:
    # A reply that is not a window is dropped as any rejected message is (counted, rate-limited line).
    msg = decode(payload, key, OffloadBatch)
    return [] if msg is None else list(msg.frames)


def decode_frames(frames: Sequence[Frame]) -> list[np.ndarray]:
    """JPEG frames -> BGR uint8 images for the CNNs."""
    import cv2

    images = []
    for f in frames:
        img = cv2.imdecode(np.frombuffer(f.jpeg, dtype=np.uint8), cv2.IMREAD_COLOR)
        if img is not None:
            images.append(img)
    return images


@dataclass(frozen=True)
class Detection:
    model: str
    confidences: tuple[float, ...]
    scs: float
    capped: bool = False


class OnboardDetectors:
    """Both onboard CNNs, loaded once (``detectors.load``), and the limited-detection cap."""

    def __init__(self, cap: float | None):
        import detectors

        self._detectors = detectors
        self._models: dict[str, object] = {}
        self.cap = cap
        # What the CNNs cost this machine (never the mission: that is the modelled T_computation):
        # windows per model, and the CPU seconds of decoding and inference, in the calling thread
        # (the roles run torch with one thread, OMP_NUM_THREADS=1, so that is all of it).
        self.windows: collections.Counter[str] = collections.Counter()
        self.cpu_s = 0.0

    def model(self, kind: str):
        if kind not in self._models:
            self._models[kind] = self._detectors.load(kind)
        return self._models[kind]

    def detect(self, kind: str, frames: Sequence[Frame]) -> Detection:
        cpu0 = time.thread_time()
        images = decode_frames(frames)
        conf = [float(c) for c in self.model(kind).predict(images)] if images else []
        self.cpu_s += time.thread_time() - cpu0
        self.windows[kind] += 1
        return self.score(kind, conf)

    def usage(self) -> str:
        """One line for the log: the windows each model ran and their CPU seconds on this machine."""
        per_model = ", ".join(f"{n} {kind}" for kind, n in sorted(self.windows.items())) or "none"
        return f"onboard CNN: {sum(self.windows.values())} windows ({per_model}), {self.cpu_s:.2f} s CPU"

    def score(self, kind: str, confidences: Sequence[float]) -> Detection:
        """SCS of a window, with this robot's limited-detection cap (None: a standard-detection robot)."""
        scs = float(self._detectors.stable_confidence_score(confidences)) if confidences else 0.0
        capped = self.cap is not None and scs > self.cap
        if capped:
            scs = self.cap
        return Detection(kind, tuple(confidences), scs, capped)
