"""Fuzz suite of every receiving socket (issue 15): a structured generator of
malformed messages (10,000+ per socket, seeded) plus the poison set of
``test_reliability_bus``, through

* the decoders (``services.bus`` / ``services.schemas``), and with hypothesis;
* the tracker worker's frame socket (in-process worker, lossless): one
  ``error`` event per bad message, no crash, and tracking of the clean frames
  in between identical to a clean run;
* the client library (sync and asyncio), the pointer's driver loop and
  ``fingermouse subscribe`` on the events socket: no crash, every bad message
  skipped, the good ones delivered.

The whole file runs in well under a minute (docs/reliability.md).
"""

from __future__ import annotations

import json
import math
import os
import random
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
import zmq
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_reliability_bus import POISON_EOS, POISON_EVENTS, POISON_HEADERS

from services import bus, schemas
from services.schemas import SchemaError

NOW = 1_700_000_000.0
N_FUZZ = 10_000

# -- the generator -------------------------------------------------------------------


def _valid_header(seq: int = 1) -> dict[str, Any]:
    return dict(
        schema_version=1, stream="fuzz", seq=seq, frame=seq, t=seq / 30, capture_time=NOW,
        width=4, height=2, channels=3, dtype="uint8", encoding="raw",
    )  # fmt: skip


def _valid_eos() -> dict[str, Any]:
    return dict(schema_version=1, type="eos", stream="fuzz", frames_sent=3, reason="end",
                message="", capture_time=NOW)  # fmt: skip


def _valid_events() -> dict[str, dict[str, Any]]:
    frame = dict(stream="fuzz", seq=1, frame=1, t=0.1, capture_time=NOW)
    models = [
        schemas.FingerStateEvent(
            **frame, mcp=(1, 2), pip=(3, 4), dip=(5, 6), tip=(7, 8), theta1_deg=3.0,
            theta2_deg=4.0, key="up", confidence=0.9, processing_s=0.01, latency_s=0.02,
        ),
        schemas.CursorEvent(**frame, x=10.0, y=20.0),
        schemas.GestureEvent(**frame, kind="up", x=1.0, y=2.0, reason="release", duration_s=0.1),
        schemas.TrackingEvent(**frame, kind="lost", x=1.0, y=2.0, confidence=0.1),
        schemas.StatusEvent(
            stream="fuzz", state="tracking", time=NOW, uptime_s=1.0, interval_s=1.0,
            frames_received=1, frames_processed=1, frames_skipped=0, messages_invalid=0,
            fps_received=1.0, fps_processed=1.0, fps_skipped=0.0, latency_s=0.01,
            processing_s=0.01, last_seq=1,
        ),
        schemas.ErrorEvent(stream="fuzz", code="internal", message="m", time=NOW, seq=1),
    ]  # fmt: skip
    return {m.type: json.loads(m.to_bytes()) for m in models}


#: values that no field accepts, or only some fields (a JSON text each)
BAD_VALUES = [
    "null", "true", "false", '""', '"x"', "[]", "{}", "-1", "0", "1.5", "-0.0",
    "1e999", "-1e999", "NaN", "Infinity", "-Infinity", "1.7e308", "-1.7e308",
    str(2**64), str(-(2**63) - 1), "1" + "0" * 400, "-" + "9" * 400, str(2**53 + 1),
    '"' + "a" * 5000 + '"', '"\\u0000"', '"\\ud800"', '"\\udfff\\ud800"', '"\\u00e9\\u4e2d"',
    "[" * 300 + "]" * 300, '{"a":' * 300 + "1" + "}" * 300, "[1, 2]", "[1e999, 0]",
    '["a", "b"]', "[[1, 2]]", "[1, 2, 3]", '{"x": 1}', '"1"', '"NaN"', "1e-400",
]  # fmt: skip


def _dumps_with(doc: dict[str, Any], key: str, raw_value: str) -> bytes:
    """``doc`` as JSON with ``key`` set to the raw JSON text ``raw_value``."""
    marker = "__FUZZ_MARKER__"
    text = json.dumps({**doc, key: marker})
    return text.replace(json.dumps(marker), raw_value, 1).encode("utf-8", "surrogatepass")


