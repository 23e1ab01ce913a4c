"""The MAVLink log protocol, as PX4's mavlink_log_handler serves its logs: LOG_REQUEST_LIST -> one
LOG_ENTRY per log, LOG_REQUEST_DATA -> LOG_DATA (90 bytes each) of the range asked, LOG_REQUEST_END,
LOG_ERASE. The log served is the vehicle's own telemetry log, ``vehicle<sysid>.tlog`` (id 0), which
pymavlink, MAVExplorer and QGroundControl read; without a tlog (``--no-tlog``) there is none.

The tlog grows while the vehicle runs, so a listing is a snapshot, as PX4's is of a log still being
written: LOG_REQUEST_LIST flushes the file and its LOG_ENTRY gives the size it has then, and data is
served up to that size (on a packet boundary), so a download is byte for byte the file's first
``size`` bytes. The next listing gives the size then. LOG_ERASE empties the tlog, which goes on
recording from there (PX4 deletes its logs).

As PX4: data requested past the end gets one LOG_DATA with count 0 (the end of the log); a data
request for a log id that does not exist gets no LOG_DATA (PX4 ignores it), and here a warning
STATUSTEXT says so. Replies go to the link the request came in on, paced at BATCH packets per poll
(50 Hz of simulated time), so that a whole-log request (MAVProxy asks for 0xFFFFFFFF bytes) does not
flood the link in one go. Nothing is sent unless a client asks.
"""

from __future__ import annotations

import os

from .commander import WARNING

DATA_LEN = 90          # LOG_DATA.data
BATCH = 64             # LOG_DATA packets per poll: 288 KB per simulated second


class LogProtocol:
    def __init__(self, ep):
        self.ep = ep
        self.v = ep.v
        self.mav = ep.mav
        self._entries: list[tuple[str, int, int]] | None = None   # (path, size, time_utc) per id
        self._listing: list[int] = []                             # ids still to send a LOG_ENTRY for
        self._list_last = 0
        self._link: int | None = None                             # where the replies go
        self._file = None
        self._file_id = -1
        self._ofs = 0
        self._remaining = -1                                      # -1: not sending data

    def handlers(self) -> dict:
        return {"LOG_REQUEST_LIST": self._on_list, "LOG_REQUEST_DATA": self._on_data,
                "LOG_REQUEST_END": self._on_end, "LOG_ERASE": self._on_erase}

    # -- the logs --------------------------------------------------------------------------------
    def _snapshot(self) -> list[tuple[str, int, int]]:
        """The logs as they are now: the tlog, flushed, at its present size; started at the
        simulation's epoch (what its own stamps count from)."""
        tlog = self.ep.tlog
        if tlog is None or tlog.f is None:
            return []
        with self.ep._wlock:             # the keepalive thread may be writing a heartbeat
            tlog.flush()
            size = os.path.getsize(tlog.path)
        return [(str(tlog.path), size, int(self.ep.epoch_unix))]

    # -- requests --------------------------------------------------------------------------------
    def _on_list(self, m) -> None:
        self._close()
        self._link = self.ep.rx_link
        self._entries = self._snapshot()
        n = len(self._entries)
        if n == 0:
            # PX4 with no logs: one LOG_ENTRY with num_logs 0 (MAVSDK then reports "no log files").
            self._listing, self._list_last = [0], 0
            return
        start, end = min(m.start, n - 1), min(m.end, n - 1)
        self._listing = list(range(start, end + 1)) if start <= end else []
        self._list_last = end

    def _on_data(self, m) -> None:
        self._link = self.ep.rx_link
        if self._entries is None:
            self._entries = self._snapshot()      # asked without a listing: list now
        if m.id >= len(self._entries):
            self.v.statustext(WARNING, f"Log request: no log {m.id} ({len(self._entries)} available)")
            return
        self._listing = []                        # as PX4: data stops a listing under way
        path, size, _ = self._entries[m.id]
        if self._file is None or self._file_id != m.id:
            self._close()
            try:
                self._file = open(path, "rb")
            except OSError:
                self.v.statustext(WARNING, f"Log request: log {m.id} cannot be read")
                return
            self._file_id = m.id
        self._ofs = m.ofs
        self._remaining = min(m.count, size - m.ofs) if m.ofs < size else 0

    def _on_end(self, m) -> None:
        self._close()
        self._entries = None
        self._listing = []

    def _on_erase(self, m) -> None:
        self._on_end(m)
        tlog = self.ep.tlog
        if tlog is not None:
            with self.ep._wlock:
                tlog.erase()
        self.v.statustext(WARNING, "Logs erased")

    def _close(self) -> None:
        if self._file is not None:
            self._file.close()
        self._file, self._file_id, self._remaining = None, -1, -1

    # -- per poll --------------------------------------------------------------------------------
    def send_queued(self) -> None:
        if not self._listing and self._remaining < 0:
            return
        with self.ep.on_link(self._link):
            n = len(self._entries or ())
            for i in self._listing:
                _, size, t = self._entries[i] if n else ("", 0, 0)
                self.mav.log_entry_send(id=i, num_logs=n, last_log_num=self._list_last, time_utc=t, size=size)
            self._listing = []
            for _ in range(BATCH):
                if self._remaining < 0:
                    break
                self._file.seek(self._ofs)
                data = self._file.read(min(DATA_LEN, self._remaining))
                self.mav.log_data_send(id=self._file_id, ofs=self._ofs, count=len(data),
                                       data=list(data.ljust(DATA_LEN, b"\0")))
                self._ofs += len(data)
                self._remaining -= len(data)
                if len(data) < DATA_LEN or self._remaining == 0:
                    self._remaining = -1      # done: the file stays open for the next range
