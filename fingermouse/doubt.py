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

A detector on a thread of the tracker's process still slows every frame
while it runs: most of its CPU is Python and NumPy code holding the
interpreter lock, which the tracker's thread then waits for each time it
comes back from a kernel or an OpenCV call. :class:`RemoteFinder` runs the
finder in a child process instead (the tracker worker's default with
``--init auto``); a :class:`Question`'s thread then only waits on a pipe.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import subprocess
import sys
import threading
import weakref
from collections.abc import Callable
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

log = logging.getLogger(__name__)

#: the finder :class:`RemoteFinder` runs by default (``module:callable``),
#: and what its child runs first, so that the first call is not late
AUTO_FINDER = "fingermouse.autoinit:auto_finder"
AUTO_WARM_UP = "fingermouse.autoinit:warm_up_finder"
#: the request a :class:`RemoteFinder`'s child serves at the lowest CPU priority
BACKGROUND = "call_in_background"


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
        # a finder in a child process answers it at the lowest CPU priority
        call = getattr(detector, BACKGROUND, detector)
        self._thread = threading.Thread(
            target=self._run, args=(call,), name="fingermouse-doubt", daemon=True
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


def check_overrides(tracker: Any, found: Any, off: np.ndarray, question: Question | None) -> bool:
    """Whether a model-based detection ``found`` (its PIP and tip ``off`` px
    from ``tracker``'s track) restarts the track without the likelihood test
    (``FingerTracker._explains_better``): asked at a start check after a
    re-find (``RecoveryParams.start_checks``), scored
    ``check_override_score`` or more and ``check_override_gain`` above the
    re-find's own score, with PIP and tip both ``check_override_distance``
    proximal lengths or more from the track's (a finger elsewhere). The test
    scores both under the model learned on the re-find, which favours a
    wrong re-find."""
    rp = tracker.params.recovery
    start, score = tracker._detected_at, tracker._start_score
    if rp.check_override_score <= 0 or start is None or score is None:
        return False
    asked = tracker.frame_index if question is None else question.frame_index
    if asked - start not in rp.start_checks:
        return False
    return bool(
        found.score >= rp.check_override_score
        and found.score >= score + rp.check_override_gain
        and np.min(off) >= rp.check_override_distance * tracker.finger_length
    )


def inside_image(points: np.ndarray, shape: tuple[int, int] | None) -> bool:
    """Whether every joint of ``points`` (x, y pixels) lies inside an image of
    ``shape`` (h, w): where a press may begin (``RecoveryParams.press_inside``)."""
    if shape is None:
        return True
    h, w = shape
    p = np.asarray(points, float)
    return bool(np.all(p >= 0.0) and np.all(p[:, 0] <= w - 1) and np.all(p[:, 1] <= h - 1))


def _serve(conn: Any, factory: str, nice: int, warm: str = "") -> None:
    """The child process of a :class:`RemoteFinder`: make the finder, run
    ``warm`` (``module:callable``, if given), say which public methods it
    has, then answer ``(name, args)`` requests in order until the pipe
    closes (the parent has gone) or ``None`` comes."""
    try:
        os.nice(nice)  # the tracker's frames come first on a busy machine
    except OSError:
        pass
    import cv2

    cv2.setNumThreads(1)  # one core: the tracker has the other
    module, _, name = factory.partition(":")
    finder = getattr(importlib.import_module(module), name)()
    if warm:  # (before saying hello: the first call is not late by it)
        module, _, name = warm.partition(":")
        getattr(importlib.import_module(module), name)()
    methods = [m for m in dir(finder) if not m.startswith("_") and callable(getattr(finder, m))]
    conn.send(("hello", methods))
    while True:
        try:
            request = conn.recv()
        except (EOFError, OSError):
            return
        if request is None:
            return
        method, args = request
        try:
            if method == BACKGROUND:
                conn.send(("ok", _on_an_idle_thread(finder, *args)))
                continue
            call = finder if method == "__call__" else getattr(finder, method)
            conn.send(("ok", call(*args)))
        except Exception as exc:  # reported to the caller, the child goes on
            conn.send(("error", f"{type(exc).__name__}: {exc}"))


def _on_an_idle_thread(call: Callable[..., Any], *args: Any) -> Any:
    """``call(*args)`` on a thread of policy SCHED_IDLE (Linux; elsewhere
    just a thread): it runs only on a core no other process wants, and a
    tracker's thread waking up takes the core from it at once. Niceness
    alone (5 or 15) still let the finder delay the worker's frames by a few
    ms: the scheduler lets a running task finish its slice first."""
    box: dict[str, Any] = {}

    def run() -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))  # this thread only
        except (AttributeError, OSError):
            pass
        try:
            box["value"] = call(*args)
        except Exception as exc:  # raised on the serving thread below
            box["error"] = exc

    thread = threading.Thread(target=run, name="fingermouse-finder-idle", daemon=True)
    thread.start()
    thread.join()
    if "error" in box:
        raise box["error"]
    return box["value"]


class FinderStartError(RuntimeError):
    """A :class:`RemoteFinder`'s child process ended before making its finder."""


