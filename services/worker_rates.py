"""The tracker worker's frame counters and their rates per heartbeat
(the ``status`` event's figures, ``services.tracker_worker``)."""

from __future__ import annotations

from typing import Any

import numpy as np


class Rates:
    """Counters and their rates over the last heartbeat interval."""

    def __init__(self) -> None:
        self.received = 0
        self.processed = 0
        self.skipped = 0
        self.invalid = 0
        self._mark = (0, 0, 0)
        self._latency: list[float] = []
        self._processing: list[float] = []

    def frame_done(self, latency_s: float, processing_s: float) -> None:
        self.processed += 1
        self._latency.append(latency_s)
        self._processing.append(processing_s)

    def interval(self, elapsed: float) -> dict[str, Any]:
        r0, p0, s0 = self._mark
        self._mark = (self.received, self.processed, self.skipped)
        e = max(elapsed, 1e-9)
        out: dict[str, Any] = {
            "frames_received": self.received,
            "frames_processed": self.processed,
            "frames_skipped": self.skipped,
            "messages_invalid": self.invalid,
            "fps_received": (self.received - r0) / e,
            "fps_processed": (self.processed - p0) / e,
            "fps_skipped": (self.skipped - s0) / e,
            "latency_s": float(np.mean(self._latency)) if self._latency else None,
            "processing_s": float(np.mean(self._processing)) if self._processing else None,
        }
        self._latency.clear()
        self._processing.clear()
        return out
