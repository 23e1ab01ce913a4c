"""Capturing a real camera through OpenCV into a ring buffer of JPEG frames stamped on the monotonic clock.

Sources (``parse_source``): a V4L2 device (``0``, ``/dev/video2``), a GStreamer pipeline (any text with
``!``; needs an OpenCV built with GStreamer, which the pip wheels are not), a stream URL (``rtsp://``,
``http://``: FFmpeg), or a video file. Every capture is resized to the CNN input size and encoded once.

Rate: a live source is read as fast as it delivers (so the newest frame is never one its driver queued
long ago) and kept at most once per period of the configured rate, stamped when it was read. A file has
no rate of its own here: it is played as a live camera would run, one file frame per period, each
stamped at the instant it was due, so that a test knows which file frame belongs to which time.
"""

from __future__ import annotations

import bisect
import collections
import logging
import math
import os
import threading
import time
from dataclasses import dataclass

import numpy as np

log = logging.getLogger("uav_agent.camera")

JPEG_QUALITY = 90            # as flight-sim's camera encodes
LIVE_READ_FAILURES = 10      # consecutive failed reads of a live camera before it counts as stopped


class CameraOpenError(RuntimeError):
    """The camera source could not be opened, or gave no first frame."""


@dataclass(frozen=True)
class Source:
    kind: str          # "v4l2", "gstreamer", "stream" or "file"
    target: int | str  # what cv2.VideoCapture is given
    text: str          # as the user wrote it, for messages

    @property
    def live(self) -> bool:
        return self.kind != "file"


def parse_source(text: str) -> Source:
    """What ``--source`` names; CameraOpenError for a file that does not exist or a pipeline this OpenCV
    cannot run (said at once rather than as OpenCV's silent failure to open)."""
    import cv2

    text = text.strip()
    if text.isdigit():
        return Source("v4l2", int(text), text)
    if text.startswith("/dev/"):
        return Source("v4l2", text, text)
    if "!" in text:
        if "GStreamer:                   YES" not in cv2.getBuildInformation():
            raise CameraOpenError(f"{text!r} is a GStreamer pipeline, and this OpenCV ({cv2.__version__}) was "
                                  "built without GStreamer (pip's opencv-python wheels are): install an OpenCV "
                                  "built with it, or give the device or an rtsp:// URL")
        return Source("gstreamer", text, text)
    if "://" in text:
        return Source("stream", text, text)
    if not os.path.isfile(text):
        raise CameraOpenError(f"{text!r} is neither a camera (device index, /dev/video*, a GStreamer pipeline, "
                              "an rtsp:// URL) nor a video file that exists")
    return Source("file", text, text)


def _api(source: Source) -> int:
    import cv2

    return {"v4l2": cv2.CAP_V4L2, "gstreamer": cv2.CAP_GSTREAMER, "stream": cv2.CAP_FFMPEG}.get(source.kind,
                                                                                               cv2.CAP_ANY)


def open_capture(source: Source, timeout_s: float, fps: float, size: tuple[int, int]):
    """An opened ``cv2.VideoCapture`` and its first frame, or CameraOpenError. Opening runs on a thread
    and is given up after ``timeout_s``: FFmpeg waits about 30 s for an RTSP server that does not answer,
    and a V4L2 device that is gone may block."""
    import cv2

    result: dict = {}

    def attempt() -> None:
        try:
            cap = cv2.VideoCapture(source.target, _api(source))
            if cap.isOpened() and source.live:
                # Asked, not promised: many drivers ignore these; the capture loop decimates anyway.
                cap.set(cv2.CAP_PROP_FPS, float(fps))
                cap.set(cv2.CAP_PROP_FRAME_WIDTH, float(size[0]))
                cap.set(cv2.CAP_PROP_FRAME_HEIGHT, float(size[1]))
            ok, first = cap.read() if cap.isOpened() else (False, None)
            result.update(cap=cap, ok=ok and first is not None, first=first)
        except Exception as e:  # OpenCV raises cv2.error for some backends instead of failing to open
            result.update(error=f"{type(e).__name__}: {e}")

    worker = threading.Thread(target=attempt, name="camera-open", daemon=True)
    worker.start()
    worker.join(timeout_s)
    if worker.is_alive():
        raise CameraOpenError(f"camera {source.text!r} did not open within {timeout_s:g} s")
    if "error" in result:
        raise CameraOpenError(f"camera {source.text!r} could not be opened: {result['error']}")
    if not result["cap"].isOpened():
        raise CameraOpenError(f"camera {source.text!r} could not be opened ({source.kind}, OpenCV "
                              f"{cv2.__version__})")
    if not result["ok"]:
        result["cap"].release()
        raise CameraOpenError(f"camera {source.text!r} opened but gave no frame")
    return result["cap"], result["first"]


