"""The tracker's doubt check, asked off the frame path (``FingerTracker``).

A doubt check asks the finger detector (about 50-80 ms a call: MediaPipe's
palm and landmark models, or the model-based search) whether the finger is
where the track has it. Asked on the tracker's own thread, that call would
hold up the frame it is asked on, and the frames queued behind it, far past a
service's latency budget (10 ms at 60 fps). A :class:`Question` runs the call
on a daemon thread instead, keeps the grey frames that come meanwhile, and is
answered at the first frame ``delay_s`` or more after the one it was asked on
(waiting for the thread there if it is not done): the answer is used at a
frame fixed by the frame times, not by how fast the machine was, so tracking
stays deterministic. A detection that restarts the track restarts it on the
frame it was made on, and the kept frames are tracked again up to the
answering one (``FingerTracker._judge``): the same track as a check answered
at once, from the answering frame on.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import numpy as np


class Question:
    """One detector call on ``frame`` (BGR), run on a daemon thread.

    Parameters
    ----------
    detector : callable
        ``detector(frame) -> detection | None``.
    frame : (H, W, 3) ndarray of uint8
        The frame asked about (copied).
    frame_index, t : int, float
        Its index and time (s).
    tracked : (4, 2) ndarray
        The tracked joint points on that frame.
    states : list of ndarray
        The tracked part states on that frame.
    """

    def __init__(
        self,
        detector: Callable[[np.ndarray], Any],
        frame: np.ndarray,
        frame_index: int,
        t: float,
        tracked: np.ndarray,
        states: list[np.ndarray],
    ) -> None:
        self.frame = frame.copy()
        self.frame_index = int(frame_index)
        self.t = float(t)
        self.tracked = np.array(tracked, float)
        self.states = [np.array(s, float) for s in states]
        #: the frames that came after the asked one, and their times (s)
        self.kept: list[tuple[np.ndarray, float]] = []
        self._found: Any = None
        self._error: BaseException | None = None
        self._thread = threading.Thread(
            target=self._run, args=(detector,), name="fingermouse-doubt", daemon=True
        )
        self._thread.start()

    def _run(self, detector: Callable[[np.ndarray], Any]) -> None:
        try:
            self._found = detector(self.frame)
        except BaseException as exc:  # handed to the tracker's thread by answer()
            self._error = exc

    def keep(self, frame: np.ndarray, t: float) -> None:
        """Keep a frame that came after the asked one (copied), and its time."""
        self.kept.append((frame.copy(), float(t)))

    def answer(self) -> Any:
        """The detection (or None), waiting for the thread if it is not done."""
        self._thread.join()
        if self._error is not None:
            raise self._error
        return self._found

    def done(self) -> bool:
        return not self._thread.is_alive()


__all__ = ["Question"]
