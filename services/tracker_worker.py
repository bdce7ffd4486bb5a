"""Tracker worker process: frames in, finger states and mouse events out.

::

    python -m services.tracker_worker --frames ENDPOINT --events ENDPOINT
        [--mode newest|lossless] [--init auto|INIT.json] [--max-messages N] ...
    python -m services.tracker_worker --config '{"frames": ..., "events": ...}'|FILE

Every setting is a field of :class:`WorkerConfig`, under one name: the same
name is its key in ``--config`` (a JSON object, or a ``.json`` / ``.toml``
file; ``fingermouse serve`` hands its worker one JSON object) and its flag
with ``-`` for ``_`` (``idle_timeout``, ``--idle-timeout``), and, for the
settings ``fingermouse serve`` takes too, its ``ServeConfig`` field and TOML
key. Flags override the config's keys.

Connects to the source's frame endpoint, binds the events endpoint (PUB) and
runs :class:`fingermouse.tracker.FingerTracker` and
:class:`fingermouse.gestures.FingerMouse` on each frame it processes:

* ``newest`` mode (SUB, RCVHWM 2): every wake-up drains the queue and tracks
  only the newest frame (never skipping a clip's frame 0, which starts or
  restarts a stream); what it skips — queued frames it did not track and seq
  gaps of frames dropped on the way — is counted.
* ``lossless`` mode (PULL, RCVHWM 1): every frame is tracked, in order; the
  source waits for the worker.

Published topics (``docs/protocol.md``): ``finger`` for every processed frame,
``cursor``, ``gesture``, ``tracking``, ``status`` (heartbeat every
``heartbeat``) and ``error``. A malformed message or a frame of the wrong
size becomes an ``error`` event and is dropped; the worker keeps running. The
worker ends on the source's end-of-stream marker (or waits for the next stream
with ``keep_waiting``), when the source has been silent for ``idle_timeout``,
after ``max_messages`` messages, or on SIGINT/SIGTERM.
"""

from __future__ import annotations

import argparse
import gc
import importlib
import importlib.util
import json
import logging
import os
import socket
import sys
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import replace
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import zmq

from services import bus, schemas
from services.stream_guard import CONFIRM_FRAMES, GuardError, check_init_points, judge_frame
from services.stream_guard import check_interval as _check_interval
from services.worker_config import (
    HEARTBEAT_S,
    IDLE_TIMEOUT_S,
    WorkerConfig,
    WorkerError,
    _read_config,
    config_from_mapping,
)
from services.worker_rates import Rates
from services.worker_start import BackgroundStart, catch_up, search_start

if TYPE_CHECKING:
    from fingermouse.working_size import WorkingSize

log = logging.getLogger("fingermouse.tracker_worker")

#: a short sleep right after a frame's finger event is published. The sending
#: is done by ZeroMQ's I/O thread; on a small machine it is often woken on this
#: thread's core and then waits a scheduler time slice behind the gesture
#: layer and the tracker's bookkeeping: 1.5-2 ms at the p99 on two cores,
#: 0.7-1.0 ms with this pause (docs/benchmarks.md, latency).
IO_PAUSE_S = 0.0003
#: most frame-socket messages taken in one wake-up (newest mode drains, then
#: tracks the newest of them)
MAX_BATCH = 64
#: longest wait for a message before the loop looks at the clock again, ms
MAX_POLL_MS = 100
#: shortest heartbeat interval accepted, s (0 published ~10,000 statuses a
#: second; tests flood subscribers with 2 ms)
MIN_HEARTBEAT_S = 0.001
#: exit code when the stream ended and tracking never started (an unusable
#: initial pose): no failure a restart would mend (``serve`` does not restart it)
EXIT_NEVER_TRACKED = 3

__all__ = [
    "HEARTBEAT_S", "IDLE_TIMEOUT_S", "TrackerWorker", "WorkerConfig", "WorkerError",
    "add_cli_arguments", "main", "run_cli",
]  # fmt: skip


Detector = Callable[[np.ndarray], Any]


