"""Pair separate color, aligned-depth and camera-info messages into RGBD frames by stamp.

For drivers that publish the streams separately (realsense2_camera's
`color/image_raw`, `aligned_depth_to_color/image_raw`, `color/camera_info`):
`StampPairer.add(kind, stamp_ns, item)` stores one part ("color", "depth" or
"info") and returns the three parts of a stamp once all have arrived
(exact stamp match, as the driver stamps aligned streams identically).
Parts older than the newest complete stamp, or beyond `max_pending` stamps,
are dropped and counted.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

KINDS = ("color", "depth", "info")


@dataclass
class StampPairer:
    """Stamp-keyed buffer of the three parts."""

    max_pending: int = 10
    pending: dict[int, dict[str, Any]] = field(default_factory=dict)
    dropped: int = 0
    _last_complete: int = -1

    def add(self, kind: str, stamp_ns: int, item: Any) -> dict[str, Any] | None:
        """Store a part; the complete {kind: item} of its stamp, or None."""
        if kind not in KINDS:
            raise ValueError(f"kind {kind!r}; expected one of {KINDS}")
        if stamp_ns <= self._last_complete:
            self.dropped += 1  # too late: a newer frame was already complete
            return None
        parts = self.pending.setdefault(stamp_ns, {})
        parts[kind] = item
        if len(parts) == len(KINDS):
            del self.pending[stamp_ns]
            self._last_complete = stamp_ns
            for old in [s for s in self.pending if s < stamp_ns]:
                del self.pending[old]
                self.dropped += 1
            return parts
        while len(self.pending) > self.max_pending:
            del self.pending[min(self.pending)]
            self.dropped += 1
        return None