def _mutate(doc: dict[str, Any], rng: random.Random) -> bytes:
    """One malformed JSON text from a valid ``doc``."""
    keys = list(doc)
    op = rng.randrange(9)
    if op == 0:  # a field set to a bad value
        return _dumps_with(doc, rng.choice(keys), rng.choice(BAD_VALUES))
    if op == 1:  # a required field missing
        d = dict(doc)
        d.pop(rng.choice([k for k in keys if k not in ("dtype", "encoding")]))
        return json.dumps(d).encode()
    if op == 2:  # truncated
        raw = json.dumps(doc).encode()
        return raw[: rng.randrange(len(raw))]
    if op == 3:  # bytes flipped
        raw = bytearray(json.dumps(doc).encode())
        for _ in range(rng.randint(1, 4)):
            raw[rng.randrange(len(raw))] = rng.randrange(256)
        return bytes(raw)
    if op == 4:  # random bytes
        return rng.randbytes(rng.randint(0, 64))
    if op == 5:  # not an object
        return rng.choice(BAD_VALUES).encode("utf-8", "surrogatepass")
    if op == 6:  # a wrong version or type
        key = rng.choice(["schema_version", "type"])
        return _dumps_with(doc, key, rng.choice(['2', '"1"', "1.0", "true", '"eos"', '"x"']))
    if op == 7:  # two bad fields and trailing junk
        d = _dumps_with(doc, rng.choice(keys), rng.choice(BAD_VALUES))
        return d + rng.choice([b"", b"}", b" garbage", b"\x00", b"{}"])
    # extra nesting in an ignored field
    depth = rng.choice([50, 199, 201, 1000, 20_000])
    return _dumps_with(doc, "extra", "[" * depth + "]" * depth)


def _bad(fn, *args) -> bool:
    """True when decoding raises SchemaError, False when it succeeds; any
    other exception fails the test (that is the point of the suite)."""
    try:
        fn(*args)
    except SchemaError:
        return True
    return False


def frame_socket_fuzz(n: int, seed: int = 15) -> Iterator[list[bytes]]:
    """``n`` malformed frame-socket messages (each one refused by the decoder)."""
    rng = random.Random(seed)
    header, eos = _valid_header(), _valid_eos()
    good_header = json.dumps(header).encode()
    pixels = bytes(4 * 2 * 3)
    made = 0
    while made < n:
        kind = rng.randrange(6)
        if kind <= 2:
            msg = [bus.TOPIC_FRAME, _mutate(header, rng), pixels]
        elif kind == 3:
            msg = [bus.TOPIC_EOS, _mutate(eos, rng)]
        elif kind == 4:  # the framing: parts, topics, buffer sizes
            msg = rng.choice([
                [b""], [bus.TOPIC_FRAME], [bus.TOPIC_FRAME, good_header],
                [bus.TOPIC_FRAME, good_header, pixels[:-1]],
                [bus.TOPIC_FRAME, good_header, pixels + b"\0"],
                [bus.TOPIC_FRAME, good_header, pixels, b"extra"],
                [bus.TOPIC_EOS], [bus.TOPIC_EOS, json.dumps(eos).encode(), b"x"],
                [rng.randbytes(rng.randint(0, 20)), good_header, pixels],
                [b"frame\0", good_header, pixels], [b"FRAME", good_header, pixels],
            ])  # fmt: skip
        else:
            msg = [rng.randbytes(rng.randint(0, 8)) for _ in range(rng.randint(1, 4))]
        if _bad(bus.decode_frame_message, msg):
            made += 1
            yield msg


def events_socket_fuzz(n: int, seed: int = 16) -> Iterator[list[bytes]]:
    """``n`` malformed events-socket messages (each refused by the decoder)."""
    rng = random.Random(seed)
    docs = _valid_events()
    topics = list(docs)
    made = 0
    while made < n:
        kind = rng.randrange(8)
        topic = rng.choice(topics)
        if kind <= 5:
            msg = [topic.encode(), _mutate(docs[topic], rng)]
        elif kind == 6:  # a valid body under another topic, or odd parts
            other = rng.choice([t for t in topics if t != topic])
            msg = rng.choice([
                [topic.encode(), json.dumps(docs[other]).encode()],
                [topic.encode()], [topic.encode(), json.dumps(docs[topic]).encode(), b""],
                [rng.randbytes(rng.randint(0, 12)), json.dumps(docs[topic]).encode()],
            ])  # fmt: skip
        else:
            msg = [rng.randbytes(rng.randint(0, 10)) for _ in range(rng.randint(1, 3))]
        if _bad(bus.decode_event_message, msg):
            made += 1
            yield msg