def load_auto_detector(process: bool = False) -> Detector:
    """``fingermouse.autoinit.auto_finder()`` (the learned hand detector, then
    ``find_finger``), in a child process with ``process``
    (:class:`fingermouse.doubt.RemoteFinder`), or a clear :class:`WorkerError`."""
    if importlib.util.find_spec("fingermouse.autoinit") is None:
        raise WorkerError(
            "--init auto needs fingermouse.autoinit.find_finger, which this installation "
            "does not have; pass --init INIT.json with frame 0's mcp, pip, dip and tip"
        )
    if process:
        from fingermouse.doubt import RemoteFinder

        return RemoteFinder()
    try:
        module = importlib.import_module("fingermouse.autoinit")
        finder: Detector = module.auto_finder()  # learned detector, find_finger as fallback
    except (ImportError, AttributeError) as exc:
        raise WorkerError(f"--init auto: fingermouse.autoinit is unusable ({exc})") from None
    return finder


def _warm_up_finder(finder: Detector) -> None:
    """A RemoteFinder: wait until its child is ready (warmed up there); in
    this process: ``fingermouse.autoinit.warm_up_finder()``."""
    ready = getattr(finder, "warm_up", None)
    if ready is None:
        ready = importlib.import_module("fingermouse.autoinit").warm_up_finder
    ready()


def resolve_init(init: str | Mapping[str, Any]) -> dict[str, Any] | None:
    """The INIT mapping (None for ``auto``); :class:`WorkerError` when unusable."""
    if isinstance(init, Mapping):
        return dict(init)
    if init == "auto":
        return None
    from fingermouse.track import InitError, load_init

    if Path(init).is_dir():
        raise WorkerError(f"{init}: is a directory, not an INIT.json file")
    try:
        data = load_init(init)
    except InitError as exc:
        raise WorkerError(str(exc)) from None
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise WorkerError(f"{init}: not a readable INIT.json ({type(exc).__name__})") from None
    missing = [k for k in ("mcp", "pip", "dip", "tip") if k not in data]
    if missing:
        raise WorkerError(f"{init}: missing {missing}")
    try:
        check_init_points(init, data)
    except GuardError as exc:
        raise WorkerError(str(exc)) from None
    return data


def check_interval(name: str, value: Any, minimum: float) -> float:
    """:func:`services.stream_guard.check_interval`, raising :class:`WorkerError`."""
    try:
        return _check_interval(name, value, minimum)
    except GuardError as exc:
        raise WorkerError(str(exc)) from None


