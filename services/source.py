"""Frame source process: a video file or a V4L2 camera onto the frame socket.

::

    python -m services.source VIDEO|/dev/videoN --frames ENDPOINT
        [--mode newest|lossless] [--fast] [--loop] [--stream ID]

Binds the frame endpoint and sends ``[b"frame", FrameHeader JSON, pixels]``
per frame (``services.bus``), then ``[b"eos", EndOfStream JSON]`` when the
clip ends (unless looping), when stopped (SIGINT/SIGTERM) or on a failure.

* Files replay at their recorded frame rate (default) or as fast as
  possible (``--fast``), once or looped (``--loop``: ``frame`` restarts at 0,
  ``t`` keeps increasing).
* A camera (``/dev/videoN``, OpenCV's V4L2 back end) runs at its own rate.
* ``newest`` mode (XPUB): waits for the first subscriber, then never blocks;
  a slow worker loses frames, not memory. ``lossless`` mode (PUSH): each send
  waits for the worker, so every frame is delivered (tests, offline runs).
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Generator, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np
import zmq

from services import bus, schemas

log = logging.getLogger("fingermouse.source")

__all__ = ["FrameSource", "SourceConfig", "SourceError", "add_cli_arguments", "main", "run_cli"]


#: newest mode: interval (s) of the repeated end-of-stream marker
EOS_REPEAT_S = 0.1


class SourceError(RuntimeError):
    """A source that cannot be opened or read, or a worker that never takes frames."""


@dataclass(frozen=True)
class SourceConfig:
    """Settings of a :class:`FrameSource`.

    Parameters
    ----------
    source : str
        Video file path, or a V4L2 device path (``/dev/videoN``).
    frames : str
        Endpoint to bind (``ipc://...`` or ``tcp://127.0.0.1:PORT``; non-local
        addresses are refused).
    mode : {"newest", "lossless"}
        See :data:`services.bus.FRAME_MODES`.
    fast : bool
        Files only: send as fast as possible instead of at the recorded rate.
    loop : bool
        Files only: start over at the end, forever.
    stream : str or None
        Stream id in every header (default: the file's stem, or the device name).
    wait_s : float or None
        How long to wait for the first consumer before giving up (None: forever).
    send_timeout_s : float
        ``lossless``: give up when the worker has not taken a frame for this long.
    eos_timeout_s : float
        How long to try to deliver the end-of-stream marker (``newest``: it
        is repeated every :data:`EOS_REPEAT_S` for this long).
    max_frames : int or None
        Stop after this many frames (tests).
    """

    source: str
    frames: str
    mode: bus.FrameMode = "newest"
    fast: bool = False
    loop: bool = False
    stream: str | None = None
    wait_s: float | None = None
    send_timeout_s: float = 10.0
    eos_timeout_s: float = 1.0
    max_frames: int | None = None


def is_device(source: str) -> bool:
    """True for a device path (``/dev/...``) rather than a file."""
    return source.startswith("/dev/")


# ---------------------------------------------------------------------------
# capture
# ---------------------------------------------------------------------------


def _file_frames(path: str, loop: bool) -> Iterator[tuple[int, float, np.ndarray]]:
    """``(frame index in clip, stream time s, BGR frame)``, looping if asked."""
    from fingermouse.video import VideoError, read_frames, video_info

    try:
        fps, declared, _, _ = video_info(path)
    except VideoError as exc:
        raise SourceError(str(exc)) from None
    offset = 0.0
    while True:
        n = 0
        try:
            for i, t, frame in read_frames(path):
                n = i + 1
                yield i, offset + t, frame
        except VideoError as exc:
            raise SourceError(str(exc)) from None
        if offset == 0.0 and declared > 0 and n < declared - 1:  # (a count may be one off)
            log.warning(
                "%s: read %d of the %d frames the file declares; it is probably truncated",
                path, n, declared,
            )  # fmt: skip
        if not loop:
            return
        offset += n / fps


def open_device(device: str) -> Any:
    """An opened ``cv2.VideoCapture`` on a V4L2 device, or a clear :class:`SourceError`."""
    import cv2

    if not Path(device).exists():
        raise SourceError(f"{device}: no such video device (is the camera plugged in?)")
    cap = cv2.VideoCapture(device, cv2.CAP_V4L2)
    if not cap.isOpened():
        cap.release()
        raise SourceError(
            f"{device}: OpenCV (V4L2) cannot open this device "
            "(busy, no permission, or not a capture device)"
        )
    return cap


def _device_frames(device: str, cap: Any) -> Iterator[tuple[int, float, np.ndarray]]:
    """``(index, s since the first read, BGR frame)`` from an opened device."""
    import cv2

    try:
        t0 = time.monotonic()
        i = 0
        failures = 0
        while True:
            ok, frame = cap.read()
            if not ok:
                failures += 1
                if failures >= 10:
                    raise SourceError(f"{device}: the camera stopped delivering frames")
                time.sleep(0.05)
                continue
            failures = 0
            if frame.ndim == 2:
                frame = cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR)
            yield i, time.monotonic() - t0, np.ascontiguousarray(frame)
            i += 1
    finally:
        cap.release()


def _recorded_fps(source: str) -> float:
    from fingermouse.video import VideoError, video_info

    try:
        return video_info(source)[0]
    except VideoError as exc:
        raise SourceError(str(exc)) from None


# ---------------------------------------------------------------------------
# the process
# ---------------------------------------------------------------------------


class FrameSource:
    """Reads frames and sends them on the frame socket (see the module doc).

    Parameters
    ----------
    config : SourceConfig
    context : zmq.Context, optional
        Default: a new context, terminated by :meth:`run`.
    stop : threading.Event, optional
        Set it (e.g. from a signal handler) to end the run cleanly.
    """

    def __init__(
        self,
        config: SourceConfig,
        context: zmq.Context[Any] | None = None,
        stop: threading.Event | None = None,
    ) -> None:
        self.config = config
        #: the context to use; None: :meth:`run` makes its own and terminates it
        self.context: zmq.Context[Any] | None = context
        self.stop = stop if stop is not None else threading.Event()
        self.stream = (
            config.stream
            or (Path(config.source).name if is_device(config.source) else Path(config.source).stem)
            or "stream"
        )
        self.sent = 0
        self.endpoint: str | None = None

    def run(self) -> int:
        """Send the whole source; returns the process exit code (0: ok)."""
        cfg = self.config
        sock: zmq.Socket[Any] | None = None
        reason: str = "end"
        message = ""
        code = 0
        own_context = self.context is None
        ctx: zmq.Context[Any] = zmq.Context() if self.context is None else self.context
        frames: Iterator[tuple[int, float, np.ndarray]] | None = None
        try:
            if is_device(cfg.source):
                frames = _device_frames(cfg.source, open_device(cfg.source))
                fast = True  # a camera paces itself
                if cfg.loop or cfg.fast:
                    log.warning("--fast and --loop apply to files only; ignored for a camera")
            else:
                _recorded_fps(cfg.source)  # fail early on a bad file
                frames = _file_frames(cfg.source, cfg.loop)
                fast = cfg.fast
            sock, self.endpoint = bus.make_frame_sender(ctx, cfg.frames, cfg.mode)
            log.info("%s -> %s (%s mode)", cfg.source, self.endpoint, cfg.mode)
            if not self._wait_for_consumer(sock):
                reason, code = "stopped", 0
                if not self.stop.is_set():
                    reason, code = "error", 1
                    message = f"no consumer connected to {self.endpoint} within {cfg.wait_s} s"
                    log.error(message)
                return code
            start = time.monotonic()
            for index, t, frame in frames:
                if self.stop.is_set():
                    reason = "stopped"
                    break
                if not fast and self.stop.wait(max(0.0, start + t - time.monotonic())):
                    reason = "stopped"
                    break
                header = schemas.FrameHeader(
                    stream=self.stream,
                    seq=self.sent,
                    frame=index,
                    t=t,
                    capture_time=time.time(),
                    width=frame.shape[1],
                    height=frame.shape[0],
                    channels=frame.shape[2],
                    dtype=str(frame.dtype),  # type: ignore[arg-type]  # checked by pydantic
                )
                if not self._send(sock, header, np.ascontiguousarray(frame)):
                    reason = "stopped" if self.stop.is_set() else "error"
                    if reason == "error":
                        message = f"the worker took no frame for {cfg.send_timeout_s} s"
                        log.error(message)
                        code = 1
                    break
                self.sent += 1
                if cfg.max_frames is not None and self.sent >= cfg.max_frames:
                    break
            return code
        except (SourceError, bus.BusError) as exc:
            reason, message, code = "error", str(exc), 1
            log.error("%s", exc)
            return code
        finally:
            if isinstance(frames, Generator):
                frames.close()  # releases the capture
            if sock is not None:
                self._send_eos(sock, reason, message)
                sock.close()
            if own_context:
                ctx.term()

    def _wait_for_consumer(self, sock: zmq.Socket[Any]) -> bool:
        """Block until a worker can receive (XPUB: a subscription arrived;
        PUSH: a peer is connected). False when stopped or timed out."""
        cfg = self.config
        deadline = None if cfg.wait_s is None else time.monotonic() + cfg.wait_s
        event = zmq.POLLIN if cfg.mode == "newest" else zmq.POLLOUT
        while not self.stop.is_set():
            if deadline is not None and time.monotonic() >= deadline:
                return False
            if sock.poll(100, event):
                if cfg.mode == "lossless":
                    return True
                msg = sock.recv()
                if msg[:1] == b"\x01":  # a subscription
                    return True
        return False

    def _send(self, sock: zmq.Socket[Any], header: schemas.FrameHeader, px: np.ndarray) -> bool:
        if self.config.mode == "newest":
            self._drain_subscriptions(sock)
            bus.send_frame(sock, header, px)  # XPUB drops for a full subscriber
            return True
        deadline = time.monotonic() + self.config.send_timeout_s
        while not self.stop.is_set() and time.monotonic() < deadline:
            if sock.poll(100, zmq.POLLOUT):
                bus.send_frame(sock, header, px, flags=zmq.NOBLOCK)
                return True
        return False

    @staticmethod
    def _drain_subscriptions(sock: zmq.Socket[Any]) -> None:
        while True:
            try:
                sock.recv(zmq.NOBLOCK)
            except zmq.Again:
                return

    def _send_eos(self, sock: zmq.Socket[Any], reason: str, message: str) -> None:
        eos = schemas.EndOfStream(
            stream=self.stream,
            frames_sent=self.sent,
            reason=reason,  # type: ignore[arg-type]
            message=message,
            capture_time=time.time(),
        )
        timeout_s = self.config.eos_timeout_s
        if self.config.mode == "lossless" and reason == "end":
            # the worker takes the marker after the last frames, as it took
            # every frame: give it as long as a frame (a slow machine)
            timeout_s = max(timeout_s, self.config.send_timeout_s)
        timeout_ms = int(timeout_s * 1000)
        try:
            if self.config.mode == "newest":
                # A PUB may drop the marker while the worker's pipe is full
                # (even XPUB_NODROP does not make a full pipe reliable), so it
                # is repeated every EOS_REPEAT_S; the worker ignores repeats.
                end = time.monotonic() + self.config.eos_timeout_s
                while True:
                    bus.send_end_of_stream(sock, eos, flags=zmq.NOBLOCK)
                    if time.monotonic() + EOS_REPEAT_S > end:
                        break
                    time.sleep(EOS_REPEAT_S)
            elif sock.poll(timeout_ms, zmq.POLLOUT):
                bus.send_end_of_stream(sock, eos, flags=zmq.NOBLOCK)
            else:
                raise zmq.Again()
            sock.linger = timeout_ms  # let it leave before the socket closes
        except zmq.ZMQError:
            log.warning("could not deliver the end-of-stream marker")
        log.info("%d frames sent; end of stream (%s)", self.sent, reason)


# ---------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------


def add_cli_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("source", metavar="VIDEO|/dev/videoN", help="video file or V4L2 device")
    parser.add_argument("--frames", required=True, metavar="ENDPOINT", help="endpoint to bind")
    parser.add_argument("--mode", choices=bus.FRAME_MODES, default="newest")
    parser.add_argument("--fast", action="store_true", help="do not pace at the recorded rate")
    parser.add_argument("--loop", action="store_true", help="start the clip over at its end")
    parser.add_argument("--stream", help="stream id (default: file stem or device name)")
    parser.add_argument(
        "--wait",
        type=float,
        default=None,
        metavar="S",
        help="give up when no worker connects within S seconds",
    )
    parser.add_argument("--send-timeout", type=float, default=10.0, metavar="S")
    parser.add_argument("--max-frames", type=int, default=None, metavar="N")
    parser.add_argument("--exit-with-parent", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("-v", "--verbose", action="store_true")


def config_from_args(args: argparse.Namespace) -> SourceConfig:
    return SourceConfig(
        source=args.source,
        frames=args.frames,
        mode=args.mode,
        fast=args.fast,
        loop=args.loop,
        stream=args.stream,
        wait_s=args.wait,
        send_timeout_s=args.send_timeout,
        max_frames=args.max_frames,
    )


def install_stop_handlers(stop: threading.Event, watch_parent: bool = False) -> None:
    """SIGINT and SIGTERM set ``stop`` (the loop then ends cleanly); with
    ``watch_parent`` so does the death of the parent process (``serve``
    killed without a chance to stop its children)."""

    def handler(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    if watch_parent:
        parent = os.getppid()

        def watch() -> None:
            while not stop.wait(0.5):
                if os.getppid() != parent:
                    log.warning("parent process %d is gone; stopping", parent)
                    stop.set()

        threading.Thread(target=watch, name="watch-parent", daemon=True).start()


def run_cli(args: argparse.Namespace) -> int:
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="fingermouse source: %(message)s",
    )
    stop = threading.Event()
    install_stop_handlers(stop, args.exit_with_parent)
    return FrameSource(config_from_args(args), stop=stop).run()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m services.source", description=__doc__)
    add_cli_arguments(parser)
    return run_cli(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