# -- decoders ---------------------------------------------------------------------


def test_frame_socket_decoder_fuzz():
    msgs = list(frame_socket_fuzz(N_FUZZ))
    assert len(msgs) == N_FUZZ
    kinds = {bytes(m[0]) if m else b"" for m in msgs}
    assert {bus.TOPIC_FRAME, bus.TOPIC_EOS} <= kinds
    for data in POISON_HEADERS:
        assert _bad(bus.decode_frame_message, [bus.TOPIC_FRAME, data, b"\0" * 24])
    for data in POISON_EOS:
        assert _bad(bus.decode_frame_message, [bus.TOPIC_EOS, data])


def test_events_socket_decoder_fuzz():
    msgs = list(events_socket_fuzz(N_FUZZ))
    assert len(msgs) == N_FUZZ
    for parts in POISON_EVENTS:
        assert _bad(bus.decode_event_message, list(parts))


_json = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True) | st.text(max_size=20),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=20,
)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.dictionaries(
        st.sampled_from(sorted({*_valid_header(), *_valid_eos(), "x"})), _json, max_size=12
    ),
    st.booleans(),
)
def test_decoders_accept_only_valid_or_raise_schema_error(fields, base):
    doc = {**(_valid_header() if base else {}), **fields}
    raw = json.dumps(doc, allow_nan=True).encode()
    for parts in ([bus.TOPIC_FRAME, raw, bytes(24)], [bus.TOPIC_EOS, raw]):
        try:
            msg = bus.decode_frame_message(parts)
        except SchemaError:
            continue
        h = msg.header if isinstance(msg, bus.Frame) else msg
        for name in ("seq", "frame", "frames_sent"):
            v = getattr(h, name, 0)
            assert 0 <= v <= schemas.MAX_COUNT
        assert math.isfinite(h.capture_time)
    for topic in schemas.EVENT_TOPICS:
        try:
            bus.decode_event_message([topic.encode(), raw])
        except SchemaError:
            pass


# -- the worker's frame socket --------------------------------------------------------


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    """20 frames of a generated clip (decoded from its mp4) and frame 0's pose."""
    from fingermouse import synth
    from fingermouse.video import read_frames

    spec = synth.quick_scene("plain", n_frames=20)
    mp4 = synth.write_scene(spec, tmp_path_factory.mktemp("fuzzclip"))
    frames = [np.ascontiguousarray(f) for _, _, f in read_frames(mp4)]
    row = synth.generate_truth(spec)[0]
    init = {k: row[k] for k in ("mcp", "pip", "dip", "tip")}
    init["flex_sign"] = row["flex_sign"]
    return frames, init


def _run_worker(
    messages: list[list[bytes]], init: dict[str, Any], expect: int = 0
) -> list[schemas.BusEvent]:
    """An in-process worker (lossless, inproc) fed ``messages``; its events."""
    from services.tracker_worker import TrackerWorker, WorkerConfig

    ctx = zmq.Context()
    push = ctx.socket(zmq.PUSH)
    push.linger = 0
    push.bind("inproc://fuzz-frames")
    sub = None
    stop = threading.Event()
    result: list[int] = []
    thread = None
    events: list[schemas.BusEvent] = []
    try:
        cfg = WorkerConfig(
            frames="inproc://fuzz-frames", events="inproc://fuzz-events", mode="lossless",
            init=init, heartbeat=0.5, max_messages=len(messages), events_hwm=100_000,
            warm_up=False,
        )  # fmt: skip
        worker = TrackerWorker(cfg, context=ctx, stop=stop)
        thread = threading.Thread(target=lambda: result.append(worker.run()))
        thread.start()
        sub = bus.make_event_subscriber(ctx, "inproc://fuzz-events", [""], rcvhwm=100_000)
        assert sub.poll(30_000), "no heartbeat from the worker"
        events.append(bus.decode_event_message(sub.recv_multipart()))

        def feed() -> None:
            for m in messages:
                push.send_multipart(m)

        feeder = threading.Thread(target=feed)
        feeder.start()
        while sub.poll(30_000):
            events.append(bus.decode_event_message(sub.recv_multipart()))
            if events[-1].type == "status" and events[-1].state == "ended":
                break
        feeder.join(30)
        thread.join(30)
        assert result == [expect]
    finally:
        stop.set()
        if thread is not None:
            thread.join(30)
        push.close()
        if sub is not None:
            sub.close()
        ctx.term()
    return events