class TrackerWorker:
    """The tracker worker (see the module doc).

    Parameters
    ----------
    config : WorkerConfig
    context : zmq.Context, optional
        Default: a new context, terminated at the end of :meth:`run`.
    stop : threading.Event, optional
        Set it to end :meth:`run` cleanly.

    Raises
    ------
    WorkerError
        From the constructor, for an unusable init or an ``auto`` init
        without ``fingermouse.autoinit``.
    """

    def __init__(
        self,
        config: WorkerConfig,
        context: zmq.Context[Any] | None = None,
        stop: threading.Event | None = None,
    ) -> None:
        from fingermouse.tracker import METHODS, TrackerParams

        self.config = config
        if config.method not in METHODS:
            raise WorkerError(f"method must be one of {METHODS}, got {config.method!r}")
        if config.samples < 2:
            raise WorkerError("samples must be at least 2")
        if config.mode not in bus.FRAME_MODES:
            raise WorkerError(f"mode must be one of {bus.FRAME_MODES}, got {config.mode!r}")
        check_interval("heartbeat", config.heartbeat, MIN_HEARTBEAT_S)
        for name in ("idle_timeout", "start_timeout"):
            value = getattr(config, name)
            if value is not None:
                check_interval(name, value, 0.0)
        self.init_points = resolve_init(config.init)
        self.detector: Detector | None = (
            load_auto_detector(config.detector_process) if self.init_points is None else None
        )
        self.params = TrackerParams(
            method=config.method, n_samples=config.samples, seed=config.seed
        ).realtime()  # (the doubt check's detector off the frame path)
        if config.mode == "lossless":  # every frame tracked: doubt answers on fixed frames
            rec = replace(self.params.recovery, doubt_patience_s=0.0)
            self.params = replace(self.params, recovery=rec)
        self._start: BackgroundStart | None = None
        self.curve = (
            bus.load_curve_server(config.curve_secret, config.curve_clients)
            if config.curve_secret
            else None
        )
        bus.check_bind(config.events, self.curve)
        self._mouse_options = dict(config.mouse)
        self._make_mouse()  # fail early on bad options
        #: the context to use; None: :meth:`run` makes its own and terminates it
        self.context: zmq.Context[Any] | None = context
        self.stop = stop if stop is not None else threading.Event()
        self.rates = Rates()
        self._started = self._last_beat = time.monotonic()
        #: on every event: a restarted worker has a new id, so a pointer
        #: releases what the old one pressed (services.pointer)
        started_ms = time.time_ns() // 1_000_000
        self.worker_id = f"{socket.gethostname()[:100]}:{os.getpid()}:{started_ms:x}"
        self.events_endpoint: str | None = None
        self._pub: zmq.Socket[Any] | None = None
        #: fingermouse.autoinit's finder, for a first frame other than frame 0
        #: when the init is INIT.json (which describes frame 0 only); loaded lazily
        self._fallback: Detector | None = None
        #: subscription messages seen on the events socket
        self.subscriptions = 0
        #: (stream, frames_sent) of the last end of stream handled
        self._ended: tuple[str, int] | None = None
        self._reset_stream()

    # -- state ----------------------------------------------------------------

    def _make_mouse(self) -> Any:
        from fingermouse.gestures import make_finger_mouse

        try:
            return make_finger_mouse(**self._mouse_options)
        except (TypeError, ValueError) as exc:
            raise WorkerError(f"mouse options: {exc}") from None

    def _release_owed(self, why: str) -> None:
        """Publish the ``up`` (and ``drag_end``) the gesture layer owes for a
        press in progress, before its state is thrown away (a new stream, a
        loop restart, a reset): a pointer must never keep the button down."""
        mouse = getattr(self, "mouse", None)
        last = getattr(self, "_last_header", None)
        if self._pub is None or mouse is None or last is None or not mouse.recognizer.pressed:
            return
        from fingermouse import events as fe

        x, y = mouse._position()
        t = mouse._t if mouse._t is not None else last.t
        common: dict[str, Any] = {
            "stream": last.stream, "seq": last.seq, "capture_time": last.capture_time,
            "worker": self.worker_id,
        }  # fmt: skip
        log.info("releasing a press in progress (%s)", why)
        for ev in mouse.recognizer.cancel(t, last.frame, x, y, reason="lost"):
            if isinstance(ev, fe.ButtonEvent):
                try:
                    self._publish(schemas.GestureEvent(**{**ev.to_json(), **common}))
                except ValueError as exc:  # pydantic ValidationError
                    log.warning("could not publish the owed %s: %s", ev.kind, exc)

    def _reset_stream(self) -> None:
        from fingermouse.tracker import FingerTracker

        self._release_owed("stream reset")
        if self._start is not None:
            self._start.cancel()  # (its search initialises the tracker replaced here)
        self.tracker = FingerTracker(self.params, detector=self.detector)
        if self.detector is not None and self.config.mode == "newest":  # (services.worker_start)
            score = self.params.recovery.refind_score
            self._start = BackgroundStart(
                partial(search_start, self.detector, self.tracker, score),
                partial(catch_up, self.tracker),
            )
        self.mouse = self._make_mouse()
        #: the frames' working size (fingermouse.working_size), from the first frame
        self._size: WorkingSize | None = None
        self.initialized = False
        self.stream: str = self.config.name
        self.last_seq: int | None = None
        self._skipped_since = 0
        self._init_error_sent = False
        #: header of the last frame processed (for the ups owed at a reset)
        self._last_header: schemas.FrameHeader | None = None
        #: media time of the last frame accepted in this stream
        self._last_t: float | None = None
        #: a suspect change (size or time line) and how many frames in a row showed it
        self._suspect: tuple[str, Any, int] | None = None

    def _state_name(self) -> str:
        if not self.initialized:
            return "waiting"
        return "lost" if self.mouse.lost else "tracking"

    # -- publishing -------------------------------------------------------------

    def _publish(self, event: schemas.BusEvent) -> None:
        assert self._pub is not None
        try:
            bus.send_event(self._pub, event)
        except zmq.Again:  # pragma: no cover - PUB drops rather than blocks
            pass

    def _error(self, code: str, message: str, seq: int | None = None, fatal: bool = False) -> None:
        log.warning("%s: %s", code, message)
        self._publish(
            schemas.ErrorEvent(
                stream=self.stream,
                worker=self.worker_id,
                code=code,  # type: ignore[arg-type]
                message=message[:2000],
                time=time.time(),
                seq=seq,
                fatal=fatal,
            )
        )

    def _status(self, state: str | None = None) -> None:
        assert self._pub is not None
        self.subscriptions += bus.drain_subscriptions(self._pub)
        now = time.monotonic()
        counts = self.rates.interval(now - self._last_beat)
        self._last_beat = now
        self._publish(
            schemas.StatusEvent(
                stream=self.stream,
                worker=self.worker_id,
                state=state or self._state_name(),  # type: ignore[arg-type]
                time=time.time(),
                uptime_s=now - self._started,
                interval_s=self.config.heartbeat,
                last_seq=self.last_seq,
                **counts,
            )
        )

    # -- frames -----------------------------------------------------------------

    def _note_received(self, header: schemas.FrameHeader) -> None:
        """Count the frame and any seq gap before it (frames dropped on the way)."""
        self.rates.received += 1
        if header.stream != self.stream:  # another stream: start afresh
            if self.initialized:
                self._reset_stream()
            self.stream = header.stream
        elif self.last_seq is not None and header.seq <= self.last_seq:
            self.last_seq = None  # the source restarted (its frame 0 re-initialises)
            self._last_t = None
        self._suspect = None
        self._last_t = header.t
        if self.last_seq is not None and header.seq > self.last_seq + 1:
            gap = header.seq - self.last_seq - 1
            self.rates.skipped += gap
            self._skipped_since += gap
        self.last_seq = header.seq

    def _check_frame(self, h: schemas.FrameHeader) -> str | None:
        """Why this frame must be dropped (``bad_frame``), or None to take it
        (:func:`services.stream_guard.judge_frame`; a confirmed change of size
        or time line restarts the stream on this frame)."""
        shape = self.tracker.image_shape if self.initialized else None
        problem, self._suspect, restart = judge_frame(
            h, self.stream, self.last_seq, self._last_t, shape, self._suspect
        )
        if restart:
            log.warning("%d frames in a row with a new size or time line: the stream restarts",
                        CONFIRM_FRAMES)  # fmt: skip
            self._restart_stream_here()
        return problem

    def _restart_stream_here(self) -> None:
        """Start the current stream afresh (same id and counters) from the next
        frame: the owed ups, a new tracker and gesture layer."""
        stream, last_seq = self.stream, self.last_seq
        self._reset_stream()
        self.stream, self.last_seq = stream, last_seq

    def _skip(self) -> None:
        self.rates.skipped += 1
        self._skipped_since += 1

    def _pixels(self, frame: bus.Frame) -> np.ndarray | None:
        import cv2

        from fingermouse.working_size import WorkingSize

        h = frame.header
        px = frame.pixels
        if h.channels == 1:
            px = cv2.cvtColor(px[:, :, 0], cv2.COLOR_GRAY2BGR)
        size = self._size
        if size is None or (size.width, size.height) != (px.shape[1], px.shape[0]):
            size = self._size = WorkingSize.for_frame(px.shape)
        px = size.frame(px)  # small frames are enlarged (fingermouse.working_size)
        shape = self.tracker.image_shape
        if self.initialized and shape is not None and px.shape[:2] != tuple(shape):
            # (checked by _check_frame when it arrived; a restart may come between)
            self._error("bad_frame", f"frame seq {h.seq}: size differs; dropped", h.seq)
            return None
        return px

    def _initialize(self, px: np.ndarray, header: schemas.FrameHeader) -> Any:
        """Initialise the tracker on this frame; the state or None (not yet)."""
        from fingermouse.geometry import JOINT_NAMES

        given = False  # a given pose (INIT.json) may report a key-down at once
        if self.init_points is not None and header.frame == 0:
            assert self._size is not None  # (set by _pixels)
            points: Mapping[str, Any] = self._size.pose(self.init_points)
            flex = self.init_points.get("flex_sign")
            given = True
        else:
            # INIT.json is frame 0's pose: any other frame (a worker restarted
            # mid-clip, a stream restarted on a new size) is found by autoinit
            detector = self.detector or self._fallback_detector()
            if detector is None:
                if not self._init_error_sent:
                    self._error(
                        "init",
                        f"frame seq {header.seq} is frame {header.frame}, and the INIT pose is "
                        "frame 0's: waiting for a frame 0 (fingermouse.autoinit, which would "
                        "find the finger on any frame, is not available)",
                        header.seq,
                    )
                    self._init_error_sent = True
                return None
            found = detector(px)
            if found is None or float(found.score) < self.params.recovery.refind_score:
                return None
            points = dict(zip(JOINT_NAMES, np.asarray(found.points, float), strict=True))
            flex = int(found.flex_sign)
        try:
            state = self.tracker.initialize(px, points, flex, key_armed=given)
        except ValueError as exc:
            if not self._init_error_sent:
                self._error("init", f"frame seq {header.seq}: initial pose: {exc}", header.seq)
                self._init_error_sent = True
            return None
        self._started_tracking()
        return state

    def _started_tracking(self) -> None:
        self._release_owed("tracking restarts")  # a loop restart mid-press
        self.mouse.reset()
        self.initialized = True

    def _fallback_detector(self) -> Detector | None:
        if self._fallback is None:
            try:
                self._fallback = load_auto_detector()
            except WorkerError:
                return None
        return self._fallback

    def _process(self, frame: bus.Frame) -> None:
        from fingermouse import events as fe

        h = frame.header
        px = self._pixels(frame)
        if px is None:
            return
        start = time.perf_counter()
        try:
            if not self.initialized and self._start is not None:
                outcome = self._start.step(px, h)  # the search off the frame path
                if outcome is None or outcome[0] == "bad":
                    if outcome is not None and not self._init_error_sent:
                        self._error("init", f"frame seq {outcome[2].seq}: initial pose: "
                                    f"{outcome[1]}", outcome[2].seq)  # fmt: skip
                        self._init_error_sent = True
                    return  # no finger yet: this frame is skipped
                self._started_tracking()
                state = self.tracker.update(px, h.t)  # from the start, caught up to here
            elif not self.initialized or h.frame == 0:  # a clip's frame 0 (re)starts tracking
                state = self._initialize(px, h)
                if state is None and not self.initialized:
                    return  # no finger yet (auto) or a bad initial pose: wait
                if state is None:  # not found again at a loop restart: keep tracking
                    state = self.tracker.update(px, h.t)
            else:
                state = self.tracker.update(px, h.t)
            assert self._size is not None  # (set by _pixels)
            state = self._size.state(replace(state, frame=h.frame, t=h.t))
        except Exception as exc:  # a tracker failure must not stop the service
            self._error("tracker", f"frame seq {h.seq}: {type(exc).__name__}: {exc}", h.seq)
            return
        processing = time.perf_counter() - start
        common: dict[str, Any] = {
            "stream": h.stream, "seq": h.seq, "capture_time": h.capture_time,
            "worker": self.worker_id,
        }  # fmt: skip
        latency = time.time() - h.capture_time
        try:
            finger = schemas.FingerStateEvent(
                **state.to_json(),
                **common,
                processing_s=processing,
                latency_s=latency,
                skipped=self._skipped_since,
            )
        except ValueError as exc:  # pydantic ValidationError (e.g. a non-finite value)
            self._error("internal", f"frame seq {h.seq}: event not publishable: {exc}", h.seq)
            return
        # the finger state goes out first; the gesture layer's events follow
        self._publish(finger)
        self._last_header = h
        time.sleep(IO_PAUSE_S)  # ZeroMQ's I/O thread sends it now, not after the work below
        self._skipped_since = 0
        self.rates.frame_done(latency, processing)
        try:
            out: list[schemas.BusEvent] = []
            for ev in self.mouse.update(state):
                d = {**ev.to_json(), **common}
                if isinstance(ev, fe.CursorEvent):
                    out.append(schemas.CursorEvent(**d))
                elif isinstance(ev, fe.ButtonEvent):
                    out.append(schemas.GestureEvent(**d))
                elif isinstance(ev, fe.TrackingEvent):
                    out.append(schemas.TrackingEvent(**d))
        except ValueError as exc:  # pydantic ValidationError (e.g. a non-finite value)
            self._error("internal", f"frame seq {h.seq}: event not publishable: {exc}", h.seq)
            out = []
        except Exception as exc:  # a gesture-layer failure must not stop the service either
            self._error("tracker", f"frame seq {h.seq}: {type(exc).__name__}: {exc}", h.seq)
            out = []
        for event in out:
            self._publish(event)
        # the tracker's bookkeeping for the next frame, now that the events are out
        try:
            self.tracker.settle()
        except Exception as exc:  # as above: reported, and the service goes on
            self._error("tracker", f"after frame seq {h.seq}: {type(exc).__name__}: {exc}", h.seq)

    # -- the loop -------------------------------------------------------------------

    def _handle_batch(self, batch: list[list[zmq.Frame]]) -> schemas.EndOfStream | None:
        """Decode and handle messages, oldest first; the EOS if one came."""
        newest = self.config.mode == "newest"
        pending: bus.Frame | None = None
        eos: schemas.EndOfStream | None = None
        for parts in batch:
            try:
                msg = bus.decode_frame_message(parts)
            except schemas.SchemaError as exc:
                self.rates.invalid += 1
                size = isinstance(exc, schemas.BufferSizeError)
                self._error("bad_frame" if size else "bad_message", f"{exc}; dropped")
                continue
            if isinstance(msg, schemas.EndOfStream):
                if (msg.stream, msg.frames_sent) == self._ended:
                    continue  # a repeat of an end already handled
                if msg.stream != self.stream and not (
                    self.last_seq is None and self.stream == self.config.name
                ):
                    # another stream's end (a stale or foreign source) does not
                    # end this one; before any frame, any end is the end
                    self.rates.invalid += 1
                    self._error(
                        "bad_message",
                        f"end of stream {msg.stream[:80]!r} while receiving {self.stream!r}; "
                        "ignored",
                    )
                    continue
                self._ended = (msg.stream, msg.frames_sent)
                if msg.stream == self.stream:  # frames dropped after the last one received
                    tail = msg.frames_sent - (-1 if self.last_seq is None else self.last_seq) - 1
                    self.rates.skipped += max(0, tail)
                eos = msg
                break
            problem = self._check_frame(msg.header)
            if problem is not None:  # dropped before it moves any counter or the stream
                self.rates.invalid += 1
                self._error("bad_frame", problem, msg.header.seq)
                continue
            self._note_received(msg.header)
            if not newest:
                self._process(msg)
                continue
            if pending is not None:
                if pending.header.frame == 0:  # a (re)start: never skipped
                    self._process(pending)
                else:
                    self._skip()
            pending = msg
        if pending is not None:
            self._process(pending)
        return eos

    def run(self) -> int:
        """Run until the end (see the module doc); returns the exit code."""
        cfg = self.config
        auth = None
        frames_sock: zmq.Socket[Any] | None = None
        code = 0
        self._started = self._last_beat = time.monotonic()
        own_context = self.context is None
        ctx: zmq.Context[Any] = zmq.Context() if self.context is None else self.context
        try:
            if self.curve is not None and self.curve.clients_dir is not None:
                from zmq.auth.thread import ThreadAuthenticator

                auth = ThreadAuthenticator(ctx)
                auth.start()
                auth.configure_curve(domain="*", location=str(self.curve.clients_dir))
            if cfg.warm_up:
                from fingermouse.tracker import warm_up

                log.info("kernels ready in %.2f s", warm_up(self.params))
                if self.detector is not None:  # the first search is not late either
                    _warm_up_finder(self.detector)
            # what start-up made lives as long as the process: keep it out of
            # the collector's full passes, which would otherwise stall a frame
            gc.freeze()
            self._pub, self.events_endpoint = bus.make_event_publisher(
                ctx, cfg.events, self.curve, hwm=cfg.events_hwm
            )
            self._status()
            if cfg.wait_subscriber > 0:
                self._wait_for_subscriber()
            frames_sock = bus.make_frame_receiver(ctx, cfg.frames, cfg.mode)
            log.info("frames from %s, events on %s", cfg.frames, self.events_endpoint)
            code = self._loop(frames_sock)
        except bus.BusError as exc:
            log.error("%s", exc)
            code = 2
        except Exception as exc:  # a crash: say so (a fatal error) before the final status
            log.error("crashed: %s: %s", type(exc).__name__, exc)
            if self._pub is not None:
                self._error("internal", f"worker crashed: {type(exc).__name__}: {exc}", fatal=True)
            code = 1
        finally:
            if self._pub is not None:
                self._status("ended")
                self._pub.linger = 1000  # let the last events leave
                self._pub.close()
            if frames_sock is not None:
                frames_sock.close()
            if auth is not None:
                auth.stop()
            if own_context:
                ctx.term()
            close = getattr(self.detector, "close", None)
            if close is not None:  # (a finder's child process)
                close()
        return code

    def _wait_for_subscriber(self) -> None:
        assert self._pub is not None
        deadline = time.monotonic() + self.config.wait_subscriber
        while not self.stop.is_set() and time.monotonic() < deadline:
            if self.subscriptions > 0:
                return
            if self._pub.poll(50, zmq.POLLIN):
                self.subscriptions += bus.drain_subscriptions(self._pub)
            if time.monotonic() - self._last_beat >= self.config.heartbeat:
                self._status()
        if self.subscriptions == 0:
            log.warning("no subscriber within %.1f s; starting anyway", self.config.wait_subscriber)

    def _loop(self, sock: zmq.Socket[Any]) -> int:
        cfg = self.config
        messages = 0
        last_message = time.monotonic()
        streaming = False  # frames have arrived since the start or the last end
        while not self.stop.is_set():
            now = time.monotonic()
            if now - self._last_beat >= cfg.heartbeat:
                self._status()
            wait_ms = max(0, min(MAX_POLL_MS, int((self._last_beat + cfg.heartbeat - now) * 1000)))
            if not sock.poll(wait_ms, zmq.POLLIN):
                silent = time.monotonic() - last_message
                if streaming and cfg.idle_timeout is not None and silent > cfg.idle_timeout:
                    self._error(
                        "source",
                        f"no frame for {silent:.1f} s: the source has gone",
                        fatal=not cfg.keep_waiting,
                    )
                    if not cfg.keep_waiting:
                        return 1
                    streaming = False
                    self._reset_stream()
                elif (
                    not streaming
                    and messages == 0
                    and cfg.start_timeout is not None
                    and silent > cfg.start_timeout
                ):
                    self._error("source", f"no frame within {cfg.start_timeout} s", fatal=True)
                    return 1
                continue
            limit = MAX_BATCH
            if cfg.max_messages is not None:
                limit = max(1, min(MAX_BATCH, cfg.max_messages - messages))
            batch = bus.drain(sock, limit if cfg.mode == "newest" else 1)
            messages += len(batch)
            last_message = time.monotonic()
            streaming = True
            eos = self._handle_batch(batch)
            if eos is not None:
                log.info("end of stream %s (%s) %s", eos.stream, eos.reason, eos.message)
                if eos.reason == "error":
                    self._error("source", f"source failed: {eos.message}")
                if not cfg.keep_waiting:
                    if self._init_error_sent and not self.initialized:
                        # the clip ended without the initial pose ever being usable
                        self._error(
                            "init", "the stream ended and tracking never started", fatal=True
                        )
                        return EXIT_NEVER_TRACKED
                    return 0
                streaming = False
                self._status()
                self._reset_stream()
            if cfg.max_messages is not None and messages >= cfg.max_messages:
                return 0
        return 0


