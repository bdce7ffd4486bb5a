"""The real-time tracker worker's start-up search, off the frame path.

With ``--init auto`` and ``newest`` frames, the finder's search for a first
finger (tens of milliseconds a call, more on a busy machine) and the
tracker's initialisation on the frame where it is found (another 20-30 ms)
run on a thread (:class:`BackgroundStart`). The frames that come meanwhile
have no finger to report yet and are skipped, as a failed search's frame
always was; once the start is made, the newest frame is tracked from it.
Done on the frame path instead, the start held up the first events and the
frames queued behind them (latency bench, 60 fps: the first three finger
events 19-119 ms late, frames dropped after the first event).

In ``lossless`` mode every frame is tracked and the worker searches on the
frame path, frame by frame, as before.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import numpy as np

#: ``search(frame, header) -> outcome or None``: run on the thread
Search = Callable[[np.ndarray, Any], Any]


class BackgroundStart:
    """One start-up search at a time, on a daemon thread.

    Call :meth:`step` with each frame while the tracker has not started. It
    starts a search on that frame when none runs, and returns the outcome of
    a finished one (its ``search``'s return value) once, or None. An
    exception in ``search`` is raised from :meth:`step`.
    """

    def __init__(self, search: Search) -> None:
        self._search = search
        self._thread: threading.Thread | None = None
        self._outcome: Any = None
        self._error: BaseException | None = None

    def step(self, frame: np.ndarray, header: Any) -> Any:
        """The outcome of a finished search (then none runs), or None; a new
        search starts on ``frame`` when none is running or one found nothing."""
        if self._thread is not None:
            if self._thread.is_alive():
                return None  # still searching: this frame is skipped
            self._thread = None
            outcome, error = self._outcome, self._error
            self._outcome = self._error = None
            if error is not None:
                raise error
            if outcome is not None:
                return outcome
        self._thread = threading.Thread(
            target=self._run, args=(frame.copy(), header), name="fingermouse-start", daemon=True
        )
        self._thread.start()
        return None

    def _run(self, frame: np.ndarray, header: Any) -> None:
        try:
            self._outcome = self._search(frame, header)
        except BaseException as exc:  # handed to the frame thread by step()
            self._error = exc

    def cancel(self) -> None:
        """Wait for a running search and forget it (a stream reset)."""
        thread, self._thread = self._thread, None
        if thread is not None:
            thread.join()
        self._outcome = self._error = None


def search_start(
    detector: Callable[[np.ndarray], Any], tracker: Any, min_score: float, frame: np.ndarray,
    header: Any,
) -> tuple[str, Any, Any] | None:  # fmt: skip
    """A :class:`BackgroundStart` search: the detector's answer on ``frame``
    and, when it is usable (a score of ``min_score`` or more), ``tracker``
    initialised there (labelled with the frame's index and time, so that the
    next frame's time step is the real one). Returns ``("started", state,
    header)``, ``("bad", error, header)`` for a pose the tracker refuses, or
    None when nothing usable is found."""
    from fingermouse.geometry import JOINT_NAMES

    found = detector(frame)
    if found is None or float(found.score) < min_score:
        return None
    points = dict(zip(JOINT_NAMES, np.asarray(found.points, float), strict=True))
    try:
        state = tracker.initialize(
            frame, points, int(found.flex_sign), frame_index=header.frame, t=header.t,
            key_armed=False,
        )  # fmt: skip
    except ValueError as exc:
        return ("bad", exc, header)
    return ("started", state, header)