def encode(image: np.ndarray, size: tuple[int, int]) -> bytes:
    """BGR image -> JPEG at ``size`` (width, height)."""
    import cv2

    if (image.shape[1], image.shape[0]) != size:
        image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return buf.tobytes()


def nearest_index(times, t: float) -> int | None:
    """Index of the time in sorted ``times`` nearest ``t``; None when empty."""
    times = list(times)
    if not times:
        return None
    k = bisect.bisect_left(times, t)
    return min((j for j in (k - 1, k) if 0 <= j < len(times)), key=lambda j: abs(times[j] - t))


class FrameBuffer:
    """The captures of the last ``keep_s`` seconds, (monotonic time, JPEG), oldest first; ``ended`` says
    why the source stopped (None while it runs). Written by the capture thread, read by the queries."""

    def __init__(self, keep_s: float, period_s: float):
        self.keep_s = keep_s
        cap = int(math.ceil(keep_s / period_s)) + 2
        self._times: collections.deque[float] = collections.deque(maxlen=cap)
        self._jpegs: collections.deque[bytes] = collections.deque(maxlen=cap)
        self._cond = threading.Condition()
        self.ended: str | None = None
        self.count = 0

    def add(self, t: float, jpeg: bytes) -> None:
        with self._cond:
            self._times.append(t)
            self._jpegs.append(jpeg)
            self.count += 1
            self._cond.notify_all()

    def end(self, reason: str) -> None:
        with self._cond:
            self.ended = reason
            self._cond.notify_all()

    def wait_for(self, t: float, deadline: float, clock=time.monotonic) -> None:
        """Until a capture at or after ``t`` is in, the source has ended, or ``clock()`` passes ``deadline``."""
        with self._cond:
            while not (self._times and self._times[-1] >= t) and self.ended is None:
                left = deadline - clock()
                if left <= 0:
                    return
                self._cond.wait(min(left, 0.1))

    def nearest(self, t: float) -> tuple[float, bytes] | None:
        """The capture nearest ``t``, or None while there is none."""
        with self._cond:
            best = nearest_index(self._times, t)
            return None if best is None else (self._times[best], self._jpegs[best])

    def span(self) -> tuple[float, float] | None:
        with self._cond:
            return (self._times[0], self._times[-1]) if self._times else None


class CaptureLoop(threading.Thread):
    """Reads ``cap`` into ``buffer`` at ``fps`` until stopped or the source ends (``buffer.end``)."""

    def __init__(self, cap, first: np.ndarray, source: Source, buffer: FrameBuffer, fps: float,
                 size: tuple[int, int], clock=time.monotonic):
        super().__init__(name="camera-capture", daemon=True)
        self.cap, self.first, self.source, self.buffer = cap, first, source, buffer
        self.period, self.size, self.clock = 1.0 / fps, size, clock
        self._stop_event = threading.Event()

    def stop(self) -> None:
        self._stop_event.set()

    def run(self) -> None:
        try:
            self._file_loop() if not self.source.live else self._live_loop()
        except Exception as e:
            self.buffer.end(f"camera {self.source.text!r} failed: {type(e).__name__}: {e}")
        finally:
            self.cap.release()
        if not self._stop_event.is_set():
            log.error("%s; windows after it are refused", self.buffer.ended)

    def _file_loop(self) -> None:
        due, image = self.clock(), self.first
        while not self._stop_event.is_set():
            self.buffer.add(due, encode(image, self.size))
            due += self.period
            if self._stop_event.wait(max(0.0, due - self.clock())):
                return
            ok, image = self.cap.read()
            if not ok or image is None:
                self.buffer.end(f"video {self.source.text!r} ended after {self.buffer.count} frames")
                return

    def _live_loop(self) -> None:
        image, t, due, failures = self.first, self.clock(), None, 0
        while not self._stop_event.is_set():
            if image is not None:
                failures = 0
                # Half a period early is on time: a camera at the configured rate jitters about the grid.
                if due is None or t >= due - 0.5 * self.period:
                    self.buffer.add(t, encode(image, self.size))
                    # Keep to the grid of the configured rate, unless the camera fell a period behind it.
                    due = t + self.period if due is None or t - due > self.period else due + self.period
            ok, image = self.cap.read()
            t = self.clock()
            if not ok or image is None:
                image, failures = None, failures + 1
                if failures >= LIVE_READ_FAILURES:
                    self.buffer.end(f"camera {self.source.text!r} stopped giving frames "
                                    f"({LIVE_READ_FAILURES} failed reads after {self.buffer.count} frames)")
                    return
                self._stop_event.wait(self.period)