# ---------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------


def _json_object(text: str) -> dict[str, Any]:
    """``--mouse``: the make_finger_mouse options as a JSON object."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise argparse.ArgumentTypeError(f"not JSON ({exc})") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError("must be a JSON object")
    return value


def add_cli_arguments(parser: argparse.ArgumentParser) -> None:
    """One flag per :class:`WorkerConfig` field; absent flags are left out of
    the namespace, so that only the given ones override ``--config``."""
    from fingermouse.params import METHODS  # (not the tracker: --help stays cheap)

    d = WorkerConfig.__dataclass_fields__
    add = parser.add_argument
    none = argparse.SUPPRESS

    def default(name: str) -> str:
        return f"(default {d[name].default})"

    add("--config", metavar="JSON|FILE", help="settings as a JSON object or a .json/.toml file")
    add("--frames", default=none, metavar="ENDPOINT", help="source endpoint (required)")
    add("--events", default=none, metavar="ENDPOINT", help="endpoint to bind (required)")
    add("--mode", choices=bus.FRAME_MODES, default=none, help=default("mode"))
    add("--init", default=none, metavar="auto|INIT.json", help=default("init"))
    add("--method", choices=METHODS, default=none, help=default("method"))
    add("--samples", type=int, default=none, help=default("samples"))
    add("--seed", type=int, default=none, help=default("seed"))
    add(
        "--mouse",
        "--mouse-options",
        type=_json_object,
        default=none,
        metavar="JSON",
        help="options of make_finger_mouse as a JSON object",
    )
    add("--heartbeat", type=float, default=none, metavar="S", help=default("heartbeat"))
    add(
        "--idle-timeout",
        type=float,
        default=none,
        metavar="S",
        help="source silent this long means it is gone (<= 0: wait forever) "
        + default("idle_timeout"),
    )
    add("--start-timeout", type=float, default=none, metavar="S")
    add(
        "--keep-waiting",
        action="store_true",
        default=none,
        help="after an end of stream, wait for the next one",
    )
    add("--max-messages", type=int, default=none, metavar="N")
    add(
        "--events-hwm",
        type=int,
        default=none,
        metavar="N",
        help=f"events queued per subscriber before dropping {default('events_hwm')}",
    )
    add(
        "--wait-subscriber",
        type=float,
        default=none,
        metavar="S",
        help="wait up to S s for a first subscriber before taking frames (default: no wait)",
    )
    add(
        "--warm-up",
        action=argparse.BooleanOptionalAction,
        default=none,
        help="load the tracker's kernels on a tiny generated clip before taking frames "
        "(default: yes)",
    )
    add("--detector-process", action=argparse.BooleanOptionalAction, default=none,
        help="with --init auto, the finder in a child process (default: yes)")  # fmt: skip
    add("--curve-secret", default=none, metavar="SERVER.key_secret")
    add("--curve-clients", default=none, metavar="DIR")
    add("--exit-with-parent", action="store_true", help=argparse.SUPPRESS)
    # serve's hot spare: everything imported and checked, then wait for a line
    # on stdin before binding (a restart then takes milliseconds, not seconds)
    add("--standby", action="store_true", help=argparse.SUPPRESS)
    add("-v", "--verbose", action="store_true")


#: namespace entries that are process options, not WorkerConfig fields
_PROCESS_OPTIONS = ("config", "exit_with_parent", "verbose", "command", "standby")


def config_from_args(args: argparse.Namespace) -> WorkerConfig:
    """WorkerConfig defaults < ``--config`` < the flags given."""
    data = _read_config(args.config) if args.config else {}
    flags = {k: v for k, v in vars(args).items() if k not in _PROCESS_OPTIONS}
    return config_from_mapping({**data, **flags}, "--config and flags" if data else "flags")


def run_cli(args: argparse.Namespace) -> int:
    import cv2

    from services.source import install_stop_handlers

    # one thread, as `fingermouse bench` measures the tracker: OpenCV's pool
    # would compete with the source process for the same cores (measured no
    # faster either way in services.latency_bench)
    cv2.setNumThreads(1)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="fingermouse tracker: %(message)s",
    )
    stop = threading.Event()
    install_stop_handlers(stop, args.exit_with_parent)
    try:
        worker = TrackerWorker(config_from_args(args), stop=stop)
    except (WorkerError, bus.BusError) as exc:
        print(f"fingermouse tracker: {exc}", file=sys.stderr)
        return 2
    if getattr(args, "standby", False):
        worker._fallback_detector()  # autoinit loaded too: a restart starts mid-clip
        if not sys.stdin.readline() or stop.is_set():
            return 0  # serve ended without needing this spare
    return worker.run()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m services.tracker_worker", description=__doc__)
    add_cli_arguments(parser)
    return run_cli(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
