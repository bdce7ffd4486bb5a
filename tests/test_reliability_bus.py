"""Reliability and security of the bus (issue 15): one decoding path, bounds on
every number, message-size limits, the runtime directory and ipc sockets.

Each test here failed on the code before the fix (b42809b); docs/reliability.md
lists the cases."""

from __future__ import annotations

import json
import os
import socket
import stat
import tempfile
import time
from pathlib import Path

import pytest
import zmq

from services import bus, schemas
from services.schemas import SchemaError

NOW = 1_700_000_000.0


def _header(**kw):
    base = dict(
        schema_version=1, stream="s", seq=1, frame=1, t=0.1, capture_time=NOW,
        width=2, height=2, channels=3,
    )  # fmt: skip
    base.update(kw)
    return json.dumps(base).encode()


def _eos(**kw):
    base = dict(schema_version=1, type="eos", stream="s", frames_sent=3, capture_time=NOW)
    base.update(kw)
    return json.dumps(base).encode()


def _status(**kw):
    base = dict(
        schema_version=1, type="status", stream="s", state="tracking", time=NOW, uptime_s=1.0,
        interval_s=1.0, frames_received=1, frames_processed=1, frames_skipped=0,
        messages_invalid=0, fps_received=1.0, fps_processed=1.0, fps_skipped=0.0,
    )  # fmt: skip
    base.update(kw)
    return json.dumps(base).encode()


def _nested(depth: int) -> bytes:
    return b"[" * depth + b"]" * depth


def _nested_field(doc: bytes, depth: int) -> bytes:
    """``doc`` (a JSON object) with an extra field nested ``depth`` deep."""
    return doc[:-1] + b', "x": ' + _nested(depth) + b"}"


#: messages that crashed or wrongly passed the old decoders
POISON_HEADERS = [
    _nested(100_000),
    _nested_field(_header(), 100_000),
    b'{"schema_version": 1, "a": ' + b'{"a": ' * 50_000 + b"1" + b"}" * 50_001,
    _header(seq=10**400),
    _header(frame=10**400),
    _header(seq=2**64),
    _header(capture_time=-1.7e308),
    _header(capture_time=1.7e308),
    _header(t=1.7e308),
    b'{"schema_version": 1e999}',
    "\ud800".encode("utf-8", "surrogatepass"),
    b'{"schema_version": 1, "stream": "\\ud800"}',
    b"\xff\xfe{}",
    b" " * (schemas.MAX_JSON_BYTES + 1),
    b'{"schema_version": ' + b"9" * 5000 + b"}",
]
POISON_EOS = [
    _nested(100_000),
    _nested_field(_eos(), 100_000),
    _eos(frames_sent=10**400),
    _eos(capture_time=-1.7e308),
    _eos(message="x" * 100_000),
]
POISON_EVENTS = [
    (b"status", _nested(100_000)),
    (b"status", _nested_field(_status(), 100_000)),
    (b"status", _status(frames_received=10**400)),
    (b"status", _status(last_seq=10**400)),
    (b"status", _status(time=-1.7e308)),
    (b"finger", _nested_field(_status(), 100_000)),
    (b"gesture", b'{"schema_version": 1, "type": "gesture", "x": 1e308}'),
    (b"x" * 100_000, _status()),
    (b"status", b'{"schema_version": 1, "type": ' + b"9" * 5000 + b"}"),
]


@pytest.mark.parametrize("data", POISON_HEADERS, ids=range(len(POISON_HEADERS)))
def test_every_bad_frame_header_is_a_schema_error(data):
    with pytest.raises(SchemaError):
        schemas.decode_frame_header(data)
    with pytest.raises(SchemaError):
        bus.decode_frame_message([bus.TOPIC_FRAME, data, b"\0" * 12])


@pytest.mark.parametrize("data", POISON_EOS, ids=range(len(POISON_EOS)))
def test_every_bad_end_of_stream_is_a_schema_error(data):
    with pytest.raises(SchemaError):
        bus.decode_frame_message([bus.TOPIC_EOS, data])


@pytest.mark.parametrize("topic,data", POISON_EVENTS, ids=range(len(POISON_EVENTS)))
def test_every_bad_event_is_a_schema_error(topic, data):
    with pytest.raises(SchemaError):
        bus.decode_event_message([topic, data])


def test_the_bounds_keep_the_worker_arithmetic_finite():
    """The largest values the schemas accept give finite rates and means."""
    h = schemas.decode_frame_header(_header(seq=schemas.MAX_COUNT, capture_time=0.0))
    gap = h.seq - 0 - 1
    assert gap / 1e-9 < float("inf")
    e = schemas.decode_end_of_stream(_eos(frames_sent=schemas.MAX_COUNT))
    assert float(e.frames_sent) / 1e-9 < float("inf")
    lat = [time.time() - 0.0, time.time() - schemas.MAX_UNIX_T]
    assert abs(sum(lat) / 2) < float("inf")
    # and what the source and the worker really send still decodes
    assert schemas.decode_frame_header(_header(seq=123, capture_time=time.time())).seq == 123