def _frame_messages(frames: list[np.ndarray]) -> list[list[bytes]]:
    out = []
    for i, px in enumerate(frames):
        h = schemas.FrameHeader(
            stream="plain", seq=i, frame=i, t=i / 30, capture_time=time.time(),
            width=px.shape[1], height=px.shape[0], channels=px.shape[2],
        )  # fmt: skip
        out.append([bus.TOPIC_FRAME, h.to_bytes(), px.tobytes()])
    return out


def test_worker_frame_socket_fuzz_then_identical_tracking(clip):
    frames, init = clip
    good = _frame_messages(frames)
    bad = list(frame_socket_fuzz(N_FUZZ, seed=17))
    bad += [[bus.TOPIC_FRAME, d, b"\0" * 24] for d in POISON_HEADERS]
    bad += [[bus.TOPIC_EOS, d] for d in POISON_EOS]
    # the bad ones before, between and after the clean frames
    rng = random.Random(3)
    slots: list[list[list[bytes]]] = [[] for _ in range(len(good) + 1)]
    for m in bad:
        slots[rng.randrange(len(slots))].append(m)
    fuzzed: list[list[bytes]] = []
    for k, g in enumerate(good):
        fuzzed += slots[k]
        fuzzed.append(g)
    fuzzed += slots[-1]
    clean_events = _run_worker(good, init)
    fuzz_events = _run_worker(fuzzed, init)

    def fingers(evs):
        return [e.track_row() for e in evs if e.type == "finger"]

    assert len(fingers(clean_events)) == len(frames)
    assert fingers(fuzz_events) == fingers(clean_events)  # bit-identical rows

    def mouse(evs):
        return [(e.type, e.kind, e.frame, e.x, e.y) for e in evs
                if e.type in ("cursor", "gesture", "tracking")]  # fmt: skip

    assert mouse(fuzz_events) == mouse(clean_events)
    errors = [e for e in fuzz_events if e.type == "error"]
    assert len(errors) == len(bad)
    assert {e.code for e in errors} <= {"bad_message", "bad_frame"}
    assert not any(e.fatal for e in errors)
    final = fuzz_events[-1]
    assert final.state == "ended" and final.messages_invalid == len(bad)
    assert final.frames_received == len(frames) and final.frames_processed == len(frames)


# -- the events socket: client library, pointer, subscribe ------------------------------


def _status(n: int) -> list[bytes]:
    ev = schemas.StatusEvent(
        stream="fuzz", state="tracking", time=time.time(), uptime_s=float(n), interval_s=1.0,
        frames_received=n, frames_processed=n, frames_skipped=0, messages_invalid=0,
        fps_received=0.0, fps_processed=0.0, fps_skipped=0.0,
    )  # fmt: skip
    return bus.encode_event(ev)


def _gesture(kind: str, n: int) -> list[bytes]:
    ev = schemas.GestureEvent(stream="fuzz", seq=n, frame=n, t=n / 30, capture_time=time.time(),
                              kind=kind, x=100.0, y=50.0)  # fmt: skip
    return bus.encode_event(ev)


def _events_stream() -> tuple[list[list[bytes]], int, int]:
    """The fuzz events with a good status every 100 bad ones and a good
    down/up pair in the middle; (messages, n_bad, n_good)."""
    small = [p for p in POISON_EVENTS if max(map(len, p)) <= bus.MAX_EVENT_BYTES]
    bad = [*events_socket_fuzz(N_FUZZ), *small]
    out: list[list[bytes]] = []
    good = 0
    for k, m in enumerate(bad):
        out.append(m)
        if k % 100 == 0:
            out.append(_status(k))
            good += 1
        if k == len(bad) // 2:
            out += [_gesture("down", k), _gesture("up", k)]
            good += 2
    out.append(_status(len(bad)))
    return out, len(bad), good + 1