class RemoteFinder:
    """A finger finder (``AUTO_FINDER`` by default) run in a child process.

    Called like the finder itself (``finder(frame) -> detection | None``),
    and its other public methods (``take_start``, ``reset``, ...) are
    forwarded too, so a :class:`fingermouse.tracker.FingerTracker` uses it
    as it would the finder: one finder, called in the same order, gives the
    same answers in either process. Calls are served one at a time.

    The child (``python -m fingermouse.doubt``, so that nothing of the
    caller's main module runs again there) is started at once and loads the
    models while the caller goes on; ``nice`` is added to its niceness, and
    it ends when its pipe closes, with this process at the latest. When it
    dies, the call in progress answers None (a warning is logged) and the
    next call starts a new one; the new finder has lost the old one's state
    (a start needs agreeing detections again).

    Parameters
    ----------
    factory : str
        ``module:callable`` making the finder in the child.
    nice : int
        Added to the child's niceness.
    warm_up : str, optional
        ``module:callable`` the child runs before it serves (default:
        :data:`AUTO_WARM_UP` for the default finder, else nothing).
    """

    def __init__(
        self, factory: str = AUTO_FINDER, nice: int = 5, warm_up: str | None = None
    ) -> None:
        self.factory = factory
        self.nice = nice
        #: run in the child before it serves (default: AUTO_WARM_UP for AUTO_FINDER)
        self.warm = (
            warm_up if warm_up is not None else (AUTO_WARM_UP if factory == AUTO_FINDER else "")
        )
        self._lock = threading.Lock()
        self._proc: Any = None
        self._conn: Any = None
        self._methods: list[str] | None = None
        self._start()

    def _start(self) -> None:
        to_child, child_in = os.pipe()[::-1]  # (write end, read end)
        child_out, from_child = os.pipe()[::-1]
        cmd = [
            sys.executable, "-m", "fingermouse.doubt", "--factory", self.factory,
            "--nice", str(self.nice), "--fds", str(child_in), str(child_out),
            "--warm-up", self.warm,
        ]  # fmt: skip
        try:
            self._proc = subprocess.Popen(
                cmd, pass_fds=(child_in, child_out), stdin=subprocess.DEVNULL
            )
        finally:
            os.close(child_in)
            os.close(child_out)
        self._conn = _Duplex(
            Connection(from_child, writable=False), Connection(to_child, readable=False)
        )
        self._methods = None
        # a finder dropped without close() still ends its child
        weakref.finalize(self, _end_child, self._proc, self._conn)

    def _ready(self) -> list[str]:
        """The child's methods, starting a child first if there is none
        (call with the lock held)."""
        if self._conn is None:
            self._start()
        return self._hello()

    def _hello(self) -> list[str]:
        if self._methods is None:
            try:
                kind, methods = self._conn.recv()
            except (EOFError, OSError):
                self._discard()
                raise FinderStartError(
                    f"the finder process ({self.factory}) ended before it was ready"
                ) from None
            self._methods = list(methods)
        return self._methods

    def _request(self, method: str, *args: Any) -> Any:
        with self._lock:
            try:
                self._ready()
                self._conn.send((method, args))
                kind, value = self._conn.recv()
            except (EOFError, OSError) as exc:
                log.warning("the finder process failed (%s); starting a new one", exc)
                self._discard()
                return None
        if kind == "error":
            raise RuntimeError(f"finder: {value}")
        return value

    def __call__(self, frame: np.ndarray) -> Any:
        return self._request("__call__", np.ascontiguousarray(frame))

    def call_in_background(self, frame: np.ndarray) -> Any:
        """The same call, served by the child at the lowest CPU priority
        (``SCHED_IDLE``): the doubt check's (:class:`Question`), which must
        never take a core the tracker wants. On a machine kept busy by other
        work it may not be answered in time (the tracker then drops it)."""
        return self._request(BACKGROUND, np.ascontiguousarray(frame))

    def warm_up(self) -> None:
        """Import the finder's module here too (its answers' classes: else the
        first answer imports it, 0.3 s on a frame's path), and wait until the
        child is ready: its finder made, its warm-up run."""
        importlib.import_module(self.factory.partition(":")[0])
        with self._lock:
            self._ready()

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        with self._lock:
            try:
                methods = self._ready()
            except (EOFError, OSError):
                self._discard()
                methods = []
        if name not in methods:
            raise AttributeError(f"the finder has no method {name!r}")
        return lambda *args: self._request(name, *args)

    def _discard(self) -> None:
        """Forget a failed child (killed if still alive); the next call starts one."""
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        if self._proc is not None:
            if self._proc.poll() is None:
                self._proc.kill()
            self._proc.wait(timeout=5)
            self._proc = None

    def close(self) -> None:
        """End the child process (idempotent)."""
        with self._lock:
            if self._conn is not None:
                try:
                    self._conn.send(None)
                except OSError:
                    pass
            if self._proc is not None:
                try:
                    self._proc.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    pass  # (killed below)
            self._discard()

    def __enter__(self) -> RemoteFinder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _end_child(proc: subprocess.Popen[bytes], conn: _Duplex) -> None:
    conn.close()  # (the child's recv ends)
    try:
        proc.wait(timeout=2)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


class _Duplex:
    """Two one-way connections (the child's two pipes) as one."""

    def __init__(self, reader: Connection, writer: Connection) -> None:
        self.reader, self.writer = reader, writer

    def send(self, obj: Any) -> None:
        self.writer.send(obj)

    def recv(self) -> Any:
        return self.reader.recv()

    def close(self) -> None:
        self.reader.close()
        self.writer.close()


def _main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m fingermouse.doubt", description=RemoteFinder.__doc__
    )
    parser.add_argument("--factory", default=AUTO_FINDER)
    parser.add_argument("--nice", type=int, default=0)
    parser.add_argument("--warm-up", default="")
    parser.add_argument("--fds", type=int, nargs=2, required=True, metavar=("IN", "OUT"))
    args = parser.parse_args(argv)
    conn = _Duplex(Connection(args.fds[0], writable=False), Connection(args.fds[1], readable=False))
    _serve(conn, args.factory, args.nice, args.warm_up)  # type: ignore[arg-type]
    return 0


if __name__ == "__main__":
    sys.exit(_main())


__all__ = ["AUTO_FINDER", "FinderStartError", "Question", "RemoteFinder"]
