"""MAVLink telemetry logs (.tlog) as QGroundControl and MAVProxy write them: each frame preceded by its receive (or
send) time, an 8-byte big-endian unsigned integer of microseconds since the Unix epoch, then the frame's raw bytes
(MAVLink 1 or 2, signed or not). pymavlink's `mavutil.mavlink_connection("FILE.tlog")` reads them back.
"""

from __future__ import annotations

import struct
from pathlib import Path

#: The time stamp before each frame: big-endian uint64, microseconds since the Unix epoch.
STAMP = struct.Struct(">Q")
#: Records kept in memory before the file is opened (the connection's first frames), at most.
MAX_PENDING_RECORDS = 100_000


class TlogWriter:
    """Appends frames with their wall-clock time; buffers them until `open(path)` names the file."""

    def __init__(self) -> None:
        self._file = None
        self._pending: list[bytes] = []
        self.path: Path | None = None
        self.frames = 0
        self._closed = False

    def record(self, frame: bytes, unix_s: float) -> None:
        """One frame (its raw bytes) received or sent at unix_s (wall clock, s since the epoch)."""
        if self._closed:
            return
        data = STAMP.pack(max(0, int(unix_s * 1e6))) + bytes(frame)
        self.frames += 1
        if self._file is not None:
            self._file.write(data)
        elif len(self._pending) < MAX_PENDING_RECORDS:
            self._pending.append(data)

    def open(self, path: str | Path) -> None:
        """Start writing to path (created or truncated), the frames recorded so far first."""
        self.path = Path(path)
        self._file = open(self.path, "wb")  # noqa: SIM115 - kept open for the flight, closed by close()
        self._file.write(b"".join(self._pending))
        self._pending = []

    def close(self) -> None:
        """Flush and close the file (recording after this is dropped)."""
        self._closed = True
        if self._file is not None:
            self._file.close()
            self._file = None
        self._pending = []


__all__ = ["STAMP", "TlogWriter"]