@pytest.fixture
def publisher():
    d = tempfile.mkdtemp(prefix="fmf-")
    endpoint = f"ipc://{d}/events"
    ctx = zmq.Context()
    pub, _ = bus.make_event_publisher(ctx, endpoint, hwm=0)  # 0: never drop

    def publish_when_subscribed(messages: list[list[bytes]], timeout: float = 30.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if pub.poll(100) and bus.drain_subscriptions(pub):
                break
        else:
            raise AssertionError("nobody subscribed")
        time.sleep(0.05)
        for m in messages:
            pub.send_multipart(m)

    yield endpoint, publish_when_subscribed
    pub.close(linger=0)
    ctx.term()
    for name in os.listdir(d):
        os.unlink(os.path.join(d, name))
    os.rmdir(d)


def _subscriber(endpoint: str, **kw: Any):
    from services.client import Subscriber

    return Subscriber(endpoint, topics=[""], rcvhwm=0, heartbeat_timeout=30, **kw)


def test_client_library_and_pointer_loop_fuzz(publisher):
    from test_services_pointer import FakeBackend

    from services.pointer import PointerDriver

    endpoint, publish = publisher
    messages, n_bad, n_good = _events_stream()
    backend = FakeBackend((1920, 1080))
    driver = PointerDriver(backend)
    got: list[schemas.BusEvent] = []
    with _subscriber(endpoint, idle_timeout=20) as sub:
        sub._socket()  # subscribe now
        thread = threading.Thread(target=publish, args=(messages,))
        thread.start()
        for ev in sub:  # the pointer's loop (services.pointer.run_cli)
            driver.handle(ev)
            driver.tick()
            got.append(ev)
            if len(got) == n_good:
                break
        thread.join(30)
        invalid = sub.invalid
    assert len(got) == n_good and invalid == n_bad
    assert backend.buttons() == [("press", 1), ("release", 1)]


def test_async_client_fuzz(publisher):
    import asyncio

    endpoint, publish = publisher
    messages, n_bad, n_good = _events_stream()

    async def collect() -> tuple[int, int]:
        n = 0
        async with _subscriber(endpoint, idle_timeout=20) as sub:
            sub._async_socket()
            thread = threading.Thread(target=publish, args=(messages,))
            thread.start()
            async for _ in sub:
                n += 1
                if n == n_good:
                    break
            thread.join(30)
            return n, sub.invalid

    assert asyncio.run(collect()) == (n_good, n_bad)


def test_subscribe_cli_fuzz(publisher):
    endpoint, publish = publisher
    messages, n_bad, n_good = _events_stream()
    exe = os.path.join(os.path.dirname(sys.executable), "fingermouse")
    proc = subprocess.Popen(
        [exe, "subscribe", endpoint, "--topic", "status", "--topic", "gesture",
         "--count", str(n_good), "--timeout", "30"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        publish(messages)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err[-2000:]
    assert len(out.splitlines()) == n_good
    assert "Traceback" not in err


# -- the walker service's sockets (decoders; its own tests run the service) -----------


def test_walker_decoders_fuzz():
    """4,000 malformed requests, replies and events for the walker service
    (issue 16): only SchemaError, through the same decoding path (its own
    tests run the service; 4,000 keeps this file within its time budget)."""
    rng = random.Random(18)
    requests = {name: model for name, model in schemas.WALKER_REQUEST_MODELS.items()}
    events = {name: model for name, model in schemas.WALKER_EVENT_MODELS.items()}
    targets = [
        *[(schemas.decode_walker_request, name, m) for name, m in requests.items()],
        *[(schemas.decode_walker_event, name, m) for name, m in events.items()],
        (None, "reply", schemas.WalkerReply),
    ]
    refused = 0
    n = 4000
    for _ in range(n):
        fn, name, model = rng.choice(targets)
        doc: dict[str, Any] = {"schema_version": 1}
        for field_name in model.model_fields:
            if rng.random() < 0.7:
                doc[field_name] = json.loads(rng.choice(["1", '"x"', "null", "[]", "0.5"]))
        raw = _mutate(doc, rng) if rng.random() < 0.9 else rng.randbytes(rng.randint(0, 40))
        topic = name.encode() if rng.random() < 0.9 else rng.randbytes(rng.randint(0, 70))
        try:
            if fn is None:
                schemas.decode_walker_reply(raw)
            else:
                fn(topic, raw)
        except SchemaError:
            refused += 1
    assert refused >= n * 0.95
