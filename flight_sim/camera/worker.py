"""The mission's cameras in a process of their own, forked from flight-sim once the world is built.

    worker = RenderWorker(cameras, close_fds=[...], warm_up=pose)   # before any Zenoh session is opened
    shots, render_s = worker.render(i, pose, t0, n, fps)   # [(jpeg bytes, t, fire_share), ...], the
                                                           # child's rendering seconds; RenderError
    worker.close()

Why a process: flight-sim's physics (the lockstep master's thread) and the cameras' rendering are
both Python and NumPy in one interpreter, so they took turns on its GIL. When an agent asked for its
window while the others flew, the render slowed the physics every agent was waiting for (measured:
physics 8.3 s -> 11.6 s of wall time in a seed-2 mission once windows were asked for while time
ran). In a child forked after the world and the cameras are built, they render on the other core
from the very same objects (copy-on-write, nothing rebuilt, nothing pickled but the request and
the JPEGs).

The child renders one window at a time, in the order asked; each answer depends only on the
request (camera i, pose, t0, n, fps), so which process renders changes no pixel. It leaves when the
parent closes it or dies (its end of the pipe reads EOF).
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import threading
import time

import cv2

from d3arc.priority import run_in_background

from ..world.geometry import CameraPose
from .camera import Camera

log = logging.getLogger("flight_sim.camera")

JPEG_QUALITY = 90


class RenderError(RuntimeError):
    """The worker could not render a window (the reason from the camera), or is gone."""


def encode_jpeg(image_rgb) -> bytes:
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(image_rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return buf.tobytes()


def render_window(cam: Camera, pose: CameraPose, t0: float, n: int, fps: float) -> list[tuple[bytes, float, float]]:
    """One window as (JPEG, frame time, fire share) per frame."""
    if fps != cam.fps:
        cam.fps = fps
    return [(encode_jpeg(f.image), float(f.t), float(f.fire_share)) for f in cam.render_window(pose, t0, n)]


class RenderWorker:
    def __init__(self, cameras: list[Camera], close_fds: tuple[int, ...] = (), warm_up: CameraPose | None = None):
        from flight_sim.world.kernels import compile_all

        # The world's compiled ray loops (numba's import and their load, ~0.4 s and ~90 MiB) once, in
        # the parent, shared with the child rather than loaded again in each.
        compile_all()
        self._lock = threading.Lock()
        ours, theirs = multiprocessing.Pipe()
        pid = os.fork()
        if pid == 0:   # the child: never returns
            code = 1
            try:
                ours.close()
                for fd in close_fds:   # the parent's sockets: the child must not keep its ports open
                    try:
                        os.close(fd)
                    except OSError:
                        pass
                _serve(theirs, cameras, warm_up)
                code = 0
            except BaseException:  # noqa: BLE001 - reported, then the child ends without unwinding the parent's state
                log.exception("camera worker failed")
            finally:
                os._exit(code)
        theirs.close()
        self.pid, self._conn = pid, ours

    def render(self, i: int, pose: CameraPose, t0: float, n: int,
               fps: float) -> tuple[list[tuple[bytes, float, float]], float, float]:
        """Window (t0, n, fps) of camera ``i`` from ``pose``, and the wall and CPU seconds the child
        spent on it (waits behind other windows not included)."""
        with self._lock:
            if self._conn is None:
                raise RenderError("the camera worker is closed")
            try:
                self._conn.send((i, pose, float(t0), int(n), float(fps)))
                ok, payload = self._conn.recv()
            except (EOFError, OSError) as e:
                raise RenderError(f"the camera worker (pid {self.pid}) is gone: {e}") from None
        if not ok:
            raise RenderError(payload)
        return payload

    def close(self) -> None:
        with self._lock:
            conn, self._conn = self._conn, None
        if conn is None:
            return
        conn.close()   # the child reads EOF and leaves
        try:
            os.waitpid(self.pid, 0)
        except ChildProcessError:
            pass


def _serve(conn, cameras: list[Camera], warm_up: CameraPose | None) -> None:
    # A window is asked for when sensing starts and read when it ends: rendered in the background
    # (d3arc.priority), it never delays the physics or an agent's step on a shared core.
    run_in_background()
    if warm_up is not None and cameras:
        # Textures and tree sprites are built on the first render: done before the first window.
        try:
            render_window(cameras[0], warm_up, 0.0, 1, cameras[0].fps)
        except Exception as e:  # shows again, with its reason, on the first real request
            log.debug("camera warm-up: %s", e)
    while True:
        try:
            i, pose, t0, n, fps = conn.recv()
        except EOFError:
            return
        try:
            if not 0 <= i < len(cameras):
                raise ValueError(f"no camera {i} (the mission has {len(cameras)})")
            w0, c0 = time.perf_counter(), time.process_time()   # the child renders on one thread
            shots = render_window(cameras[i], pose, t0, n, fps)
            conn.send((True, (shots, time.perf_counter() - w0, time.process_time() - c0)))
        except Exception as e:  # noqa: BLE001 - the reason goes back to the asker
            conn.send((False, f"{type(e).__name__}: {e}"))
