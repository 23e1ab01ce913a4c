"""The frames queryable of a real camera: a window query answered from the ring buffer on the wall clock.

Time. A query's ``t0`` is on the asker's clock. With ``now=`` (``ZenohCamera(now=clock.now)``), the
asker's clock is placed on this computer's monotonic clock by the query's arrival: camera time = asker
time + (arrival - now), the query's transit (milliseconds) taken as nil. Without it, ``t0`` is Unix time
on this computer's clock. Frames are stamped back on the asker's clock (``Frame.sim_time_s``), with
their real capture instants, never the asked ones.

A window asks for the instants t0 + k / fps, k < n. Each gets the capture nearest it, which must lie
within one capture period of it and serve no other instant:
- instants already past are served from the buffer at once: a window starting before the oldest
  capture kept (``--buffer-s``) is refused;
- instants still ahead are waited for, the camera capturing forward, up to ``max_ahead_s`` (a window
  ending further ahead is refused at once); the reply goes when its last frame is in;
- ``fps`` above the capture rate is refused (it would repeat frames), below it takes every k-th capture;
- a window the source's end (a video that ends, a camera that stops) leaves without frames is refused
  with why, as is one whose frames have no telemetry near them (``telemetry.NoPose``).
Every refusal is an error reply naming the cause (``ZenohCamera`` raises it as CameraUnavailable), and
is counted as a ``bad-window`` drop; no query waits past its window's end plus ``WAIT_GRACE_S``.
"""

from __future__ import annotations

import logging
import threading
import time

from comms.messages import Frame, OffloadBatch, drop

from comms.messages import WindowQuery
from .capture import FrameBuffer
from .telemetry import NoPose, PoseListener

log = logging.getLogger("uav_agent.camera")

WAIT_GRACE_S = 0.5       # wall seconds a forward window waits past its last instant for a late capture
MAX_PENDING = 4          # windows answered at once; more are refused (each holds a thread while it waits)


class WindowRefused(ValueError):
    """A window this camera cannot serve, and why."""


class CameraService:
    def __init__(self, robot: int, buffer: FrameBuffer, poses: PoseListener, capture_fps: float, *,
                 max_ahead_s: float = 120.0, max_telemetry_age_s: float = 1.0, clock=time.monotonic):
        self.robot, self.buffer, self.poses, self.capture_fps = robot, buffer, poses, capture_fps
        self.max_ahead_s, self.max_telemetry_age_s, self.clock = max_ahead_s, max_telemetry_age_s, clock
        # Unix time minus the monotonic clock, once: a window without ``now`` is asked in Unix time.
        self._unix_minus_clock = time.time() - clock()
        self._slots = threading.BoundedSemaphore(MAX_PENDING)
        self.served = 0

    def offset(self, q: WindowQuery, arrived: float) -> float:
        """Camera clock minus the asker's clock."""
        return arrived - q.now if q.now is not None else -self._unix_minus_clock

    def window(self, q: WindowQuery, arrived: float) -> OffloadBatch:
        """The window ``q`` that arrived at ``arrived`` (camera clock); WindowRefused saying why not."""
        period = 1.0 / self.capture_fps
        if q.fps > self.capture_fps * (1 + 1e-9):
            raise WindowRefused(f"fps {q.fps:g} is above the camera's capture rate {self.capture_fps:g}")
        off = self.offset(q, arrived)
        targets = [q.t0 + off + k / q.fps for k in range(q.n)]
        if targets[-1] - targets[0] > self.buffer.keep_s:
            raise WindowRefused(f"the window lasts {targets[-1] - targets[0]:.1f} s, more than the "
                                f"{self.buffer.keep_s:g} s of captures kept")
        ahead = targets[-1] - self.clock()
        if ahead > self.max_ahead_s:
            raise WindowRefused(f"the window ends {ahead:.1f} s from now; at most {self.max_ahead_s:g} s ahead")
        self.buffer.wait_for(targets[-1], targets[-1] + period + WAIT_GRACE_S, self.clock)
        span = self.buffer.span()
        if span is not None and targets[0] < span[0] - period:
            raise WindowRefused(f"the window starts {self.clock() - targets[0]:.1f} s ago, before the oldest "
                                f"capture kept ({self.buffer.keep_s:g} s of them)")
        frames, used = [], set()
        for t in targets:
            cap = self.buffer.nearest(t)
            # A capture serves one instant only: the same frame twice would be a camera that saw nothing new.
            if cap is None or abs(cap[0] - t) > period or cap[0] in used:
                if self.buffer.ended is not None and (cap is None or t > cap[0]):
                    raise WindowRefused(f"{self.buffer.ended}: no frame for t = {t - off:.3f} s")
                raise WindowRefused(f"no capture within {period * 1e3:.0f} ms of t = {t - off:.3f} s "
                                    "(the camera delivered no frame then)")
            captured, jpeg = cap
            used.add(captured)
            try:
                pose = self.poses.pose_at(captured, self.max_telemetry_age_s)
            except NoPose as e:
                raise WindowRefused(str(e)) from None
            frames.append(Frame(jpeg=jpeg, sim_time_s=captured - off, position_m=pose.position_m,
                                attitude_deg=pose.attitude_deg, gimbal_deg=pose.gimbal_deg, fire_share=None))
        return OffloadBatch(robot=self.robot, timestep=0, frames=tuple(frames), charged_bytes=0,
                            sent_at_s=float(q.t0))

    # -- Zenoh ----------------------------------------------------------------------------------------
    def declare(self, session, key: str):
        """The queryable on ``key``; each query is answered on a thread of its own (a forward window waits
        seconds, and Zenoh's callback thread must not)."""
        def on_query(query) -> None:
            arrived = self.clock()
            if not self._slots.acquire(blocking=False):
                self._refuse(query, key, f"busy: {MAX_PENDING} windows already being answered")
                return
            threading.Thread(target=self._answer, args=(query, key, arrived), name="camera-window",
                             daemon=True).start()

        return session.declare_queryable(key, on_query)

    def _answer(self, query, key: str, arrived: float) -> None:
        try:
            batch = self.window(WindowQuery.parse(str(query.parameters)), arrived)
            query.reply(key, batch.encode())
            self.served += 1
        except ValueError as e:  # WindowRefused and bad parameters alike
            self._refuse(query, key, str(e))
        except Exception as e:
            log.exception("window %r failed", str(query.parameters)[:80])
            self._refuse(query, key, f"{type(e).__name__}: {e}")
        finally:
            query.drop()    # the query ends (the asker's get returns) only once it is dropped
            self._slots.release()

    def _refuse(self, query, key: str, why: str) -> None:
        # Counted and rate-limited as flight-sim's camera counts them: a flood of bad queries is one line.
        drop("bad-window", f"window {str(query.parameters)[:80]!r} refused: {why}", key)
        try:
            query.reply_err(f"camera {self.robot}: {why}".encode())
        except Exception:
            pass