# -- message sizes ------------------------------------------------------------------


def _rss_mb(pid: int | None = None) -> float:
    with open(f"/proc/{pid or 'self'}/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6


def test_receiving_sockets_have_a_message_size_limit():
    ctx = zmq.Context()
    socks = []
    try:
        pub, ep = bus.make_event_publisher(ctx, "tcp://127.0.0.1:*")
        socks.append(pub)
        assert pub.getsockopt(zmq.MAXMSGSIZE) == bus.MAX_SUBSCRIPTION_BYTES
        src, _ = bus.make_frame_sender(ctx, "tcp://127.0.0.1:*", "newest")
        socks.append(src)
        assert src.getsockopt(zmq.MAXMSGSIZE) == bus.MAX_SUBSCRIPTION_BYTES
        for mode in bus.FRAME_MODES:
            rx = bus.make_frame_receiver(ctx, "tcp://127.0.0.1:1", mode)
            socks.append(rx)
            assert rx.getsockopt(zmq.MAXMSGSIZE) == bus.MAX_FRAME_BYTES
        sub = bus.make_event_subscriber(ctx, ep, ["status"])
        socks.append(sub)
        assert sub.getsockopt(zmq.MAXMSGSIZE) == bus.MAX_EVENT_BYTES
    finally:
        for s in socks:
            s.close(linger=0)
        ctx.term()


def test_an_oversized_frame_part_is_refused_and_the_next_sender_gets_through():
    ctx = zmq.Context()
    rx = tx = tx2 = None
    try:
        tx, ep = bus.make_frame_sender(ctx, "tcp://127.0.0.1:*", "lossless")
        rx = bus.make_frame_receiver(ctx, ep, "lossless", max_bytes=1 << 20)
        tx.send_multipart([bus.TOPIC_FRAME, b"x" * (4 << 20), b""])
        assert rx.poll(500) == 0  # dropped (and the connection closed) by libzmq
        tx2, ep2 = bus.make_frame_sender(ctx, "tcp://127.0.0.1:*", "lossless")
        rx.connect(ep2)
        tx2.send_multipart([bus.TOPIC_EOS, _eos()])
        assert rx.poll(5000)
        msg = bus.decode_frame_message(rx.recv_multipart())
        assert isinstance(msg, schemas.EndOfStream)
    finally:
        for s in (rx, tx, tx2):
            if s is not None:
                s.close(linger=0)
        ctx.term()


def test_a_huge_subscription_costs_the_publisher_nothing():
    """A 4 MB SUBSCRIBE cost the worker +230 MB (+440 MB more at the
    unsubscribe); now the XPUB refuses it, and ordinary subscribers work."""
    import subprocess
    import sys

    ctx = zmq.Context()
    pub = None
    try:
        pub, ep = bus.make_event_publisher(ctx, "tcp://127.0.0.1:*")
        before = _rss_mb()
        code = (
            "import zmq,time;c=zmq.Context();s=c.socket(zmq.SUB);"
            f"s.setsockopt(zmq.SUBSCRIBE,b'x'*(4<<20));s.connect('{ep}');time.sleep(0.7);"
            "s.close();c.term()"
        )
        for _ in range(2):
            # (libzmq 4.3.5 itself may crash in that subscriber when it closes)
            subprocess.run([sys.executable, "-c", code], check=False, timeout=60)
        time.sleep(0.2)
        assert bus.drain_subscriptions(pub) == 0
        assert _rss_mb() - before < 20
        sub = bus.make_event_subscriber(ctx, ep, ["status"])
        try:
            deadline = time.monotonic() + 5
            n = 0
            while n == 0 and time.monotonic() < deadline:
                pub.poll(100)
                n += bus.drain_subscriptions(pub)
            assert n == 1
        finally:
            sub.close(linger=0)
    finally:
        if pub is not None:
            pub.close(linger=0)
        ctx.term()


# -- runtime directory and ipc sockets ---------------------------------------------


@pytest.fixture
def fallback_tmp(monkeypatch):
    """The fallback runtime dir (no $XDG_RUNTIME_DIR) under a private temp dir
    with a short path."""
    base = tempfile.mkdtemp(prefix="fmrt-")
    monkeypatch.delenv("FINGERMOUSE_RUNTIME_DIR", raising=False)
    monkeypatch.delenv("XDG_RUNTIME_DIR", raising=False)
    monkeypatch.setattr(tempfile, "tempdir", base)
    yield Path(base)
    import shutil

    shutil.rmtree(base, ignore_errors=True)


def test_fallback_runtime_dir_is_created_0700_whatever_the_umask(fallback_tmp):
    old = os.umask(0)
    try:
        path = bus.runtime_dir()
    finally:
        os.umask(old)
    assert path == fallback_tmp / f"fingermouse-{os.getuid()}"
    st = os.lstat(path)
    assert stat.S_IMODE(st.st_mode) == 0o700 and st.st_uid == os.getuid()


def test_fallback_runtime_dir_with_a_loose_mode_is_refused(fallback_tmp):
    path = fallback_tmp / f"fingermouse-{os.getuid()}"
    path.mkdir()
    os.chmod(path, 0o777)  # as another user who made it first would leave it
    with pytest.raises(bus.BusError, match="mode 0777"):
        bus.runtime_dir()
    with pytest.raises(bus.BusError):
        bus.default_endpoint("events")


def test_fallback_runtime_dir_as_a_symlink_is_refused(fallback_tmp):
    elsewhere = fallback_tmp / "attacker"
    elsewhere.mkdir(mode=0o700)
    (fallback_tmp / f"fingermouse-{os.getuid()}").symlink_to(elsewhere)
    with pytest.raises(bus.BusError, match="symlink"):
        bus.runtime_dir()


@pytest.mark.skipif(
    os.getuid() != 0, reason="needs root to create a directory owned by another user"
)
def test_fallback_runtime_dir_owned_by_another_user_is_refused(fallback_tmp):
    path = fallback_tmp / f"fingermouse-{os.getuid()}"
    path.mkdir(mode=0o700)
    os.chown(path, 65534, 65534)
    with pytest.raises(bus.BusError, match="belongs to uid 65534"):
        bus.runtime_dir()


def _bind_events(ctx, endpoint):
    return bus.make_event_publisher(ctx, endpoint)[0]


def test_ipc_socket_is_0600_whatever_the_umask(fallback_tmp):
    ctx = zmq.Context()
    old = os.umask(0)
    pub = None
    try:
        path = fallback_tmp / "events"
        pub = _bind_events(ctx, f"ipc://{path}")
        assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    finally:
        os.umask(old)
        if pub is not None:
            pub.close(linger=0)
        ctx.term()


def test_abstract_ipc_only_when_asked_for(monkeypatch):
    monkeypatch.delenv(bus.ALLOW_ABSTRACT_ENV, raising=False)
    name = f"ipc://@fingermouse-test-{os.getpid()}"
    with pytest.raises(bus.BusError, match="abstract"):
        bus.check_bind(name, None)
    bus.check_bind(name, None, allow_abstract=True)
    monkeypatch.setenv(bus.ALLOW_ABSTRACT_ENV, "1")
    bus.check_bind(name, None)


def test_binding_never_replaces_a_file_that_is_not_a_socket(fallback_tmp):
    victim = fallback_tmp / "notes.txt"
    victim.write_text("my notes")
    ctx = zmq.Context()
    try:
        with pytest.raises(bus.BusError, match="not a socket"):
            _bind_events(ctx, f"ipc://{victim}")
        with pytest.raises(bus.BusError, match="not a socket"):
            bus.make_frame_sender(ctx, f"ipc://{victim}", "newest")
    finally:
        ctx.term()
    assert victim.read_text() == "my notes"


def test_a_second_bind_on_a_live_ipc_path_is_refused_and_a_stale_one_is_reused(fallback_tmp):
    path = fallback_tmp / "events"
    ctx = zmq.Context()
    first = None
    try:
        first = _bind_events(ctx, f"ipc://{path}")
        with pytest.raises(bus.BusError, match="already listening"):
            _bind_events(ctx, f"ipc://{path}")
        assert path.exists()  # the refused second bind did not remove the first's socket
        sub = bus.make_event_subscriber(ctx, f"ipc://{path}", ["status"])
        try:
            deadline = time.monotonic() + 5
            n = 0
            while n == 0 and time.monotonic() < deadline:
                first.poll(100)
                n += bus.drain_subscriptions(first)
            assert n == 1  # the first still serves
        finally:
            sub.close(linger=0)
    finally:
        if first is not None:
            first.close(linger=0)
        ctx.term()
    # a stale socket file (its process died without removing it)
    path.unlink(missing_ok=True)
    stale = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    stale.bind(str(path))
    stale.close()  # the file stays, nobody listens
    assert stat.S_ISSOCK(os.lstat(path).st_mode)
    ctx = zmq.Context()
    try:
        again = _bind_events(ctx, f"ipc://{path}")
        again.close(linger=0)
    finally:
        ctx.term()
