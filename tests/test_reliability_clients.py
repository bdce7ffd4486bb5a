"""Issue 15: the client library, ``pointer`` and ``subscribe`` survive any
message on the events socket, and the gesture layer's memory stays flat.

Every test here failed on the code before the fix (b42809b)."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
import threading
import time

import pytest
import zmq
from test_reliability_bus import POISON_EVENTS

from fingermouse.gestures import make_finger_mouse
from services import bus, schemas


def _status(n: int) -> schemas.StatusEvent:
    return schemas.StatusEvent(
        stream="t", state="waiting", time=time.time(), uptime_s=float(n), interval_s=0.05,
        frames_received=n, frames_processed=0, frames_skipped=0, messages_invalid=0,
        fps_received=0.0, fps_processed=0.0, fps_skipped=0.0,
    )  # fmt: skip


def _subscriber_cls():
    try:
        from services.client import Subscriber
    except ImportError:  # before the move of the client into services
        from fingermouse.client import Subscriber
    return Subscriber


@pytest.fixture
def events_pub():
    d = tempfile.mkdtemp(prefix="fmc-")
    endpoint = f"ipc://{d}/events"
    ctx = zmq.Context()
    pub, _ = bus.make_event_publisher(ctx, endpoint)
    yield endpoint, pub
    pub.close(linger=0)
    ctx.term()
    for name in os.listdir(d):
        os.unlink(os.path.join(d, name))
    os.rmdir(d)


def _publish_until(pub, stop: threading.Event, parts_list, large=()) -> threading.Thread:
    """Every 30 ms: each of ``parts_list`` and a good status; every 20th round
    also the ``large`` ones (after which libzmq drops the subscriber's
    connection and it reconnects)."""

    def run() -> None:
        n = 0
        while not stop.wait(0.03):
            for parts in [*parts_list, *(large if n % 20 == 10 else ())]:
                try:
                    pub.send_multipart(list(parts), flags=zmq.NOBLOCK)
                except zmq.Again:
                    pass
            bus.send_event(pub, _status(n))
            n += 1

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def test_subscriber_skips_every_poison_event_and_keeps_going(events_pub):
    endpoint, pub = events_pub
    Subscriber = _subscriber_cls()
    stop = threading.Event()
    # the small ones reach the decoder and are skipped; the ones larger than
    # MAX_EVENT_BYTES are refused by libzmq (which drops the connection: they
    # go last in each round, and the subscriber reconnects)
    small = [p for p in POISON_EVENTS if max(map(len, p)) <= bus.MAX_EVENT_BYTES]
    large = [p for p in POISON_EVENTS if max(map(len, p)) > bus.MAX_EVENT_BYTES]
    assert len(small) >= 5 and len(large) >= 3
    thread = _publish_until(pub, stop, small, large)
    try:
        with Subscriber(endpoint, topics=["status", "finger", "gesture"], idle_timeout=20) as sub:
            got = []
            for ev in sub:
                got.append(ev)
                if len(got) >= 5 and sub.invalid >= 2 * len(small):
                    break
        assert all(isinstance(e, schemas.StatusEvent) for e in got)
        assert sub.invalid >= 2 * len(small)
    finally:
        stop.set()
        thread.join(5)


def test_async_subscriber_skips_poison_too(events_pub):
    import asyncio

    endpoint, pub = events_pub
    Subscriber = _subscriber_cls()
    stop = threading.Event()
    small = [p for p in POISON_EVENTS if max(map(len, p)) <= bus.MAX_EVENT_BYTES]
    large = [p for p in POISON_EVENTS if max(map(len, p)) > bus.MAX_EVENT_BYTES]
    thread = _publish_until(pub, stop, small, large)

    async def collect():
        out = []
        async with Subscriber(endpoint, topics=["status"], idle_timeout=20) as sub:
            async for ev in sub:
                out.append(ev)
                if len(out) == 3:
                    break
        return out, sub.invalid

    try:
        got, invalid = asyncio.run(collect())
    finally:
        stop.set()
        thread.join(5)
    assert len(got) == 3 and invalid >= 1


def test_subscribe_cli_survives_poison(events_pub):
    """``fingermouse subscribe`` printed nothing and died with a traceback on
    a deeply nested event; now it skips it and prints the good ones."""
    endpoint, pub = events_pub
    stop = threading.Event()
    small = [p for p in POISON_EVENTS if max(map(len, p)) <= bus.MAX_EVENT_BYTES]
    large = [p for p in POISON_EVENTS if max(map(len, p)) > bus.MAX_EVENT_BYTES]
    thread = _publish_until(pub, stop, small, large)
    try:
        out = subprocess.run(
            [os.path.join(os.path.dirname(sys.executable), "fingermouse"), "subscribe", endpoint,
             "--topic", "status",
             "--count", "10", "--timeout", "30"],
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip
    finally:
        stop.set()
        thread.join(5)
    assert out.returncode == 0, out.stderr[-2000:]
    assert len(out.stdout.splitlines()) == 10
    assert "Traceback" not in out.stderr


# -- the gesture layer's history ----------------------------------------------------


def _rows(n: int, fps: float = 30.0):
    for k in range(n):
        yield {
            "t": k / fps,
            "frame": k,
            "pip": [320.0 + 40 * math.sin(k / 25), 240.0 + 30 * math.cos(k / 31)],
            "theta1_deg": 3.0,
            "theta2_deg": 4.0,
            "confidence": 0.9,
        }


def test_gesture_history_stays_bounded_without_clicks():
    """6,000 frames without a click: the history held all 6,000 (about 10 KB
    each, +52 MB in a worker); now it holds only the last rewind_s seconds."""
    fm = make_finger_mouse()
    bound = math.ceil(fm.rewind_s * 30) + 2
    sizes = []
    for k, row in enumerate(_rows(6000)):
        fm.update(row)
        if k % 500 == 499:
            sizes.append(len(fm._history))
    assert max(sizes) <= bound, sizes  # it was 500, 1000, ..., 6000


def test_bounded_history_gives_the_same_events():
    """Pruning at every frame drops only what a rewind would drop first: the
    events of a clip with clicks and drags are unchanged."""
    from fingermouse.gestures import events_from_track

    rows = []
    for k in range(900):
        phase = (k // 45) % 4
        bend = 40.0 if phase == 1 or (phase == 3 and k % 45 < 30) else 3.0
        rows.append({
            "t": k / 30, "frame": k, "pip": [300.0 + k % 97, 200.0 + (k * 7) % 53],
            "theta1_deg": bend, "theta2_deg": bend, "confidence": 0.9,
        })  # fmt: skip
    events = events_from_track(rows)
    kinds = [e["kind"] for e in events]
    assert "click" in kinds or "drag_start" in kinds
    # the same rows through a mouse whose history is never pruned before a rewind
    fm = make_finger_mouse()
    fm._remember = lambda t, c, pos: fm._history.append((t, c, pos, fm.cursor.snapshot()))
    reference = [e.to_json() for r in rows for e in fm.update(r)]
    assert events == reference


def test_async_subscriber_socket_has_the_size_limit(events_pub):
    endpoint, _ = events_pub
    Subscriber = _subscriber_cls()
    with Subscriber(endpoint, topics=["status"]) as sub:
        sock = sub._async_socket()
        assert sock.getsockopt(zmq.MAXMSGSIZE) == bus.MAX_EVENT_BYTES
