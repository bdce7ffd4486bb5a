"""The real-time tracker worker's start-up search, off the frame path.

With ``--init auto`` and ``newest`` frames, the finder's search for a first
finger (about 130-200 ms of CPU a call with the learned detector and its
fallback, more on a busy machine) and the tracker's initialisation on the
frame where it is found (another 20-30 ms) run on a thread
(:class:`BackgroundStart`). The frames that come meanwhile have no finger to
report yet; they are skipped, and kept (a bounded buffer) for two uses:

* **Runs of consecutive frames.** The finder's start-up rule
  (``fingermouse.hand_detector.StableFinder``) starts a track where calls'
  detections agree, as they do on consecutive frames (at most 0.15
  proximal lengths apart, or the same shape moved by 0.35 L a call over up
  to 4 calls). Calls made one search apart are 6-12 frames apart at 30-60
  fps, where a moving hand no longer agrees: on ``cam1_test`` (30 fps) calls
  6 or more frames apart never started a track, and a real-time worker
  published no finger in the whole clip; pairs of consecutive frames did not
  either (its hand moves 0.12-0.3 L a frame), runs of 3 or 4 did (docs/
  benchmarks.md, "Session 14: the real-time start"). So where the newest
  frame is more than :data:`MAX_CALL_GAP` frames on, the search runs on
  :data:`SEARCH_RUN` consecutive frames, then jumps to the newest frame.
* **Catching up.** The tracker is initialised on the frame its search ran
  on, which is several frames old by then. Before the start is handed to
  the frame thread, the kept frames after it are tracked in order (no events
  are published for them; at most :data:`CATCH_UP_STEP_S` apart while
  behind), so that tracking goes on from a pose of the last frame or two,
  not from one the finger has since left.

In ``lossless`` mode every frame is tracked and the worker searches on the
frame path, frame by frame, as before.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np

#: ``search(frame, header) -> outcome or None``: run on the thread
Search = Callable[[np.ndarray, Any], Any]
#: ``catch_up(frame, header)``: track a kept frame after a start, on the thread
CatchUp = Callable[[np.ndarray, Any], Any]

#: a search's run: this many consecutive frames, then the newest (the
#: finder's start-up window, ``fingermouse.hand_detector.LEARNED_GAP``)
SEARCH_RUN = 4
#: a search goes on from the newest frame, not the next one, when the newest
#: is at most this many frames after the one it searched last: calls up to 4
#: frames apart start on the desk clips as soon as calls on every frame do
#: (offline: frame 18-27), and a run of consecutive frames falls behind the
#: stream (at idle, runs of 4 started 12-15 frames later than the newest)
MAX_CALL_GAP = 4
#: frames kept while a search runs, at most (the oldest after the first go
#: first: the first is the next frame of a search's run)
MAX_KEPT_FRAMES = 32
#: and at most this many bytes of them (1080p frames are 6 MB each)
MAX_KEPT_BYTES = 96 << 20
#: the thread waits this long for a frame for its next call, then ends (the
#: next step() starts a new search)
WAIT_FOR_FRAME_S = 1.0
#: a catch-up tracks frames at most this far apart (s) while it is behind:
#: at 60 fps one in four, so that it gains on the frames that keep coming
#: even on a machine where a frame takes longer to track than it lasts (the
#: tracker holds 15 fps scenes, docs/benchmarks.md)
CATCH_UP_STEP_S = 1.0 / 15.0
#: a catch-up still behind after this long (s) jumps to the newest frame
MAX_CATCH_UP_S = 1.0


class BackgroundStart:
    """The start-up search on a daemon thread, with the frames that come meanwhile.

    Call :meth:`step` with each frame while the tracker has not started. It
    starts a search on that frame when none runs, and returns the outcome of
    a finished one (its ``search``'s return value) once, or None. An
    exception in ``search`` or ``catch_up`` is raised from :meth:`step`.

    A search thread calls ``search`` until it returns an outcome: on its
    first frame, then on the newest frame while that is at most ``max_gap``
    frames on; otherwise on each frame that came right after the one it last
    searched, ``run`` frames in all, then on the newest frame, and so on
    (runs of consecutive frames; see the module doc). After a
    ``("started", ...)`` outcome it gives the frames kept since the start's
    frame to ``catch_up``, in order, until none is left, and only then is
    the outcome returned. The headers must have the frame's ``seq`` and media
    time ``t`` (s).
    """

    def __init__(
        self,
        search: Search,
        catch_up: CatchUp | None = None,
        max_frames: int = MAX_KEPT_FRAMES,
        max_bytes: int = MAX_KEPT_BYTES,
        run: int = SEARCH_RUN,
        max_gap: int = MAX_CALL_GAP,
    ) -> None:
        self._search = search
        self.run = max(1, int(run))
        self.max_gap = int(max_gap)
        self._catch_up = catch_up
        self.max_frames = max(2, int(max_frames))
        self.max_bytes = int(max_bytes)
        self._thread: threading.Thread | None = None
        self._outcome: Any = None
        self._error: BaseException | None = None
        #: frames kept for the running thread, oldest first, and their bytes
        self._kept: deque[tuple[np.ndarray, Any]] = deque()
        self._kept_bytes = 0
        #: set by the thread (under the lock) once it takes no more frames
        self._done = False
        self._cancelled = False
        self._lock = threading.Condition()
        #: frames tracked by catch-ups, and kept frames dropped unseen (for tests and logs)
        self.caught_up = 0
        self.dropped = 0

    def step(self, frame: np.ndarray, header: Any) -> Any:
        """The outcome of a finished search (then none runs), or None; a new
        search starts on ``frame`` when none is running or one found nothing."""
        if self._thread is not None:
            with self._lock:
                if not self._done:
                    self._keep(frame, header)
                    return None  # still searching or catching up: this frame is skipped
            self._thread.join()
            self._thread = None
            outcome, error = self._outcome, self._error
            self._outcome = self._error = None
            if error is not None:
                raise error
            if outcome is not None:
                return outcome
        self._kept.clear()
        self._kept_bytes = 0
        self._done = self._cancelled = False
        self._thread = threading.Thread(
            target=self._run, args=(frame.copy(), header), name="fingermouse-start", daemon=True
        )
        self._thread.start()
        return None

    def _keep(self, frame: np.ndarray, header: Any) -> None:
        """Keep a copy of ``frame`` for the thread (lock held), within the bounds."""
        self._kept.append((frame.copy(), header))
        self._kept_bytes += frame.nbytes
        while len(self._kept) > 2 and (
            len(self._kept) > self.max_frames or self._kept_bytes > self.max_bytes
        ):
            dropped, _ = self._kept[1]  # not the oldest: it goes on a search's run
            del self._kept[1]
            self._kept_bytes -= dropped.nbytes
            self.dropped += 1
        self._lock.notify()

    def _take(self, last_seq: int, newest: bool) -> tuple[np.ndarray, Any] | None:
        """The oldest kept frame (or the newest, dropping the rest, with
        ``newest`` or when it is at most ``max_gap`` frames after ``last_seq``),
        waiting for one; None when cancelled or none came (then the thread
        takes no more)."""
        with self._lock:
            if not self._kept and not self._cancelled:
                self._lock.wait(WAIT_FOR_FRAME_S)
            if self._cancelled or not self._kept:
                self._done = True
                return None
            if newest or self._kept[-1][1].seq - last_seq <= self.max_gap:
                self.dropped += len(self._kept) - 1
                item = self._kept[-1]
                self._kept.clear()
                self._kept_bytes = 0
                return item
            item = self._kept.popleft()
            self._kept_bytes -= item[0].nbytes
            return item

    def _next_to_catch_up(self, last_t: float, jump: bool) -> tuple[np.ndarray, Any] | None:
        """The kept frame to track next, or None (then the thread takes no more):
        the latest within :data:`CATCH_UP_STEP_S` of ``last_t`` (the oldest at
        least), or with ``jump`` the newest; the frames before it are dropped."""
        with self._lock:
            if self._cancelled or not self._kept:
                self._done = True
                return None
            k = len(self._kept) - 1 if jump else 0
            while k + 1 < len(self._kept) and self._kept[k + 1][1].t <= last_t + CATCH_UP_STEP_S:
                k += 1
            for _ in range(k):
                dropped, _ = self._kept.popleft()
                self._kept_bytes -= dropped.nbytes
                self.dropped += 1
            item = self._kept.popleft()
            self._kept_bytes -= item[0].nbytes
            return item

    def _run(self, frame: np.ndarray, header: Any) -> None:
        try:
            in_run = 1  # calls so far in this run of consecutive frames
            while True:
                outcome = self._search(frame, header)
                if outcome is not None:
                    if outcome[0] == "started" and self._catch_up is not None:
                        self._track_kept(header)
                    self._outcome = outcome
                    return
                last_seq = header.seq
                item = self._take(last_seq, newest=in_run >= self.run)
                if item is None:
                    return
                frame, header = item
                in_run = in_run + 1 if header.seq == last_seq + 1 else 1
        except BaseException as exc:  # handed to the frame thread by step()
            self._error = exc
        finally:
            with self._lock:
                self._done = True

    def _track_kept(self, header: Any) -> None:
        """Track the kept frames after the start's frame (``header``), see
        :meth:`_next_to_catch_up`, until none is left."""
        assert self._catch_up is not None
        last_t, began = float(header.t), time.monotonic()
        while True:
            jump = time.monotonic() - began > MAX_CATCH_UP_S
            item = self._next_to_catch_up(last_t, jump)
            if item is None:
                return
            self._catch_up(*item)
            last_t = float(item[1].t)
            self.caught_up += 1

    def cancel(self) -> None:
        """Stop a running search after its current call and forget it (a stream reset)."""
        thread, self._thread = self._thread, None
        if thread is not None:
            with self._lock:
                self._cancelled = True
                self._lock.notify()
            thread.join()
        self._outcome = self._error = None
        self._kept.clear()
        self._kept_bytes = 0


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


def catch_up(tracker: Any, frame: np.ndarray, header: Any) -> None:
    """A :class:`BackgroundStart` catch-up: ``tracker`` tracks a kept frame
    (its state is not published: the frame is old by then)."""
    tracker.update(frame, header.t)
